"""The z-buffer (numba, and its torch twin) against the open3d ray caster and against exact constructions:
the top-left fill rule, the equal-depth tie rule, perspective-correct depth and near-plane clipping."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
import trimesh

from pmmd.render import check_renderer, render_bodies
from pmmd.render.torch_zbuffer import render_batch

UNIT_K = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # z = 1: camera (X, Y) = pixel (u, v)


def zb(verts, faces, K, size, **kw):
    return render_bodies(verts, faces, K, size, renderer="zbuffer", **kw)


def torch_render(verts, faces, K, size, cull=False, valid=None):
    out = render_batch(torch.as_tensor(np.asarray(verts, np.float64)), torch.as_tensor(np.asarray(faces)),
                       torch.as_tensor(K), size, cull_backfaces=cull, valid=valid)
    return {k: v.numpy() for k, v in out.items()}


@pytest.fixture(scope="module")
def people(standin_model):
    """10 posed stand-in bodies at 3-12 m that overlap, two of them straddling the image border."""
    rng = np.random.default_rng(3)
    n = 10
    z = np.sort(rng.uniform(3.0, 12.0, n))
    x = rng.uniform(-0.3, 0.3, n) * z
    x[:2] = [-0.45 * z[0], 0.42 * z[1]]
    from scipy.spatial.transform import Rotation

    go = np.stack([(Rotation.from_euler("x", np.pi) * Rotation.from_euler("y", a)).as_rotvec()
                   for a in rng.uniform(-np.pi, np.pi, n)])
    with torch.no_grad():
        out = standin_model(betas=torch.tensor(rng.normal(0, 0.8, (n, 10)), dtype=torch.float32),
                            global_orient=torch.tensor(go, dtype=torch.float32),
                            body_pose=torch.tensor(rng.normal(0, 0.15, (n, 69)), dtype=torch.float32),
                            transl=torch.tensor(np.stack([x, rng.uniform(0.2, 0.5, n), z], 1), dtype=torch.float32))
    K = np.array([[520.0, 0.0, 207.3], [0.0, 500.0, 131.9], [0.0, 0.0, 1.0]])
    return out["vertices"].numpy().astype(np.float64), np.asarray(standin_model.faces), K, (256, 416)


@pytest.mark.parametrize("cull", [False, True])
def test_matches_raycast_on_posed_bodies(people, cull):
    verts, faces, K, size = people
    z = zb(verts, faces, K, size, cull_backfaces=cull)
    r = render_bodies(verts, faces, K, size, renderer="raycast", threads=1, cull_backfaces=cull)
    # measured: 0 pixels differ on this scene (and on benchmarks/bench_render.py's, 832 x 512)
    assert (z.instance != r.instance).sum() == 0
    assert np.abs(z.depth - r.depth).max() < 1e-4
    assert (z.visible_pixels > 50).sum() >= 8
    for name in ("visible_pixels", "alone_pixels", "bbox_visible", "bbox_body"):
        np.testing.assert_array_equal(getattr(z, name), getattr(r, name), err_msg=name)
    assert ((z.truncation > 0) & (z.truncation < 1)).sum() >= 2
    np.testing.assert_allclose(z.truncation, r.truncation, atol=1e-6)
    np.testing.assert_allclose(z.occlusion, r.occlusion, atol=1e-6)


def square(x0, y0, x1, y1, z=1.0):
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], np.float64)


def test_top_left_fill_rule():
    """A 4 x 4 px square whose edges and diagonal run through pixel centres, as two bodies (one triangle
    each): every covered centre belongs to exactly one triangle, the top and left edges are in, the right and
    bottom edges out, and the diagonal goes to the triangle for which it is a left edge."""
    q = square(2.5, 1.5, 6.5, 5.5)
    verts = [q[[0, 1, 2]], q[[0, 2, 3]]]  # upper-right and lower-left triangles
    faces = [np.array([[0, 1, 2]])] * 2
    rr, cc = np.mgrid[0:8, 0:9]
    inside = (rr >= 1) & (rr <= 4) & (cc >= 2) & (cc <= 5)
    expect = np.where(inside, np.where(cc - 2 >= rr - 1, 1, 2), 0)
    res = zb(verts, faces, UNIT_K, (8, 9))
    assert np.array_equal(res.instance, expect)
    assert res.alone_pixels.tolist() == [10, 6] and res.visible_pixels.tolist() == [10, 6]
    t = torch_render(np.stack(verts)[None], faces[0], UNIT_K, (8, 9))
    assert np.array_equal(t["instance"][0], expect) and t["alone_pixels"][0].tolist() == [10, 6]
    # one body holding both triangles: no centre counted twice, none missed
    one = zb([q], np.array([[0, 1, 2], [0, 2, 3]]), UNIT_K, (8, 9))
    assert np.array_equal(one.instance, inside.astype(np.uint8)) and one.alone_pixels.tolist() == [16]


def test_equal_depth_tie_goes_to_the_lower_body_index():
    q = square(1.2, 1.3, 6.7, 5.1, z=2.0)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    small = square(2.2, 2.3, 4.7, 4.1, z=2.0)  # coplanar, inside q
    for verts, labels in (([q, small], {1}), ([small, q], {1, 2})):
        res = zb(verts, f, UNIT_K, (7, 8))
        t = torch_render(np.stack(verts)[None], f, UNIT_K, (7, 8))
        assert set(np.unique(res.instance[res.instance > 0])) == labels
        assert np.array_equal(t["instance"][0], res.instance)
        assert res.alone_pixels.tolist() == t["alone_pixels"][0].tolist()
    # small drawn first keeps its pixels at equal depth
    assert res.visible_pixels[0] == res.alone_pixels[0] > 0


def test_depth_is_perspective_correct():
    """A slanted triangle (3.4 to 7 m in the image): depth equals the exact ray-plane intersection at every centre (a
    screen-affine z instead of 1/z would be off by decimetres)."""
    K = np.array([[300.0, 0.0, 40.0], [0.0, 280.0, 30.0], [0.0, 0.0, 1.0]])
    tri = np.array([[-1.0, -0.8, 2.0], [6.0, -2.0, 12.0], [-1.5, 4.0, 7.0]])
    h, w = 60, 80
    res = zb([tri], np.array([[0, 1, 2]]), K, (h, w))
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    r, c = np.mgrid[0:h, 0:w]
    d = np.stack([c + 0.5, r + 0.5, np.ones((h, w))], -1) @ np.linalg.inv(K).T
    d /= d[..., 2:]
    t_ref = (tri[0] @ n) / (d @ n)
    hit = res.instance == 1
    assert hit.sum() > 1000 and np.ptp(res.depth[hit]) > 3
    assert np.abs(res.depth[hit] - t_ref[hit]).max() < 1e-5 * 12
    t = torch_render(tri[None, None], np.array([[0, 1, 2]]), K, (h, w))
    assert np.array_equal(t["instance"][0], res.instance) and np.abs(t["depth"][0] - res.depth).max() <= 1e-6


def test_near_plane_clipping_matches_raycast():
    """Bodies crossing z = 0 (an augmented view can put a body partly behind the camera): clipped at the near
    plane, they match the ray caster and leave no garbage (no negative, infinite or huge depths)."""
    K = np.array([[180.0, 0.0, 77.3], [0.0, 170.0, 61.9], [0.0, 0.0, 1.0]])
    cross = trimesh.creation.icosphere(subdivisions=4, radius=0.4).apply_translation((0.45, 0.0, 0.1))
    front = trimesh.creation.icosphere(subdivisions=4, radius=0.4).apply_translation((-0.5, 0.1, 2.5))
    floor = np.array([[-3.0, 0.9, -4.0], [3.0, 0.9, -4.0], [3.0, 0.9, 25.0], [-3.0, 0.9, 25.0]])
    verts = [cross.vertices, front.vertices, floor]
    faces = [cross.faces, front.faces, np.array([[0, 2, 1], [0, 3, 2]])]
    z = zb(verts, faces, K, (120, 160))
    r = render_bodies(verts, faces, K, (120, 160), renderer="raycast")
    assert (z.instance != r.instance).sum() == 0
    assert np.abs(z.depth - r.depth).max() < 1e-4
    assert np.array_equal(z.alone_pixels, r.alone_pixels) and (z.visible_pixels > 100).all()
    assert np.isfinite(z.depth).all() and z.depth.min() >= 0 and z.depth.max() < 30
    for cull in (False, True):  # the torch twin clips the same way
        zc = zb(verts[:2], faces[0], K, (120, 160), cull_backfaces=cull)
        t = torch_render(np.stack(verts[:2])[None], faces[0], K, (120, 160), cull=cull)
        assert np.array_equal(t["instance"][0], zc.instance)
        assert np.abs(t["depth"][0] - zc.depth).max() <= 1e-6


def test_torch_equals_numba_batched(people):
    """Two images of one batch (other K, one body masked out as padding), culling on and off."""
    verts, faces, K, size = people
    K2 = K.copy()
    K2[:2] *= 0.8
    V = torch.as_tensor(np.stack([verts, verts[::-1] + [0.3, 0.0, 0.5]]))
    valid = torch.ones(2, len(verts), dtype=torch.bool)
    valid[1, 4] = False
    for cull in (False, True):
        t = render_batch(V, torch.as_tensor(faces), torch.as_tensor(np.stack([K, K2])), size, valid=valid,
                         cull_backfaces=cull, chunk=1 << 16)
        for b, (kb, keep) in enumerate(((K, np.arange(len(verts))), (K2, np.flatnonzero(valid[1].numpy())))):
            ref = zb(V[b].numpy()[keep], faces, kb, size, cull_backfaces=cull)
            lut = np.r_[0, keep + 1].astype(np.uint8)
            assert np.array_equal(t["instance"][b].numpy(), lut[ref.instance])
            assert np.abs(t["depth"][b].numpy() - ref.depth).max() < 1e-4
            assert np.array_equal(t["alone_pixels"][b].numpy()[keep], ref.alone_pixels)
            assert np.array_equal(t["visible_pixels"][b].numpy()[keep], ref.visible_pixels)
        assert t["alone_pixels"][1, 4] == 0 and t["visible_pixels"][1, 4] == 0


def test_import_compiles_nothing(tmp_path):
    code = ("import sys, json; import pmmd.render, pmmd.augment, pmmd.converters.records, pmmd.body, pmmd.shards, "
            "pmmd.cache; print(json.dumps({m: m in sys.modules for m in ('numba', 'open3d')}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"numba": False, "open3d": False}


def _compile_a_kernel(env: dict) -> dict:
    """Compile (and run) one cached kernel in a fresh process with ``env``; numba's folder and the variable there."""
    code = ("import json, os, numpy as np; from numba.core import config; "
            "from pmmd.body.lbs_kernel import rodrigues; rodrigues(np.zeros((1, 3)), np.empty((1, 3, 3))); "
            "print(json.dumps([config.CACHE_DIR, os.environ.get('NUMBA_CACHE_DIR')]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_kernels_are_cached_under_pmmd_cache_unless_numba_cache_dir_is_given(tmp_path):
    """pmmd.cache.use_numba_cache sets numba's config, not the environment; a user's NUMBA_CACHE_DIR wins."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PMMD_CACHE"] = str(tmp_path / "pmmd")
    folder, variable = _compile_a_kernel(env)
    assert folder == str(tmp_path / "pmmd" / "numba") and variable is None
    assert list((tmp_path / "pmmd" / "numba").rglob("*.nbi")) and list((tmp_path / "pmmd" / "numba").rglob("*.nbc"))
    env.update(PMMD_CACHE=str(tmp_path / "pmmd2"), NUMBA_CACHE_DIR=str(tmp_path / "user"))
    assert _compile_a_kernel(env) == [str(tmp_path / "user")] * 2
    assert list((tmp_path / "user").rglob("*.nbi")) and not (tmp_path / "pmmd2" / "numba").exists()


def test_renderer_names():
    assert check_renderer(None) == "zbuffer" and check_renderer("raycast") == "raycast"
    with pytest.raises(ValueError, match="renderer must be one of zbuffer, raycast"):
        render_bodies([square(0, 0, 1, 1)], np.array([[0, 1, 2]]), UNIT_K, (4, 4), renderer="opengl")


def test_non_finite_vertices_draw_nothing():
    """A body with NaN / inf vertices covers no pixel and leaves the others untouched (no garbage)."""
    q = square(1.2, 1.3, 6.7, 5.1, z=2.0)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    inf, nan = np.inf, np.nan
    bad = np.array([[nan, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0],
                    [0.5, 0.5, 1.0], [inf, 0.5, 1.0], [0.5, 5.5, 1.0]])
    ref = zb([q], f, UNIT_K, (7, 8))
    with np.errstate(invalid="ignore"):  # bbox_body of the NaN body: NaN
        res = zb([bad, q], [np.array([[0, 1, 2], [3, 4, 5]]), f], UNIT_K, (7, 8))
    assert res.visible_pixels[0] == res.alone_pixels[0] == 0
    assert np.array_equal(res.instance, np.where(ref.instance > 0, 2, 0)) and np.array_equal(res.depth, ref.depth)
    t = render_batch(torch.as_tensor(bad)[None, None], torch.as_tensor([[0, 1, 2], [3, 4, 5]]),
                     torch.as_tensor(UNIT_K), (7, 8), cull_backfaces=False)
    assert t["alone_pixels"].tolist() == [[0]] and not t["instance"].any()


def test_mask_boxes_are_the_visible_boxes_of_the_instance_map():
    from pmmd.render.common import visible_boxes
    from pmmd.render.torch_zbuffer import mask_boxes

    rng = np.random.default_rng(4)
    inst = rng.integers(0, 4, (37, 53)).astype(np.uint8) * (rng.random((37, 53)) < 0.05)
    inst[inst == 2] = 0  # person 2 has no pixel
    masks = torch.from_numpy(np.stack([inst == k + 1 for k in range(4)]))
    want = visible_boxes(inst, 4)
    assert np.isnan(want[1]).all()
    np.testing.assert_array_equal(mask_boxes(masks).numpy(), want)
    assert mask_boxes(masks, empty=0.0)[1].tolist() == [0.0, 0.0, 0.0, 0.0]
