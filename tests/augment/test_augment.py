"""Exactness of pmmd.augment on the built-in AGORA sample (stand-in bodies), over many random seeds."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pmmd.augment import (Pipeline, apply_flip, apply_rotation, begin, finish,
                          keypoint_permutation, sample_rng)
from pmmd.augment.tables import COCO18_PERM, SMPL24_PERM, SMPL45_PERM
from pmmd.geometry import project, whole_body_box
from pmmd.render import render_bodies

from tests.helpers.augment import SEEDS, augmented, interior


def step2(maps="render", flip=0.5, pad=1.0, rot=0.0, **pad_kw):
    return {"maps": maps, "ops": [{"type": "HorizontalFlip", "p": flip}, {"type": "InPlaneRotation", "p": rot},
                                  {"type": "Padding3D", "p": pad, **pad_kw}]}


def smooth(depth: np.ndarray, k: int = 5, tol: float = 0.1) -> np.ndarray:
    ker = np.ones((k, k), np.uint8)
    return (cv2.dilate(depth, ker) - cv2.erode(depth, ker)) < tol


def flipped(out) -> bool:
    return any(o["op"] == "flip" for o in out["augment"]["ops"])


def test_boxes_and_joints_reproject(ds, bodies):
    n_flip = n_fired = 0
    flip_joint_err = []
    for rec, out in augmented(ds, bodies, step2(rot=0.3)):
        if not len(out["pelvis"]):
            continue
        fw = bodies.forward(out)
        box = whole_body_box(fw["vertices"], out["K"])
        assert np.abs(box - out["bbox_body"]).max() < 0.01
        j = np.abs(project(fw["joints"], out["K"]) - out["joints2d"][..., :2]).max()
        moved_scene = flipped(out) or any(o["op"] == "rotate" for o in out["augment"]["ops"])
        if flipped(out):
            n_flip += 1
            flip_joint_err.append(j)
        if not flipped(out):  # image-space ops and the camera roll are exact for the dataset's own joints
            assert j < 0.01, out["augment"]["ops"]
        n_fired += any(o.get("fired") for o in out["augment"]["ops"])
        assert moved_scene or np.allclose(out["pelvis"], rec["pelvis"][np.isin(rec["person_id"], out["person_id"])])
    assert n_flip > 0 and n_fired > 0
    # The stand-in's template is not mirror-symmetric: the mirrored-parameter joints differ from the mirrored
    # stored joints by its asymmetry (a few mm, about 1-2 px here); documented in docs/augmentation.md.
    assert max(flip_joint_err) < 4.0


def test_depth_and_instance_match_a_fresh_render(ds, bodies):
    for _, out in augmented(ds, bodies, step2(), seeds=range(4)):
        if not len(out["pelvis"]):
            continue
        fw = bodies.forward(out)
        r = render_bodies(fw["vertices"], bodies.faces(), out["K"], tuple(out["image_size"]), alone=False)
        ok = interior(r.instance) & (out["instance"] < 255)
        assert ok.sum() > 100
        assert np.abs(out["depth"] - r.depth)[ok].max() < 1e-3
        assert (out["instance"][ok] == r.instance[ok]).all()
        _, counts = np.unique(np.r_[out["instance"][out["instance"] < 255], np.arange(len(out["pelvis"]) + 1)],
                              return_counts=True)
        assert np.array_equal(counts[1:] - 1, out["visible_pixels"])


def test_warped_depth_error_is_measured(ds, bodies):
    """maps: warp resamples the stored maps; honest figures against a fresh render (docs/augmentation.md)."""
    errs = []
    for _, out in augmented(ds, bodies, step2(maps="warp", flip=0.0), seeds=range(2)):
        fw = bodies.forward(out)
        r = render_bodies(fw["vertices"], bodies.faces(), out["K"], tuple(out["image_size"]), alone=False)
        ok = interior(r.instance) & smooth(r.depth) & (out["instance"] == r.instance)
        errs.append(np.abs(out["depth"] - r.depth)[ok])
    e = np.concatenate(errs)
    assert np.median(e) < 0.5e-3  # the stored maps are whole millimetres
    assert np.percentile(e, 99) < 2e-3


def test_flip_twice_is_identity(ds, bodies):
    for i in range(len(ds)):
        rec = ds[i]
        a, st = begin(rec, bodies)
        apply_flip(a, st)
        a = finish(a, st, maps="warp")
        a["image_size"] = np.asarray(a["image_size"])
        b, st = begin(a, bodies)
        apply_flip(b, st)
        b = finish(b, st, maps="warp")
        for k in ("global_orient", "body_pose", "betas", "pelvis", "is_kid", "person_id", "visible_pixels"):
            assert np.array_equal(b[k], rec[k]), k
        assert np.abs(b["transl"] - rec["transl"]).max() < 1e-6
        assert np.array_equal(b["K"], rec["K"])
        for k in ("joints2d", "joints3d"):
            assert np.abs(b[k] - rec[k]).max() < 1e-4, k
        assert np.abs(b["bbox_body"] - rec["bbox_body"]).max() < 1e-3
        for k in ("image", "depth", "instance"):
            assert np.array_equal(b[k], rec[k]), k
        assert np.array_equal(b["bbox_visible"], rec["bbox_visible"], equal_nan=True)


def test_canonical_focal_scale_is_z_over_s(ds, bodies):
    plain = Pipeline({"ops": [{"type": "Padding3D", "p": 0.0}]}, bodies)
    fired = Pipeline({"ops": [{"type": "Padding3D", "p": 1.0}]}, bodies)
    for i in range(len(ds)):
        rec = ds[i]
        for s in SEEDS:
            a, b = plain(rec, sample_rng(0, s, i)), fired(rec, sample_rng(0, s, i))
            pad = b["augment"]["ops"][0]
            assert not pad["fallback"]
            ia, ib = (np.isin(a["person_id"], b["person_id"]), np.isin(b["person_id"], a["person_id"]))
            za, zb = a["pelvis_canonical"][ia, 2].astype(np.float64), b["pelvis_canonical"][ib, 2].astype(np.float64)
            np.testing.assert_allclose(zb, za / pad["rel_scale"], rtol=1e-6)
            # the canonical pelvis lies on the pelvis' pixel ray of the augmented image
            uv = project(b["pelvis"].astype(np.float64), b["K"])
            np.testing.assert_allclose(project(b["pelvis_canonical"].astype(np.float64), b["K_canonical"]), uv, atol=1e-3)


def test_padding3d_keeps_bodies_valid(ds, bodies):
    margin, zr = 4.0, (2.0, 30.0)
    pipe = Pipeline(step2(flip=0.0, margin=margin, depth_range=zr), bodies)
    from pmmd.augment import Padding3D

    op = Padding3D(margin=margin, depth_range=zr)
    for i in range(len(ds)):
        rec = ds[i]
        kept_ids = rec["person_id"][op.kept(dict(rec, K=np.asarray(rec["K"], float)))]
        for s in range(4):
            out = pipe(rec, sample_rng(1, s, i))
            pad = out["augment"]["ops"][0]
            if pad["fallback"]:
                continue
            b = out["bbox_body"][np.isin(out["person_id"], kept_ids)]
            assert len(b) == len(kept_ids)
            assert (b[:, :2] >= margin - 1e-3).all() and (b[:, 2] <= 832 - margin + 1e-3).all()
            assert (b[:, 3] <= 512 - margin + 1e-3).all()
            z = out["pelvis_canonical"][np.isin(out["person_id"], kept_ids), 2]
            assert ((z >= zr[0] - 1e-4) & (z <= zr[1] + 1e-4)).all()
            assert 0.8 - 1e-9 <= pad["rel_scale"] <= 1.2 + 1e-9
    impossible = Pipeline(step2(flip=0.0, depth_range=(0.1, 0.2)), bodies)(ds[0], sample_rng(0, 0, 0))
    pad = impossible["augment"]["ops"][0]
    assert pad["fired"] and pad["fallback"] and pad["rel_scale"] == 1.0


def test_truncation_matches_the_renderer(ds, bodies):
    n = 0
    for _, out in augmented(ds, bodies, step2(flip=0.0, scale=(1.2, 1.2), min_image_overlap=0.0, keep="pelvis")):
        cut = (out["truncation"] > 0) & (out["truncation"] < 1)
        if not cut.any():
            continue
        fw = bodies.forward(out)
        r = render_bodies(fw["vertices"], bodies.faces(), out["K"], tuple(out["image_size"]))
        assert np.abs(out["truncation"] - r.truncation).max() < 0.02
        n += int(cut.sum())
    assert n > 0


def test_step1_crops_keep_aspect_and_layout(shards, bodies):
    from pmmd.data import Step1CropDataset

    cfg = {"maps": "render", "ops": [{"type": "SquareCrop", "size": 256, "context": 1.2}]}
    d = Step1CropDataset(shards, cfg)
    assert len(d) > 10
    for c in range(0, len(d), 3):
        i, k = d.items[c]
        src = d.shards[int(i)]["bbox_body"][k].astype(np.float64)
        rec = d.record(c)
        assert rec["image"].shape == (256, 256, 3) and len(rec["pelvis"]) == 1
        b = rec["bbox_body"][0].astype(np.float64)
        w, h = b[2] - b[0], b[3] - b[1]
        np.testing.assert_allclose(w / h, (src[2] - src[0]) / (src[3] - src[1]), rtol=1e-4)
        np.testing.assert_allclose(max(w, h), 256 / 1.2, rtol=1e-5)
        np.testing.assert_allclose((b[:2] + b[2:]) / 2, (128, 128), atol=0.01)
        fw = d.bodies.forward(rec)
        assert np.abs(whole_body_box(fw["vertices"], rec["K"])[0] - b).max() < 0.01
        assert set(np.unique(rec["instance"])) <= {0, 1, 255}


def test_rotation_moves_scene_exactly(ds, bodies):
    rec = ds[1]
    a, st = begin(rec, bodies)
    apply_rotation(a, st, 17.0)
    a = finish(a, st)
    fw = bodies.forward(a)
    np.testing.assert_allclose(project(fw["joints"], a["K"]), a["joints2d"][..., :2], atol=0.01)
    v0 = bodies.forward(rec)["vertices"]
    from pmmd.geometry.rotation import rot_z

    np.testing.assert_allclose(fw["vertices"], v0 @ rot_z(17.0).T, atol=2e-5)


def test_image_with_only_unlabelled_bodies(ds, bodies):
    """3DPW writes frames whose persons were all rejected: no person rows, their pixels 255 in the maps."""
    from pmmd.record import INSTANCE_UNLABELLED, PERSON_FIELD_NAMES

    rec = dict(ds[0])
    for k in PERSON_FIELD_NAMES:
        rec[k] = rec[k][:0]
    rec["instance"] = np.where(rec["instance"] > 0, INSTANCE_UNLABELLED, 0).astype(np.uint8)
    for maps in ("render", "warp"):
        out = Pipeline(step2(maps=maps), bodies)(rec, sample_rng(0, 0, 0))
        assert len(out["global_orient"]) == 0 and out["bbox_visible"].shape == (0, 4)
        assert (out["instance"] == INSTANCE_UNLABELLED).any() and set(np.unique(out["instance"])) <= {0, 255}


def test_swap_tables_are_involutions():
    for perm in (SMPL24_PERM, SMPL45_PERM, COCO18_PERM):
        assert np.array_equal(perm[perm], np.arange(len(perm))) and not np.array_equal(perm, np.arange(len(perm)))
    assert list(SMPL45_PERM[24:29]) == [24, 26, 25, 28, 27]
    with pytest.raises(ValueError):
        keypoint_permutation("unknown_format", 5)


def test_warp_depth_is_exact_on_a_plane_and_never_blends_a_jump():
    """maps: warp interpolates 1/z (exact for a planar facet) and takes nearest across a depth jump, even
    inside one body."""
    from pmmd.augment.warp import warp_depth_instance

    h, w = 120, 160
    v, u = np.mgrid[0:h, 0:w] + 0.5
    depth = (1.0 / (0.2 + 0.0004 * u + 0.0003 * v)).astype(np.float32)  # a sloped plane: 1/z affine in pixels
    inst = np.ones((h, w), np.uint8)
    A = np.array([[0.63, 0, 3.3], [0, 0.63, 1.7], [0, 0, 1.0]])
    d, i = warp_depth_instance(depth, inst, A, (80, 110))
    vv, uu = np.mgrid[0:80, 0:110] + 0.5
    src = np.linalg.inv(A) @ np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)])
    truth = (1.0 / (0.2 + 0.0004 * src[0] + 0.0003 * src[1])).reshape(80, 110)
    inside = (src[0] > 1) & (src[0] < w - 1) & (src[1] > 1) & (src[1] < h - 1)
    assert np.abs(d - truth).reshape(-1)[inside].max() < 1e-5 * truth.max()
    step = depth.copy()
    step[:, 80:] += 0.3  # a self-occlusion step inside the same body
    d, _ = warp_depth_instance(step, inst, A, (80, 110))
    near_jump = np.abs(src[0] - 80) < 1.5
    lo = truth.reshape(-1)[near_jump & inside]
    got = d.reshape(-1)[near_jump & inside]
    assert (np.minimum(np.abs(got - lo), np.abs(got - lo - 0.3)) < 0.01).all()  # one side or the other


@pytest.mark.parametrize("region", ["box", "rotated", "all"])
def test_color_jitter_matches_a_float_reference(region):
    """On the valid pixels only, whether they fill a box (worked on as that box), not (masked), or the image."""
    from pmmd.augment import ColorJitter

    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    valid = np.zeros((40, 50), bool)
    valid[5:35, 4:46] = True
    if region == "rotated":
        valid &= np.add.outer(np.arange(40), np.arange(50)) > 20
    elif region == "all":
        valid[:] = True
    gray_w = np.array([0.299, 0.587, 0.114])
    for s in range(20):
        rec = {"image": img.copy(), "valid": valid, "augment": {"ops": []}}
        ColorJitter(p=1.0, hue=0.0)(rec, np.random.default_rng(s))
        g = np.random.default_rng(s)
        g.random()
        fac = [g.uniform(0.8, 1.2), g.uniform(0.8, 1.2), g.uniform(0.8, 1.2), g.uniform(-0.0, 0.0)]
        x = img.astype(np.float64)
        for op in g.permutation(4):
            if op == 0:
                x = x * fac[0]
            elif op == 1:
                m = x[valid].mean()
                x = (x - m) * fac[1] + m
            elif op == 2:
                gr = (x @ gray_w)[..., None]
                x = (x - gr) * fac[2] + gr
        ref = np.clip(np.rint(x), 0, 255)
        out = rec["image"].astype(np.float64)
        assert np.abs(out - ref)[valid].max() <= 1 and (out != ref)[valid].mean() < 1e-3
        assert np.array_equal(rec["image"][~valid], img[~valid])


def test_color_jitter_hue_is_torchvision_hue_within_the_uint8_hsv_rounding():
    """The hue step (a uint8 HSV hue shift of round(h 180) steps of 2 degrees) against torchvision's float
    ``adjust_hue`` by the same h, on a photo-like image, valid pixels only: mean < 1 level, p99 <= 5, max <= 10
    (the 1-degree rounding of the shift and of the stored hue moves the middle channel of a saturated pixel by
    up to 255 / 60 levels each). Dropping the step or turning the wrong way is off by tens of levels."""
    import torch
    import torchvision.transforms.functional as TF

    from pmmd.augment import ColorJitter

    rng = np.random.default_rng(3)
    field = cv2.resize(rng.uniform(0, 255, (8, 10, 3)).astype(np.float32), (200, 160), interpolation=cv2.INTER_CUBIC)
    img = np.clip(field + rng.normal(0, 5, field.shape), 0, 255).astype(np.uint8)
    valid = np.zeros((160, 200), bool)
    valid[10:150, 7:190] = True
    err = []
    for s in range(12):
        rec = {"image": img.copy(), "valid": valid, "augment": {"ops": []}}
        ColorJitter(p=1.0, brightness=0, contrast=0, saturation=0, hue=0.05)(rec, np.random.default_rng(s))
        h = rec["augment"]["ops"][0]["h"]
        ref = TF.adjust_hue(torch.from_numpy(img.astype(np.float32) / 255).permute(2, 0, 1), h)
        err.append(np.abs(rec["image"] - 255 * ref.permute(1, 2, 0).numpy())[valid])
        assert np.array_equal(rec["image"][~valid], img[~valid])
    err = np.concatenate(err)
    assert err.mean() < 1 and np.percentile(err, 99) <= 5 and err.max() <= 10


def test_zbuffer_and_raycast_re_render_agree(ds, bodies):
    """``renderer: raycast`` (open3d, the reference) and the default z-buffer give the same augmented maps and
    truncation (the z-buffer's documented ties aside: none on these samples)."""
    n = 0
    for seed in (0, 1):
        cfg = step2(flip=0.5, rot=0.3)
        for (_, a), (_, b) in zip(augmented(ds, bodies, cfg, seeds=[seed]),
                                  augmented(ds, bodies, {**cfg, "renderer": "raycast"}, seeds=[seed])):
            assert a["augment"]["maps"] == b["augment"]["maps"]
            assert np.array_equal(a["instance"], b["instance"])
            assert np.abs(a["depth"] - b["depth"]).max() < 1e-4
            np.testing.assert_allclose(a["truncation"], b["truncation"], atol=1e-6)
            n += int((a["instance"] > 0).sum())
    assert n > 1000
    with pytest.raises(ValueError, match="renderer must be one of"):
        Pipeline({**step2(), "renderer": "opengl"}, bodies)


def test_bad_augmentation_configs_fail_at_construction():
    """Config mistakes surface when the pipeline is built (not per sample in a DataLoader worker), naming the op."""
    from pmmd.augment import Pipeline

    for cfg, text in (({"ops": 5}, "is a list of mappings"), ({"ops": [{"type": "Bogus"}]}, "unknown op 'Bogus'"),
                      ({"ops": [{"type": "Padding3D", "bogus": 1}]}, "op Padding3D:"),
                      ({"ops": [], "maps": "bogus"}, "maps must be one of render, warp, deferred")):
        with pytest.raises(ValueError, match=text):
            Pipeline(cfg)


def test_canonical_depth_is_the_same_on_every_canvas(ds, bodies):
    """A canvas half as large with f0 = canonical_focal_for(canvas) = 500 gives every body the canonical pelvis it
    has on 512 x 832 at f0 = 1000 (so depth ranges and translation losses mean the same on every canvas)."""
    from pmmd.geometry import canonical_focal_for

    def fitted(size):
        f0 = canonical_focal_for(size)
        return Pipeline({"canonical_focal": f0, "ops": [{"type": "Padding3D", "p": 0.0, "size": list(size)}]}, bodies)

    big, small = fitted((512, 832)), fitted((256, 416))
    assert canonical_focal_for((256, 416)) == 500.0 and canonical_focal_for((512, 832)) == 1000.0
    for i in range(len(ds)):
        a, b = big(ds[i], sample_rng(0, 0, i)), small(ds[i], sample_rng(0, 0, i))
        assert b["image"].shape[:2] == (256, 416) and np.array_equal(a["person_id"], b["person_id"])
        np.testing.assert_allclose(b["pelvis_canonical"], a["pelvis_canonical"], rtol=1e-5, atol=1e-5)


def test_padding3d_depth_range_is_in_the_targets_canonical_camera(ds, bodies):
    """Padding3D's depth range is read in the pipeline's canonical camera: at f0 = 500 a range that every body of
    the 256 x 416 canvas meets is met, as it is at f0 = 1000 on 512 x 832; an op f0 of its own is refused."""
    from pmmd.geometry import canonical_focal_for

    rec = ds[0]
    zs = []
    for size in ((512, 832), (256, 416)):
        cfg = {"canonical_focal": canonical_focal_for(size), "ops": [{"type": "Padding3D", "p": 0.0, "size": list(size)}]}
        zs.append(Pipeline(cfg, bodies)(rec, sample_rng(0, 0, 0))["pelvis_canonical"][:, 2])
    lo, hi = float(min(zs[0])) * 0.99, float(max(zs[0])) * 1.01
    cfg = {"canonical_focal": 500.0, "ops": [{"type": "Padding3D", "p": 1.0, "size": [256, 416],
                                             "scale": [1.0, 1.0], "depth_range": [lo, hi]}]}
    out = Pipeline(cfg, bodies)(rec, sample_rng(0, 0, 0))
    assert not out["augment"]["ops"][0]["fallback"]  # with f0 = 1000 here, every depth would be twice the range
    with pytest.raises(ValueError, match="differs from the config's canonical_focal"):
        Pipeline({"canonical_focal": 500.0, "ops": [{"type": "Padding3D", "f0": 1000.0}]}, bodies)
