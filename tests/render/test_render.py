"""pmmd.render against independent references: analytic ray-sphere / ray-plane hits and a numpy
Moller-Trumbore ray caster, both with rays built here from K (not from pmmd.render.rays). Every test runs
with both renderers (``render_bodies``'s default switched to each)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh

from pmmd.render import RayRenderer, render_bodies

H, W = 120, 160
K = np.array([[180.0, 0.0, 77.3], [0.0, 170.0, 61.9], [0.0, 0.0, 1.0]])  # fx != fy, off-centre


@pytest.fixture(autouse=True, scope="module", params=["zbuffer", "raycast"])
def renderer(request):
    import pmmd.render.api as api

    old, api.DEFAULT_RENDERER = api.DEFAULT_RENDERER, request.param
    yield request.param
    api.DEFAULT_RENDERER = old


def pixel_dirs(K: np.ndarray, h: int, w: int) -> np.ndarray:
    """(h, w, 3) directions through pixel centres (c + 0.5, r + 0.5), scaled to d_z = 1."""
    r, c = np.mgrid[0:h, 0:w]
    pts = np.stack([c + 0.5, r + 0.5, np.ones((h, w))], -1)
    d = pts @ np.linalg.inv(K).T
    return d / d[..., 2:3]


def ray_sphere(d: np.ndarray, centre, radius: float) -> np.ndarray:
    """First hit distance along rays (origin 0) with a sphere; inf on a miss."""
    c = np.asarray(centre, float)
    a = np.einsum("...i,...i", d, d)
    b = np.einsum("...i,i", d, c)
    disc = b * b - a * (c @ c - radius * radius)
    t = (b - np.sqrt(np.maximum(disc, 0))) / a
    return np.where(disc >= 0, t, np.inf)


def inner_radius(mesh: trimesh.Trimesh, centre) -> float:
    """Smallest distance from the centre to any face plane: the mesh lies in the shell [this, R]."""
    v, f = mesh.vertices - np.asarray(centre), mesh.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return float(np.abs(np.einsum("ij,ij->i", n, v[f[:, 0]])).min())


def moller_trumbore(d: np.ndarray, tris: np.ndarray):
    """Exact first hits of rays d (N, 3) from the origin with triangles (T, 3, 3), float64.

    Returns (t, tri index, margin): margin is the smallest barycentric distance to an edge of the hit
    triangle (small margins are rays through an edge, where two casters may legitimately disagree)."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    best_t = np.full(len(d), np.inf)
    best_i = np.full(len(d), -1)
    best_m = np.full(len(d), np.inf)
    for s in range(0, len(d), 2048):
        dd = d[s:s + 2048, None, :]
        p = np.cross(dd, e2[None])
        det = np.einsum("rti,ti->rt", p, e1)
        ok = np.abs(det) > 1e-15
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = -v0[None]
        u = np.einsum("ti,rti->rt", tv[0], p) * inv
        q = np.cross(tv, e1[None])
        v = np.einsum("rti,rti->rt", dd, q) * inv
        t = np.einsum("ti,rti->rt", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(hit, t, np.inf)
        i = np.argmin(t, axis=1)
        rows = np.arange(len(i))
        best_t[s:s + 2048] = t[rows, i]
        best_i[s:s + 2048] = np.where(np.isfinite(t[rows, i]), i, -1)
        ui, vi = u[rows, i], v[rows, i]
        best_m[s:s + 2048] = np.minimum(np.minimum(ui, vi), 1 - ui - vi)
    return best_t, best_i, best_m


def sphere(centre, radius=0.4, sub=5) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    m.apply_translation(centre)
    return m


# Three overlapping spheres in front of a wall (the front face of a box centred on the optical axis, so
# that only that face is visible: a plane at z = 4.5).
CENTRES = [(0.0, 0.0, 3.0), (0.45, 0.15, 3.6), (-0.55, -0.2, 3.3)]
RADIUS = 0.4
WALL_Z = 4.5


def scene_bodies(sub=5):
    meshes = [sphere(c, RADIUS, sub) for c in CENTRES]
    box = trimesh.creation.box(extents=(8.0, 8.0, 1.0))
    box.apply_translation((0.0, 0.0, WALL_Z + 0.5))
    meshes.append(box)
    return meshes


def analytic_reference(d: np.ndarray, r_in: float):
    """Per surface: (t_out, t_in) bounds of where the tessellated surface can be hit; wall exact."""
    lo, hi = [], []
    for c in CENTRES:
        lo.append(ray_sphere(d, c, RADIUS))   # the mesh cannot be hit before entering the outer sphere
        hi.append(ray_sphere(d, c, r_in))     # ...and is hit by the time the ray enters the inner one
    wall = np.where(np.abs(d[..., 0] * WALL_Z) < 4.0, WALL_Z, np.inf)  # |X| < 4 at z = 4.5 (|Y| too)
    wall = np.where(np.abs(d[..., 1] * WALL_Z) < 4.0, wall, np.inf)
    lo.append(wall)
    hi.append(wall)
    return np.stack(lo), np.stack(hi)


@pytest.fixture(scope="module")
def rendered(renderer):
    meshes = scene_bodies()
    res = render_bodies([m.vertices for m in meshes], [m.faces for m in meshes], K, (H, W))
    return meshes, res


def test_depth_and_instance_match_analytic(rendered):
    meshes, res = rendered
    d = pixel_dirs(K, H, W)
    r_in = inner_radius(meshes[0], CENTRES[0])
    assert RADIUS - r_in < 2e-4  # tessellation shell of icosphere(5), R = 0.4: 0.11 mm
    lo, hi = analytic_reference(d, r_in)
    assert res.depth.dtype == np.float32 and res.instance.dtype == np.uint8

    # A pixel's label is certain when one surface's latest possible hit precedes every other's earliest.
    order = np.argsort(lo, axis=0)
    first = order[0]
    first_hi = np.take_along_axis(hi, first[None], 0)[0]
    second_lo = np.take_along_axis(lo, order[1][None], 0)[0]
    certain = np.isfinite(first_hi) & (first_hi < second_lo)
    # Exclude pixels within 1 px of a silhouette boundary of the outer-sphere labels.
    label = np.where(np.isfinite(lo.min(0)), first + 1, 0)
    pad = np.pad(label, 1, mode="edge")
    near_edge = np.zeros_like(certain)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near_edge |= pad[1 + dr:1 + dr + H, 1 + dc:1 + dc + W] != label
    check = certain & ~near_edge
    assert check.mean() > 0.9
    assert np.array_equal(res.instance[check], label[check])
    # Depth within the tessellation bounds everywhere it is certain, and within 1 mm of the sphere.
    t = res.depth.astype(np.float64)
    assert np.all(t[certain] >= np.take_along_axis(lo, first[None], 0)[0][certain] - 1e-5)
    assert np.all(t[certain] <= first_hi[certain] + 1e-5)
    assert np.abs(t[check] - np.take_along_axis(lo, first[None], 0)[0][check]).max() < 1e-3
    # The wall is exact (planar): float32 rounding only.
    wall = check & (label == 4)
    assert wall.sum() > 1000
    assert np.abs(t[wall] - WALL_Z).max() < 1e-5
    assert np.all(res.depth[label == 0] == 0) and np.all(res.instance[label == 0] == 0)


def test_matches_exact_triangle_caster():
    meshes = scene_bodies(sub=2)
    h, w = 60, 80
    k = K.copy()
    k[:2] *= 0.5
    res = render_bodies([m.vertices for m in meshes], [m.faces for m in meshes], k, (h, w))
    tris = np.concatenate([m.vertices[m.faces] for m in meshes])
    owner = np.concatenate([np.full(len(m.faces), i + 1) for i, m in enumerate(meshes)])
    t, i, margin = moller_trumbore(pixel_dirs(k, h, w).reshape(-1, 3), tris)
    ref_inst = np.where(i >= 0, owner[i], 0).reshape(h, w)
    ref_depth = np.where(np.isfinite(t), t, 0).reshape(h, w)
    clear = (margin > 1e-4).reshape(h, w) | (ref_inst == 0)
    assert clear.mean() > 0.97
    assert np.array_equal(res.instance[clear], ref_inst[clear])
    assert np.abs(res.depth[clear] - ref_depth[clear]).max() < 1e-5


def test_alone_occlusion_and_boxes(rendered):
    meshes, res = rendered
    d = pixel_dirs(K, H, W)
    r_in = inner_radius(meshes[0], CENTRES[0])
    for k, c in enumerate(CENTRES):
        n_in = int(np.isfinite(ray_sphere(d, c, r_in)).sum())
        n_out = int(np.isfinite(ray_sphere(d, c, RADIUS)).sum())
        assert n_in <= res.alone_pixels[k] <= n_out
        # Exactly what rendering the body by itself gives.
        solo = render_bodies([meshes[k].vertices], meshes[k].faces, K, (H, W))
        assert res.alone_pixels[k] == solo.visible_pixels[0]
    # Occlusion against analytic counts (outer spheres, wall hidden behind all).
    lo, _ = analytic_reference(d, r_in)
    label = np.where(np.isfinite(lo.min(0)), np.argmin(lo, 0) + 1, 0)
    for k, c in enumerate(CENTRES):
        vis = (label == k + 1).sum()
        alone = np.isfinite(ray_sphere(d, c, RADIUS)).sum()
        assert abs(res.occlusion[k] - (1 - vis / alone)) < 0.02
        assert res.visible_pixels[k] == (res.instance == k + 1).sum()
    assert res.occlusion[0] == pytest.approx(0.0, abs=1e-6)  # the front sphere is unoccluded
    assert 0.2 < res.occlusion[1] < 0.9 and 0.05 < res.occlusion[2] < 0.9
    assert res.alone_pixels[3] == H * W  # the wall fills the image
    # Visible boxes: from the instance map, and for the unoccluded sphere, from the analytic disk.
    for k in range(4):
        rr, cc = np.nonzero(res.instance == k + 1)
        assert np.array_equal(res.bbox_visible[k], [cc.min(), rr.min(), cc.max() + 1, rr.max() + 1])
    rr, cc = np.nonzero(np.isfinite(ray_sphere(d, CENTRES[0], RADIUS)))
    assert np.abs(res.bbox_visible[0] - [cc.min(), rr.min(), cc.max() + 1, rr.max() + 1]).max() <= 1
    assert np.all(res.truncation[:3] == 0.0)
    # The wall's silhouette is its front face, a projected rectangle mostly outside the image.
    wall_area = (8.0 * K[0, 0] / WALL_Z) * (8.0 * K[1, 1] / WALL_Z)
    assert abs(res.truncation[3] - (1 - H * W / wall_area)) < 0.005


def analytic_truncation(centre, radius, k, h, w, n=1500) -> float:
    """Share of a sphere's projected disk outside the image, by dense analytic sampling."""
    m = sphere(centre, radius, 5)
    uv = m.vertices @ k.T
    uv = uv[:, :2] / uv[:, 2:]
    (x0, y0), (x1, y1) = uv.min(0) - 2, uv.max(0) + 2
    uu, vv = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    d = np.stack([uu, vv, np.ones_like(uu)], -1) @ np.linalg.inv(k).T
    hit = np.isfinite(ray_sphere(d, centre, radius))
    out = (uu < 0) | (uu >= w) | (vv < 0) | (vv >= h)
    return float((hit & out).sum() / hit.sum())


@pytest.mark.parametrize("centre,radius", [
    ((-1.05, 0.1, 3.0), 0.4),   # small projected box: outside grid at pixel spacing
    ((0.5, 0.4, 1.3), 0.6),     # projected box of ~190 px: coarser grid than pixels
])
def test_truncation_straddling_border(centre, radius):
    m = sphere(centre, radius)
    res = render_bodies([m.vertices], m.faces, K, (H, W))
    ref = analytic_truncation(centre, radius, K, H, W)
    assert 0.05 < ref < 0.95
    x0, y0, x1, y1 = res.bbox_body[0]
    assert (np.sqrt((x1 - x0) * (y1 - y0)) > 128) == (radius > 0.5)
    assert 0 < res.truncation[0] < 1
    assert abs(res.truncation[0] - ref) < 0.01
    assert res.occlusion[0] == 0.0 and res.visible_pixels[0] == res.alone_pixels[0] > 0


def test_body_fully_outside_and_behind():
    out = sphere((3.0, 0.0, 3.0), 0.4)          # right of the image
    behind = sphere((0.0, 0.0, -2.0), 0.4)      # behind the camera
    cross = sphere((0.2, 0.0, 0.1), 0.3)        # straddles z = 0, in front of the camera in part
    front = sphere((0.0, 0.0, 3.0), 0.4)
    bodies = [front.vertices, out.vertices, behind.vertices, cross.vertices]
    res = render_bodies(bodies, front.faces, K, (H, W))
    assert res.visible_pixels[1] == 0 and res.alone_pixels[1] == 0
    assert np.isnan(res.occlusion[1]) and np.all(np.isnan(res.bbox_visible[1]))
    assert res.truncation[1] == 1.0
    assert res.visible_pixels[2] == 0 and np.isnan(res.truncation[2]) and np.all(np.isnan(res.bbox_body[2]))
    assert np.isnan(res.truncation[3]) and np.all(np.isnan(res.bbox_body[3]))  # z <= 0 vertices: NaN
    solo = render_bodies([cross.vertices], front.faces, K, (H, W))
    assert res.alone_pixels[3] == solo.visible_pixels[0] > 0


def test_no_bodies():
    for verts in (np.zeros((0, 10, 3)), []):
        res = render_bodies(verts, np.zeros((0, 3), np.int64), K, (H, W))
        assert res.depth.shape == (H, W) and res.depth.dtype == np.float32 and not res.depth.any()
        assert res.instance.shape == (H, W) and res.instance.dtype == np.uint8 and not res.instance.any()
        for name in ("visible_pixels", "alone_pixels", "occlusion", "truncation"):
            assert getattr(res, name).shape == (0,)
        assert res.bbox_visible.shape == (0, 4) and res.bbox_body.shape == (0, 4)


def test_pixel_centre_convention():
    """Edges at u = 10.25 and v = 5.25: with centres at c + 0.5, column 10 and row 5 are hit; with
    centres at integers they would not be. A 0.2 px triangle around (7.5, 3.5) hits exactly pixel (3, 7)."""
    k = np.array([[100.0, 0.0, 20.0], [0.0, 80.0, 10.0], [0.0, 0.0, 1.0]])
    z = 2.0

    def back(u, v):  # camera point at depth z projecting to (u, v)
        return [(u - k[0, 2]) * z / k[0, 0], (v - k[1, 2]) * z / k[1, 1], z]

    quad = np.array([back(10.25, 5.25), back(30.0, 5.25), back(30.0, 20.0), back(10.25, 20.0)])
    quad_f = np.array([[0, 1, 2], [0, 2, 3]])
    tiny = np.array([back(7.4, 3.4), back(7.6, 3.4), back(7.5, 3.6)])
    tiny[:, 2] = 1.0  # nearer than the quad, same projection scaled
    tiny[:, :2] *= 0.5
    res = render_bodies([quad, tiny], [quad_f, np.array([[0, 1, 2]])], k, (16, 24))
    inst = res.instance
    expect = np.zeros_like(inst)
    expect[5:, 10:] = 1
    expect[3, 7] = 2
    assert np.array_equal(inst, expect)
    assert np.all(res.bbox_visible[0] == [10, 5, 24, 16])
    assert np.all(np.abs(res.depth[inst == 1] - z) < 1e-6)
    tiny_px = np.argwhere(inst == 2)
    assert tiny_px.tolist() == [[3, 7]]
    assert np.all(res.bbox_visible[1] == [7, 3, 8, 4])


def test_pixel_centre_convention_quad_only():
    k = np.array([[100.0, 0.0, 20.0], [0.0, 80.0, 10.0], [0.0, 0.0, 1.0]])
    z = 2.0
    u0, v0 = 10.25, 5.25
    quad = np.array([[(u - 20.0) * z / 100, (v - 10.0) * z / 80, z]
                     for u, v in [(u0, v0), (30, v0), (30, 20), (u0, 20)]])
    res = render_bodies([quad], np.array([[0, 1, 2], [0, 2, 3]]), k, (16, 24))
    expect = np.zeros((16, 24), np.uint8)
    expect[5:, 10:] = 1
    assert np.array_equal(res.instance, expect)
    # Moving the edge past the centre (10.5 -> 10.55) drops column 10.
    quad[[0, 3], 0] = (10.55 - 20.0) * z / 100
    res = render_bodies([quad], np.array([[0, 1, 2], [0, 2, 3]]), k, (16, 24))
    assert not res.instance[:, 10].any() and res.instance[8, 11] == 1


def test_backface_culling_and_threads_agree(rendered):
    meshes, res = rendered
    spheres = meshes[:3]
    flipped = spheres[2].copy()
    flipped.invert()  # inward-wound: culling must detect the orientation
    verts = [m.vertices for m in spheres[:2]] + [flipped.vertices]
    faces = [m.faces for m in spheres[:2]] + [flipped.faces]
    base = render_bodies(verts, faces, K, (H, W))
    for kw in (dict(cull_backfaces=True), dict(threads=1)):
        other = render_bodies(verts, faces, K, (H, W), **kw)
        assert np.array_equal(other.instance, base.instance)
        assert np.array_equal(other.depth, base.depth)
        assert np.array_equal(other.alone_pixels, base.alone_pixels)
        np.testing.assert_array_equal(other.truncation, base.truncation)


def test_alone_false_and_reuse():
    m = sphere((0.0, 0.0, 3.0))
    r = RayRenderer(threads=1)
    res = r.render([m.vertices], m.faces, K, (H, W), alone=False)
    assert res.alone_pixels[0] == -1 and np.isnan(res.occlusion[0]) and np.isnan(res.truncation[0])
    assert res.visible_pixels[0] > 0
    grid = r._rays.get(K, H, W)
    r.render([m.vertices], m.faces, K, (H, W))
    assert r._rays.get(K, H, W) is grid  # ray grid cached per (K, H, W)
    with pytest.raises(ValueError, match="at most 255 bodies"):
        render_bodies([m.vertices] * 256, m.faces, K, (H, W))


_OVERLAY_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np, trimesh
    from pmmd.render import render_overlay
    d = json.loads(sys.argv[1])
    K = np.array(d["K"]); h, w = d["size"]
    meshes = [trimesh.creation.icosphere(subdivisions=5, radius=0.4).apply_translation(c) for c in d["centres"]]
    img = np.zeros((h, w, 3), np.uint8)
    out = render_overlay(img, [m.vertices for m in meshes], meshes[0].faces, K,
                         colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]], alpha=1.0)
    np.save(d["path"], out)
""")


def test_overlay_matches_instance_map(tmp_path):
    # In a subprocess: the GL context must not live in the pytest process (other tests fork workers).
    path = tmp_path / "overlay.npy"
    arg = json.dumps({"K": K.tolist(), "size": [H, W], "centres": CENTRES, "path": str(path)})
    env = dict(os.environ, PYOPENGL_PLATFORM="egl")
    subprocess.run([sys.executable, "-c", _OVERLAY_SCRIPT, arg], check=True, env=env, timeout=120)
    out = np.load(path)
    meshes = [sphere(c) for c in CENTRES]
    res = render_bodies([m.vertices for m in meshes], meshes[0].faces, K, (H, W))
    drawn = out.max(-1) > 0
    label = np.where(drawn, out.argmax(-1) + 1, 0)  # pure red/green/blue bodies, lit
    union = (drawn & (res.instance > 0)).sum() / (drawn | (res.instance > 0)).sum()
    assert union > 0.98
    for k in range(3):
        a, b = label == k + 1, res.instance == k + 1
        assert (a & b).sum() / (a | b).sum() > 0.95
    shade = out[res.instance == 1][:, 0]
    assert shade.max() - shade.min() > 40  # lit, not flat
