"""Whole-body boxes and truncation of bodies against a canvas, from their meshes.

Truncation is the share of a body's silhouette outside the canvas. It is estimated on an n x n grid of
rays over the body's (unclipped) projected box, cast against the body alone: outside hits / all hits. With
n = 64 the sampling error is well under 1 % of the silhouette for bodies more than a few pixels tall.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import open3d.core as o3c

from pmmd.geometry.projection import box_outside_share, box_truncation, whole_body_box
from pmmd.render.rays import rays_from_points


def boxes_and_truncation(vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, size: tuple[int, int],
                         n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) whole-body boxes (exact, from the vertices) and (P,) truncation against ``size`` = (H, W)."""
    h, w = int(size[0]), int(size[1])
    boxes = whole_body_box(vertices, K)
    trunc = np.full(len(boxes), np.nan, np.float32)
    f = np.ascontiguousarray(faces, np.uint32)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        decided = box_truncation(boxes[k], (h, w))
        if decided is not None:
            trunc[k] = decided
            continue
        u = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
        v = y0 + (np.arange(n) + 0.5) * (y1 - y0) / n
        uu, vv = np.meshgrid(u, v)
        scene = o3d.t.geometry.RaycastingScene(nthreads=1)
        scene.add_triangles(o3c.Tensor.from_numpy(np.ascontiguousarray(vertices[k], np.float32)),
                            o3c.Tensor.from_numpy(f))
        hit = np.isfinite(scene.cast_rays(o3c.Tensor.from_numpy(rays_from_points(K, uu, vv)), nthreads=1)
                          ["t_hit"].numpy())
        out = ((uu < 0) | (uu >= w) | (vv < 0) | (vv >= h)).ravel()
        total = int(hit.sum())
        if total:
            trunc[k] = float((hit & out).sum()) / total
        else:  # too thin to be sampled: the box's share outside the canvas
            trunc[k] = box_outside_share(boxes[k], (h, w))
    return boxes, trunc
