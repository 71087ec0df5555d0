"""RotatePortrait: portrait images turned by 90 degrees onto the landscape canvas, with K, SMPL and every target
turned exactly (the reprojection properties of tests/augment/test_augment.py, on turned images)."""

from __future__ import annotations

import numpy as np
import pytest

from pmmd.augment import Pipeline, begin, body_models_for, finish, sample_rng
from pmmd.augment.core import apply_points
from pmmd.geometry import project, whole_body_box
from pmmd.render import render_bodies
from pmmd.shards import ShardDataset

from tests.helpers.augment import augmented, interior


def turned(pad: float = 1.0, flip: float = 0.5, direction: str = "random", maps: str = "render") -> dict:
    return {"maps": maps, "ops": [{"type": "RotatePortrait", "p": 1.0, "direction": direction, "only_portrait": False},
                                  {"type": "HorizontalFlip", "p": flip}, {"type": "Padding3D", "p": pad}]}


def test_turned_boxes_joints_and_maps_reproject(ds, bodies):
    n = {True: 0, False: 0}
    for k, (_rec, out) in enumerate(augmented(ds, bodies, turned(flip=0.0), seeds=range(4))):
        rot = next(o for o in out["augment"]["ops"] if o["op"] == "rotate90")
        n[rot["clockwise"]] += 1
        K = out["K"]
        assert K[0, 1] == 0 and K[1, 0] == 0 and np.array_equal(K[2], [0, 0, 1])
        if not len(out["pelvis"]):
            continue
        fw = bodies.forward(out)
        assert np.abs(whole_body_box(fw["vertices"], K) - out["bbox_body"]).max() < 0.01
        assert np.abs(project(fw["joints"], K) - out["joints2d"][..., :2]).max() < 0.01
        assert np.abs(project(out["joints3d"].astype(np.float64), K) - out["joints2d"][..., :2]).max() < 0.01
        if k % 3 == 0:  # depth and instance equal a fresh render of the turned bodies
            r = render_bodies(fw["vertices"], bodies.faces(), K, tuple(out["image_size"]), alone=False)
            ok = interior(r.instance) & (out["instance"] < 255)
            assert ok.sum() > 100 and np.abs(out["depth"] - r.depth)[ok].max() < 1e-3
            assert (out["instance"][ok] == r.instance[ok]).all()
    assert n[True] > 0 and n[False] > 0


@pytest.mark.parametrize("clockwise", [True, False])
def test_turn_alone_is_an_exact_pixel_permutation(ds, bodies, clockwise):
    rec = ds[2]
    out = Pipeline(turned(pad=0.0, flip=0.0, direction="cw" if clockwise else "ccw", maps="warp"), bodies)(
        rec, sample_rng(0, 0, 0))
    # without Padding3D's fit the canvas is fitted: use the bare op instead
    from pmmd.augment import apply_rotate90

    a, st = begin(rec, bodies)
    apply_rotate90(a, st, clockwise)
    a = finish(a, st, maps="warp")
    k = -1 if clockwise else 1
    for key in ("image", "depth", "instance"):
        assert np.array_equal(a[key], np.rot90(rec[key], k)), key
    h, w = rec["image_size"]
    M = np.array([[0, -1, h], [1, 0, 0], [0, 0, 1.0]]) if clockwise else np.array([[0, 1, 0], [-1, 0, w], [0, 0, 1.0]])
    np.testing.assert_allclose(a["joints2d"][..., :2], apply_points(M, rec["joints2d"][..., :2]), atol=1e-4)
    np.testing.assert_allclose(project(a["joints3d"].astype(np.float64), a["K"]),
                               apply_points(M, project(rec["joints3d"].astype(np.float64), rec["K"])), atol=1e-3)
    np.testing.assert_allclose(a["bbox_body"], _box(M, rec["bbox_body"]), atol=1e-3)
    assert np.array_equal(a["visible_pixels"], rec["visible_pixels"])
    np.testing.assert_allclose(np.linalg.norm(a["pelvis"], axis=1), np.linalg.norm(rec["pelvis"], axis=1), rtol=1e-6)
    assert out["image"].shape == (512, 832, 3)


def _box(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = apply_points(M, np.stack([b[:, [0, 1]], b[:, [2, 3]]], 1))
    return np.concatenate([c.min(1), c.max(1)], -1)


def test_3dpw_portrait_frames_fill_the_canvas(pw3d_official):
    """3DPW's portrait frames: turned by default when the option is on, landscape ones untouched."""
    d = ShardDataset(pw3d_official)
    bm = body_models_for(d)
    on = Pipeline({"maps": "render", "ops": [{"type": "RotatePortrait", "p": 1.0}, {"type": "Padding3D", "p": 0.0}]},
                  bm)
    off = Pipeline({"maps": "render", "ops": [{"type": "Padding3D", "p": 0.0}]}, bm)
    seen = {"portrait": 0, "landscape": 0}
    for i in range(0, len(d), max(1, len(d) // 8)):
        rec = d[i]
        h, w = rec["image_size"]
        a, b = on(rec, sample_rng(0, 0, i)), off(rec, sample_rng(0, 0, i))
        ops = [o["op"] for o in a["augment"]["ops"]]
        if h > w:
            seen["portrait"] += 1
            assert "rotate90" in ops and a["valid"].mean() > 2 * b["valid"].mean()
        else:
            seen["landscape"] += 1
            assert "rotate90" not in ops and np.array_equal(a["image"], b["image"])
        if len(a["pelvis"]):
            fw = bm.forward(a)
            assert np.abs(whole_body_box(fw["vertices"], a["K"]) - a["bbox_body"]).max() < 0.01
            np.testing.assert_allclose(project(a["joints3d"].astype(np.float64), a["K"]),
                                       apply_points(a["augment"]["A"], project(rec["joints3d"].astype(np.float64),
                                                                               rec["K"])), atol=1e-3)
    assert seen["portrait"] and seen["landscape"]
