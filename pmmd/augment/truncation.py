"""Whole-body boxes and truncation of bodies against a canvas, from their meshes.

Truncation is the share of a body's silhouette outside the canvas. It is estimated on an n x n grid of
samples over the body's (unclipped) projected box, the body drawn alone (``pmmd.render``'s z-buffer, or rays
with ``renderer="raycast"``): outside hits / all hits. With n = 64 the sampling error is well under 1 % of
the silhouette for bodies more than a few pixels tall.
"""

from __future__ import annotations

import numpy as np

from pmmd.geometry.projection import box_outside_share, box_truncation, whole_body_box
from pmmd.render import check_renderer
from pmmd.render.common import grid_points, is_closed, outside


def _hits_raycast(v: np.ndarray, faces: np.ndarray, K: np.ndarray, box, n: int, h: int, w: int) -> tuple[int, int]:
    import open3d as o3d
    import open3d.core as o3c

    from pmmd.render.rays import rays_from_points

    uu, vv = grid_points(box, n, n)
    scene = o3d.t.geometry.RaycastingScene(nthreads=1)
    scene.add_triangles(o3c.Tensor.from_numpy(np.ascontiguousarray(v, np.float32)),
                        o3c.Tensor.from_numpy(np.ascontiguousarray(faces, np.uint32)))
    hit = np.isfinite(scene.cast_rays(o3c.Tensor.from_numpy(rays_from_points(K, uu, vv)), nthreads=1)
                      ["t_hit"].numpy())
    return int(hit.sum()), int((hit & outside(uu, vv, h, w).ravel()).sum())


def boxes_and_truncation(vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, size: tuple[int, int],
                         n: int = 64, *, renderer: str | None = None, truncation: bool = True
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) whole-body boxes (exact, from the vertices) and (P,) truncation against ``size`` = (H, W)
    (NaN without ``truncation``: boxes only)."""
    renderer = check_renderer(renderer)
    h, w = int(size[0]), int(size[1])
    boxes = whole_body_box(vertices, K)
    trunc = np.full(len(boxes), np.nan, np.float32)
    if not truncation:
        return boxes, trunc
    K = np.asarray(K, np.float64)
    for k in range(len(boxes)):
        decided = box_truncation(boxes[k], (h, w))
        if decided is not None:
            trunc[k] = decided
            continue
        if renderer == "raycast":
            total, out = _hits_raycast(vertices[k], faces, K, boxes[k], n, h, w)
        else:
            from pmmd.render.zbuffer import covered_outside

            # front faces only on a closed mesh (the model's faces: is_closed caches per array): the same silhouette
            total, out = covered_outside(np.asarray(vertices[k], np.float64), np.asarray(faces, np.uint32), K,
                                         boxes[k], n, n, (h, w), cull=is_closed(np.asarray(faces)))
        # too thin to be sampled: the box's share outside the canvas
        trunc[k] = out / total if total else box_outside_share(boxes[k], (h, w))
    return boxes, trunc
