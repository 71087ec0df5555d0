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
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import open3d.core as o3c
from scipy import ndimage

from ..geometry.projection import box_outside_share, box_truncation, whole_body_box
from ..threads import default_threads
from .rays import RayGridCache, check_intrinsics, rays_from_points

_INVALID = o3d.t.geometry.RaycastingScene.INVALID_ID


@dataclass
class RenderResult:
    """Per-image maps (H, W) and per-body figures (P,) of :func:`render_bodies`."""

    depth: np.ndarray  # (H, W) float32 z in metres, 0 = background
    instance: np.ndarray  # (H, W) uint8, 0 = background, k + 1 = body k
    visible_pixels: np.ndarray  # (P,) int64
    alone_pixels: np.ndarray  # (P,) int64, pixels of body k rendered alone inside the image; -1 if not computed
    occlusion: np.ndarray  # (P,) float32, 1 - visible / alone; NaN where alone == 0 or not computed
    bbox_visible: np.ndarray  # (P, 4) float32 xyxy of visible pixels [cmin, rmin, cmax+1, rmax+1]; NaN if none
    truncation: np.ndarray  # (P,) float32 share of the silhouette outside the image; NaN if not computed / no bbox_body
    bbox_body: np.ndarray  # (P, 4) float32 xyxy of the projected vertices, unclipped; NaN if any z < MIN_DEPTH


def _as_bodies(vertices) -> list[np.ndarray]:
    if isinstance(vertices, np.ndarray) and vertices.ndim == 3:
        vertices = list(vertices)
    bodies = [np.ascontiguousarray(v, dtype=np.float32) for v in vertices]
    for v in bodies:
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"each body must be (V, 3), got {v.shape}")
    return bodies


def _faces_per_body(faces, bodies: list[np.ndarray]) -> list[np.ndarray]:
    """One contiguous uint32 (F, 3) array per body; ``faces`` is shared (F, 3) or a list of P such arrays."""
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
            cache[key] = np.ascontiguousarray(a, dtype=np.uint32)
        a = cache[key]
        if a.size and int(a.max()) >= len(v):
            raise ValueError("faces index past the body's vertices")
        out.append(a)
    return out


def _front_faces(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces of a closed mesh that face the camera at the origin (orientation taken from the signed volume)."""
    a, b, c = (v[faces[:, i]].astype(np.float64) for i in range(3))
    n = np.cross(b - a, c - a)
    facing = np.einsum("ij,ij->i", n, a)
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:  # inward-wound mesh
        facing = -facing
    return faces[facing <= 0]


def project_boxes(bodies: list[np.ndarray], K: np.ndarray) -> np.ndarray:
    """(P, 4) unclipped whole-body box of each body (``pmmd.geometry.whole_body_box``); NaN if a vertex is behind."""
    out = np.full((len(bodies), 4), np.nan, dtype=np.float64)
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
               alone: bool = True) -> RenderResult:
        """Render bodies ``vertices`` (camera frame) with ``faces``; see :func:`render_bodies`."""
        bodies = _as_bodies(vertices)
        p = len(bodies)
        if p > 255:
            raise ValueError(f"instance map is uint8: at most 255 bodies, got {p}")
        h, w = int(image_size[0]), int(image_size[1])
        K = check_intrinsics(K)
        faces_per_body = _faces_per_body(faces, bodies)
        nan = np.float32(np.nan)
        res = RenderResult(
            depth=np.zeros((h, w), np.float32), instance=np.zeros((h, w), np.uint8),
            visible_pixels=np.zeros(p, np.int64), alone_pixels=np.full(p, -1, np.int64),
            occlusion=np.full(p, nan, np.float32), bbox_visible=np.full((p, 4), nan, np.float32),
            truncation=np.full(p, nan, np.float32), bbox_body=project_boxes(bodies, K).astype(np.float32))
        if p == 0 or h == 0 or w == 0:
            if alone:
                res.alone_pixels[:] = 0
            return res

        scene = o3d.t.geometry.RaycastingScene(nthreads=self.threads)
        lut_list = {}
        for k, v in enumerate(bodies):
            f = faces_per_body[k]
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
                bw, bh = x1 - x0, y1 - y0
                step = max(1.0, math.sqrt(bw * bh) / n)
                nx, ny = max(1, min(n * n, math.ceil(bw / step))), max(1, min(n * n, math.ceil(bh / step)))
                u = x0 + (np.arange(nx) + 0.5) * (bw / nx)
                v = y0 + (np.arange(ny) + 0.5) * (bh / ny)
                uu, vv = np.meshgrid(u, v)
                outside = (uu < 0) | (uu >= w) | (vv < 0) | (vv >= h)
                rays.append(rays_from_points(K, uu[outside], vv[outside]))
                owner.append(np.full(int(outside.sum()), k))
                cell[k] = (bw / nx) * (bh / ny)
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


_RENDERERS: dict[tuple, RayRenderer] = {}


def render_bodies(vertices, faces, K: np.ndarray, image_size: tuple[int, int], *,
                  alone: bool = True, threads: int | None = None, cull_backfaces: bool = False) -> RenderResult:
    """Depth, instance map and per-body visibility of all bodies of one image, in one pass.

    ``vertices``: (P, V, 3) array or list of (V_k, 3) arrays, camera frame (OpenCV, metres); ``faces``: (F, 3)
    shared by all bodies, or a list of P (F_k, 3) arrays; ``K``: intrinsics in the pixel-corner convention; ``image_size``: (H, W).
    ``alone=False`` skips the per-body alone/truncation pass (``alone_pixels`` = -1, ``occlusion`` and
    ``truncation`` NaN). Reuses a per-process :class:`RayRenderer` per (threads, cull_backfaces).
    """
    key = (int(threads) if threads else default_threads(), bool(cull_backfaces))
    r = _RENDERERS.get(key)
    if r is None:
        r = _RENDERERS[key] = RayRenderer(key[0], cull_backfaces=key[1])
    return r.render(vertices, faces, K, image_size, alone=alone)
