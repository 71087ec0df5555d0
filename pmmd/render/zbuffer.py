"""Depth, instance ids, visibility, occlusion and truncation of all bodies of an image, by an exact z-buffer.

The same figures as the ray caster (:mod:`.raycast`, the independent reference) with the same pixel-centre
samples, computed by rasterising triangles (numba kernel :mod:`.zbuffer_kernel`, compiled on the first call
and cached on disk): depth is the screen-affine 1/z (exact for planar triangles), ``alone_pixels`` is counted
while drawing (a per-pixel "last body" stamp), and truncation rasterises each border-straddling body alone on
the same sample grid the ray caster uses. Tie rules and near-plane clipping: docs/rendering.md, "Z-buffer".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.projection import box_outside_share, box_truncation
from .common import RenderResult, grid_points, outside, start_render, truncation_grid
from .rays import check_intrinsics

NEAR = 1e-5  # metres: polygons are clipped against z = NEAR (the ray caster hits anything at z > 0)


def _kernel():
    from .zbuffer_kernel import rasterize  # imports numba; compiles (or loads from cache) on its first call

    return rasterize


def pack(bodies: list[np.ndarray], faces: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Kernel inputs: float64 (N, 3) vertices of all bodies, int64 faces (one copy when shared by all bodies),
    and per body its face range [lo, hi) and first vertex."""
    p = len(bodies)
    verts = np.concatenate(bodies).astype(np.float64, copy=False) if p else np.zeros((0, 3))
    vstart = np.zeros(p, np.int64)
    if p > 1:
        vstart[1:] = np.cumsum([len(v) for v in bodies[:-1]])
    if p and all(f is faces[0] for f in faces):
        f_all = faces[0].astype(np.int64)
        lo, hi = np.zeros(p, np.int64), np.full(p, len(f_all), np.int64)
    else:
        f_all = np.concatenate(faces).astype(np.int64) if p else np.zeros((0, 3), np.int64)
        hi = np.cumsum([len(f) for f in faces]).astype(np.int64)
        lo = hi - [len(f) for f in faces]
    return verts, f_all, lo, hi, vstart


def _cam(K: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]], np.float64)


@dataclass
class Raster:
    """What one kernel call gives (arrays over the sample grid and per body)."""

    inv_depth: np.ndarray  # (H, W) float64 1/z, 0 = empty
    instance: np.ndarray  # (H, W) uint8, b + 1
    depth: np.ndarray  # (H, W) float32 z, 0 = empty
    alone: np.ndarray  # (P,) int64 samples each body covers at all
    visible: np.ndarray  # (P,) int64 samples each body wins
    visible_box: np.ndarray  # (P, 4) float32 [cmin, rmin, cmax + 1, rmax + 1] of those, NaN if none


def rasterize(packed, K: np.ndarray, size: tuple[int, int], *, cull: bool, grid=(0.0, 0.0, 1.0, 1.0),
              near: float = NEAR, alone: bool = True) -> Raster:
    """Run the kernel on :func:`pack`'s bodies over an (H, W) sample grid (``grid``: see the kernel);
    ``alone=False`` leaves ``Raster.alone`` 0 (no per-sample stamp buffer, no counting)."""
    verts, f_all, lo, hi, vstart = packed
    h, w = int(size[0]), int(size[1])
    p = len(lo)
    iz = np.zeros((h, w), np.float64)
    inst = np.zeros((h, w), np.uint8)
    depth = np.zeros((h, w), np.float32)
    n_alone, visible = np.zeros(p, np.int64), np.zeros(p, np.int64)
    vbox = np.tile(np.array([w, h, 0, 0], np.int64), (p, 1))
    _kernel()(verts, f_all, lo, hi, vstart, _cam(K), np.asarray(grid, np.float64), float(near), bool(cull),
              iz, inst, np.full((h, w) if alone else (0, 0), -1, np.int32), n_alone, depth, visible, vbox)
    box = np.where((visible > 0)[:, None], vbox, np.nan).astype(np.float32)
    return Raster(iz, inst, depth, n_alone, visible, box)


def covered_outside(v: np.ndarray, faces: np.ndarray, K: np.ndarray, box, nx: int, ny: int,
                    size: tuple[int, int], *, cull: bool) -> tuple[int, int]:
    """Samples of the (ny, nx) grid over ``box`` (:func:`pmmd.render.common.grid_points`) covered by one body:
    (all, outside the image of ``size``)."""
    x0, y0, x1, y1 = (float(b) for b in box)
    grid = (x0, y0, (x1 - x0) / nx, (y1 - y0) / ny)
    ras = rasterize(pack([v], [faces]), check_intrinsics(K), (ny, nx), cull=cull, grid=grid)
    uu, vv = grid_points(box, nx, ny)
    return int(ras.alone[0]), int(((ras.instance > 0) & outside(uu, vv, int(size[0]), int(size[1]))).sum())


class ZBufferRenderer:
    """Renderer with the interface of :class:`pmmd.render.RayRenderer` (single-threaded: parallelism comes
    from conversion / DataLoader workers). ``cull_backfaces``: skip triangles whose projected area has the
    back-face sign (exact for closed meshes, as for the ray caster)."""

    def __init__(self, *, cull_backfaces: bool = False, truncation_samples: int = 128) -> None:
        self.cull_backfaces = bool(cull_backfaces)
        self.truncation_samples = int(truncation_samples)

    def render(self, vertices, faces, K: np.ndarray, image_size: tuple[int, int], *,
               alone: bool = True, boxes: bool = True) -> RenderResult:
        """Render bodies ``vertices`` (camera frame) with ``faces``; see :func:`pmmd.render.render_bodies`."""
        bodies, per, K, h, w, res, done = start_render(vertices, faces, K, image_size, alone, np.float64, boxes)
        if done:
            return res
        ras = rasterize(pack(bodies, per), K, (h, w), cull=self.cull_backfaces, alone=alone)
        res.depth, res.instance, res.visible_pixels, res.bbox_visible = ras.depth, ras.instance, ras.visible, \
            ras.visible_box
        n_alone = ras.alone
        if alone:
            res.alone_pixels = n_alone
            with np.errstate(invalid="ignore", divide="ignore"):
                res.occlusion = np.where(n_alone > 0, 1.0 - res.visible_pixels / n_alone, np.nan).astype(np.float32)
            res.truncation = self._truncation(bodies, per, K, h, w, res.bbox_body.astype(np.float64), n_alone)
        return res

    def _truncation(self, bodies, per, K, h, w, box: np.ndarray, alone: np.ndarray) -> np.ndarray:
        out = np.full(len(bodies), np.nan, np.float32)
        for k in range(len(bodies)):
            decided = box_truncation(box[k], (h, w))
            if decided is not None:
                out[k] = decided
                continue
            nx, ny = truncation_grid(box[k], self.truncation_samples)
            x0, y0, x1, y1 = box[k]
            _, n_out = covered_outside(bodies[k], per[k], K, box[k], nx, ny, (h, w), cull=self.cull_backfaces)
            outside_area = n_out * ((x1 - x0) / nx) * ((y1 - y0) / ny)
            total = outside_area + alone[k]
            # too small to be sampled: the box's share outside the image
            out[k] = outside_area / total if total > 0 else box_outside_share(box[k], (h, w))
        return out
