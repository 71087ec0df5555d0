"""Depth, instance ids, visibility, occlusion and truncation of all bodies of an image, by CPU ray casting.

One open3d (Embree) scene holds every body of the image; one ray per pixel centre gives the depth and
instance maps. The per-body "alone" figures reuse that scene (see docs/rendering.md):

- ``alone_pixels[k]`` = pixels (in the image) whose ray hits body k at all. A pixel can only add to it
  beyond ``visible_pixels[k]`` if another body is visible there and the pixel lies in k's projected box,
  so only those pixels are re-cast, with ``list_intersections``;
- ``truncation[k]`` = silhouette area outside the image / whole silhouette area, with the in-image part
  counted exactly (``alone_pixels``) and the outside part sampled on a grid of at most
  ``truncation_samples``² rays over k's unclipped projected box.
"""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d
import open3d.core as o3c

from ..geometry.projection import box_outside_share, box_truncation
from ..threads import default_threads
from .common import RenderResult, grid_points, outside, start_render, truncation_grid, visible_boxes
from .rays import RayGridCache, rays_from_points

_INVALID = o3d.t.geometry.RaycastingScene.INVALID_ID


def _front_faces(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces of a closed mesh that face the camera at the origin (orientation taken from the signed volume)."""
    a, b, c = (v[faces[:, i]].astype(np.float64) for i in range(3))
    n = np.cross(b - a, c - a)
    facing = np.einsum("ij,ij->i", n, a)
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:  # inward-wound mesh
        facing = -facing
    return faces[facing <= 0]


class RayRenderer:
    """Reusable renderer: keeps the ray grids per (K, H, W) and the thread setting.

    ``threads``: open3d ray-casting threads (default: :func:`pmmd.threads.default_threads`, i.e. the cores this
    process may use, or its share of them inside a conversion pool; use 1 inside DataLoader workers). ``cull_backfaces``: drop triangles facing away from the camera before building the
    scene (about 2x faster to build); exact only for closed meshes without inverted regions, which SMPL
    bodies are. ``truncation_samples``: the outside-the-image grid has at most this many rays per side.
    """

    def __init__(self, threads: int | None = None, *, cull_backfaces: bool = False,
                 truncation_samples: int = 128) -> None:
        self.threads = int(threads) if threads else default_threads()
        self.cull_backfaces = cull_backfaces
        self.truncation_samples = int(truncation_samples)
        self._rays = RayGridCache()

    def render(self, vertices, faces, K: np.ndarray, image_size: tuple[int, int], *,
               alone: bool = True, boxes: bool = True) -> RenderResult:
        """Render bodies ``vertices`` (camera frame) with ``faces``; see :func:`render_bodies`."""
        bodies, per, K, h, w, res, done = start_render(vertices, faces, K, image_size, alone, boxes=boxes)
        if done:
            return res
        p = len(bodies)

        scene = o3d.t.geometry.RaycastingScene(nthreads=self.threads)
        lut_list = {}
        for k, v in enumerate(bodies):
            f = per[k]
            if self.cull_backfaces:
                f = _front_faces(v, f)
            if len(f):
                lut_list[scene.add_triangles(o3c.Tensor.from_numpy(v), o3c.Tensor.from_numpy(f))] = k + 1
        lut = np.zeros(max(lut_list, default=0) + 2, np.uint8)  # last entry: misses
        for gid, label in lut_list.items():
            lut[gid] = label

        if not lut_list:  # every body empty
            if alone:
                res.alone_pixels[:] = 0
            return res
        grid = self._rays.get(K, h, w)
        hit = scene.cast_rays(o3c.Tensor.from_numpy(grid), nthreads=self.threads)
        gid = hit["geometry_ids"].numpy().reshape(h, w)
        miss = gid == _INVALID
        res.instance = lut[np.where(miss, len(lut) - 1, gid)]
        res.depth = np.where(miss, np.float32(0), hit["t_hit"].numpy().reshape(h, w)).astype(np.float32)
        res.visible_pixels = np.bincount(res.instance.ravel(), minlength=p + 1)[1:].astype(np.int64)
        res.bbox_visible = visible_boxes(res.instance, p)
        if alone:
            self._alone(scene, lut, grid, K, h, w, bodies, res)
        return res

    def _hits_per_body(self, scene, lut: np.ndarray, rays: np.ndarray, exclude: np.ndarray | None, p: int
                       ) -> tuple[np.ndarray, np.ndarray]:
        """(ray, body) pairs with at least one hit of ``rays`` on the body, minus pairs whose body is
        ``exclude[ray]``."""
        if len(rays) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        li = scene.list_intersections(o3c.Tensor.from_numpy(rays), nthreads=self.threads)
        splits = li["ray_splits"].numpy()
        body = lut[li["geometry_ids"].numpy()].astype(np.intp) - 1
        hit = np.zeros((len(rays), p), bool)  # cheaper than np.unique on the pairs
        hit[np.repeat(np.arange(len(rays)), np.diff(splits)), body] = True
        if exclude is not None:
            hit[np.arange(len(rays)), exclude] = False
        return np.nonzero(hit)

    def _alone(self, scene, lut, grid, K, h, w, bodies: list[np.ndarray], res: RenderResult) -> None:
        p = len(res.visible_pixels)
        box = res.bbox_body.astype(np.float64)
        # Integer pixel ranges that can hold a body's hits, padded by a pixel against rounding.
        pix = np.zeros((p, 4), np.int64)
        for k in range(p):
            if np.isnan(box[k, 0]):
                pix[k] = (0, 0, w, h)
            else:
                pix[k] = (max(0, math.floor(box[k, 0]) - 1), max(0, math.floor(box[k, 1]) - 1),
                          min(w, math.ceil(box[k, 2]) + 1), min(h, math.ceil(box[k, 3]) + 1))
        # A pixel can add to body k's alone count only if another body is visible there, it lies in k's box,
        # and k reaches at least as far as that visible surface.
        zmax = np.array([float(v[:, 2].max()) if len(v) else -np.inf for v in bodies])
        cand_mask = np.zeros((h, w), bool)
        for k, (c0, r0, c1, r1) in enumerate(pix):
            if c1 > c0 and r1 > r0:
                i, z = res.instance[r0:r1, c0:c1], res.depth[r0:r1, c0:c1]
                cand_mask[r0:r1, c0:c1] |= (i > 0) & (i != k + 1) & (z <= zmax[k] * (1 + 1e-6) + 1e-6)
        inst = res.instance.ravel()
        cand = np.flatnonzero(cand_mask)
        _, body = self._hits_per_body(scene, lut, grid[cand], inst[cand].astype(np.int64) - 1, p)
        alone = res.visible_pixels + np.bincount(body, minlength=p)
        res.alone_pixels = alone
        with np.errstate(invalid="ignore", divide="ignore"):
            res.occlusion = np.where(alone > 0, 1.0 - res.visible_pixels / alone, np.nan).astype(np.float32)
        res.truncation = self._truncation(scene, lut, K, h, w, box, alone)

    def _truncation(self, scene, lut, K, h, w, box: np.ndarray, alone: np.ndarray) -> np.ndarray:
        p = len(alone)
        out = np.full(p, np.nan, np.float32)
        rays, owner, cell, partial = [], [], np.zeros(p), []
        n = self.truncation_samples
        for k in range(p):
            x0, y0, x1, y1 = box[k]
            decided = box_truncation(box[k], (h, w))
            if decided is not None:
                out[k] = decided
            else:
                nx, ny = truncation_grid(box[k], n)
                uu, vv = grid_points(box[k], nx, ny)
                out_k = outside(uu, vv, h, w)
                rays.append(rays_from_points(K, uu[out_k], vv[out_k]))
                owner.append(np.full(int(out_k.sum()), k))
                cell[k] = ((x1 - x0) / nx) * ((y1 - y0) / ny)
                partial.append(k)
        if not partial:
            return out
        rays_all, owner_all = np.concatenate(rays), np.concatenate(owner)
        ray, body = self._hits_per_body(scene, lut, rays_all, None, p)
        own = body == owner_all[ray]
        outside_area = np.bincount(body[own], minlength=p) * cell
        for k in partial:
            total = outside_area[k] + alone[k]
            if total > 0:
                out[k] = outside_area[k] / total
            else:  # too small to be sampled: fall back to the box's share outside the image
                out[k] = box_outside_share(box[k], (h, w))
        return out
