"""Camera rays in pmmd's pixel convention, cached per (K, H, W).

Pixel ``(r, c)`` covers ``[c, c+1) x [r, r+1)``; its ray goes through its centre ``(c + 0.5, r + 0.5)``:
``d = K^-1 (c + 0.5, r + 0.5, 1)``, scaled so that ``d_z = 1`` (the hit distance is then z-depth).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

_CACHE_SIZE = 8


def check_intrinsics(K: np.ndarray) -> np.ndarray:
    """``K`` as float64 with ``K[2] = (0, 0, 1)``; raise for anything that is not a pinhole matrix."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be 3x3, got {K.shape}")
    if K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] == 0 or K[1, 0] != 0:
        raise ValueError("K must be upper triangular with K[2, 2] != 0")
    K = K / K[2, 2]
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError("K must have positive focal lengths")
    return K


def directions(K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Ray directions (..., 3) float64 with d_z = 1 through continuous pixel points ``(u, v)``."""
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    y = (v - cy) / fy
    x = (u - cx - s * y) / fx
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def rays_from_points(K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """open3d ray array (N, 6) float32 (origin 0) through pixel points ``(u, v)``."""
    d = directions(K, np.asarray(u, np.float64).ravel(), np.asarray(v, np.float64).ravel())
    out = np.zeros((d.shape[0], 6), dtype=np.float32)
    out[:, 3:] = d
    return out


class RayGridCache:
    """Small LRU of full-image ray grids (H*W, 6) float32, keyed by (K, H, W)."""

    def __init__(self, size: int = _CACHE_SIZE) -> None:
        self.size = size
        self._items: OrderedDict[tuple, np.ndarray] = OrderedDict()

    def get(self, K: np.ndarray, h: int, w: int) -> np.ndarray:
        key = (K.tobytes(), h, w)
        grid = self._items.get(key)
        if grid is None:
            v, u = np.mgrid[0:h, 0:w]
            grid = rays_from_points(K, u + 0.5, v + 0.5)
            grid.setflags(write=False)
            self._items[key] = grid
            if len(self._items) > self.size:
                self._items.popitem(last=False)
        else:
            self._items.move_to_end(key)
        return grid
