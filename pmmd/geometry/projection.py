"""Pinhole projection and whole-body boxes (unclipped)."""

from __future__ import annotations

import numpy as np

MIN_DEPTH = 1e-3  # metres; points nearer than this (or behind) cannot be projected


def project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) of camera-frame points (..., 3): u = fx X/Z + s Y/Z + cx, v = fy Y/Z + cy."""
    p = np.asarray(points, float)
    uvw = p @ np.asarray(K, float).T
    return uvw[..., :2] / uvw[..., 2:3]


def whole_body_box(vertices: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Box xyxy of all projected vertices of each body (P, V, 3) -> (P, 4), NOT clipped to the image.

    Bodies with any vertex at z < MIN_DEPTH get NaN (their projection is not a bounded box).
    """
    v = np.asarray(vertices, float)
    if v.ndim == 2:
        v = v[None]
    out = np.full((v.shape[0], 4), np.nan)
    ok = in_front(v)
    if ok.any():
        uv = project(v[ok], K)
        out[ok] = np.concatenate([uv.min(1), uv.max(1)], -1)
    return out


def in_front(vertices: np.ndarray) -> np.ndarray:
    """Per body (P,): every vertex is at z >= MIN_DEPTH."""
    v = np.asarray(vertices, float)
    return (v[..., 2] >= MIN_DEPTH).all(-1)
