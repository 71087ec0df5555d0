"""What both renderers share: the result record, input normalisation, boxes and the truncation grid."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..geometry.projection import whole_body_box


@dataclass
class RenderResult:
    """Per-image maps (H, W) and per-body figures (P,) of :func:`pmmd.render.render_bodies`."""

    depth: np.ndarray  # (H, W) float32 z in metres, 0 = background
    instance: np.ndarray  # (H, W) uint8, 0 = background, k + 1 = body k
    visible_pixels: np.ndarray  # (P,) int64
    alone_pixels: np.ndarray  # (P,) int64, pixels of body k rendered alone inside the image; -1 if not computed
    occlusion: np.ndarray  # (P,) float32, 1 - visible / alone; NaN where alone == 0 or not computed
    bbox_visible: np.ndarray  # (P, 4) float32 xyxy of visible pixels [cmin, rmin, cmax+1, rmax+1]; NaN if none
    truncation: np.ndarray  # (P,) float32 share of the silhouette outside the image; NaN if not computed / no bbox_body
    bbox_body: np.ndarray  # (P, 4) float32 xyxy of the projected vertices, unclipped; NaN if any z < MIN_DEPTH


def empty_result(p: int, h: int, w: int, bbox_body: np.ndarray, maps: bool = True) -> RenderResult:
    """The result of drawing nothing; ``maps=False``: (0, 0) depth and instance for a renderer that sets its own."""
    nan = np.float32(np.nan)
    h, w = (h, w) if maps else (0, 0)
    return RenderResult(
        depth=np.zeros((h, w), np.float32), instance=np.zeros((h, w), np.uint8),
        visible_pixels=np.zeros(p, np.int64), alone_pixels=np.full(p, -1, np.int64),
        occlusion=np.full(p, nan, np.float32), bbox_visible=np.full((p, 4), nan, np.float32),
        truncation=np.full(p, nan, np.float32), bbox_body=bbox_body.astype(np.float32))


def start_render(vertices, faces, K: np.ndarray, image_size, alone: bool, dtype=np.float32, boxes: bool = True):
    """Checked inputs of a render and its result initialised: (bodies, faces per body, K, h, w, result, done);
    ``done`` when there is nothing to draw (no bodies, empty image): the result is then final; otherwise the
    renderer sets its depth and instance maps (none are allocated here). ``boxes=False`` (maps only, no alone
    pass): ``bbox_body`` is left NaN instead of projecting every vertex once more."""
    from .rays import check_intrinsics

    bodies = as_bodies(vertices, dtype)
    p = len(bodies)
    h, w = int(image_size[0]), int(image_size[1])
    K = check_intrinsics(K)
    per = faces_per_body(faces, bodies)
    done = p == 0 or h == 0 or w == 0
    box = project_boxes(bodies, K) if boxes or alone else np.full((p, 4), np.nan)
    res = empty_result(p, h, w, box, maps=done)
    if done and alone:
        res.alone_pixels[:] = 0
    return bodies, per, K, h, w, res, done


def as_bodies(vertices, dtype=np.float32) -> list[np.ndarray]:
    if isinstance(vertices, np.ndarray) and vertices.ndim == 3:
        vertices = list(vertices)
    bodies = [np.ascontiguousarray(v, dtype=dtype) for v in vertices]
    for v in bodies:
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"each body must be (V, 3), got {v.shape}")
    if len(bodies) > 255:
        raise ValueError(f"instance map is uint8: at most 255 bodies, got {len(bodies)}")
    return bodies


def faces_per_body(faces, bodies: list[np.ndarray]) -> list[np.ndarray]:
    """One contiguous uint32 (F, 3) array per body; ``faces`` is shared (F, 3) or a list of P such arrays.
    A shared array is returned as the same object for every body."""
    shared = isinstance(faces, np.ndarray) and faces.ndim == 2
    per = [faces] * len(bodies) if shared else list(faces)
    if len(per) != len(bodies):
        raise ValueError(f"got {len(per)} face arrays for {len(bodies)} bodies")
    out, cache = [], {}
    for f, v in zip(per, bodies):
        key = id(f)
        if key not in cache:
            a = np.asarray(f)
            if a.ndim != 2 or a.shape[1] != 3 or not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"faces must be (F, 3) integers, got {a.shape} {a.dtype}")
            cache[key] = (np.ascontiguousarray(a, dtype=np.uint32), int(a.max()) if a.size else -1)
        a, top = cache[key]
        if top >= len(v):
            raise ValueError("faces index past the body's vertices")
        out.append(a)
    return out


def project_boxes(bodies: list[np.ndarray], K: np.ndarray) -> np.ndarray:
    """(P, 4) unclipped whole-body box of each body (``pmmd.geometry.whole_body_box``); NaN if a vertex is behind."""
    out = np.full((len(bodies), 4), np.nan, dtype=np.float64)
    if bodies and all(len(v) == len(bodies[0]) > 0 for v in bodies):  # one call for equal-sized bodies (SMPL)
        return whole_body_box(np.stack(bodies), K)
    for k, v in enumerate(bodies):
        if len(v):
            out[k] = whole_body_box(v, K)[0]
    return out


def visible_boxes(instance: np.ndarray, p: int) -> np.ndarray:
    """Boxes [cmin, rmin, cmax+1, rmax+1] of the pixels of ids 1..p in an instance map (NaN if none)."""
    out = np.full((p, 4), np.nan, dtype=np.float32)
    if p == 0:  # find_objects reads max_label=0 as "no limit"
        return out
    for k, sl in enumerate(ndimage.find_objects(instance, max_label=p)):
        if sl is not None:
            out[k] = (sl[1].start, sl[0].start, sl[1].stop, sl[0].stop)
    return out


def truncation_grid(box, n: int) -> tuple[int, int]:
    """(nx, ny) of the outside-the-image sample grid over an unclipped box: spacing max(1 px, sqrt(area) / n)."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    step = max(1.0, math.sqrt(bw * bh) / n)
    return max(1, min(n * n, math.ceil(bw / step))), max(1, min(n * n, math.ceil(bh / step)))


def grid_points(box, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """(ny, nx) sample points ``x0 + (i + 0.5) * bw / nx`` (and likewise in y) over ``box``."""
    x0, y0, x1, y1 = box
    u = x0 + (np.arange(nx) + 0.5) * ((x1 - x0) / nx)
    v = y0 + (np.arange(ny) + 0.5) * ((y1 - y0) / ny)
    return np.meshgrid(u, v)


def outside(uu: np.ndarray, vv: np.ndarray, h: int, w: int) -> np.ndarray:
    return (uu < 0) | (uu >= w) | (vv < 0) | (vv >= h)


_CLOSED: dict[tuple[int, tuple[int, ...]], bool] = {}


def is_closed(faces: np.ndarray) -> bool:
    """Every edge shared by exactly two faces (cached per faces array). Back-face culling is exact only then
    (SMPL's and the stand-in's meshes are closed); it halves the render's scene build."""
    key = (faces.__array_interface__["data"][0], faces.shape)
    if key not in _CLOSED:
        e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
        _, counts = np.unique(e, axis=0, return_counts=True)
        _CLOSED[key] = bool((counts == 2).all())
    return _CLOSED[key]
