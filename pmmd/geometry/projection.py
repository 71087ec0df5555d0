"""Pinhole projection, whole-body boxes (unclipped) and how boxes meet the image."""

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
    if ok.any():  # project()'s arithmetic, reduced over contiguous u and v (several times faster)
        uvw = v[ok] @ np.asarray(K, float).T
        u, w = uvw[..., 0] / uvw[..., 2], uvw[..., 1] / uvw[..., 2]
        out[ok] = np.stack([u.min(1), w.min(1), u.max(1), w.max(1)], -1)
    return out


def front_part_box(vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, image_size: tuple[int, int]
                   ) -> np.ndarray | None:
    """Box xyxy of the part of one mesh (V, 3) in front of the plane z = MIN_DEPTH, projected and clipped to the
    image (H, W); None if no part of it is in front or the box misses the image.

    For a body that straddles the camera plane: its surface in front of the plane projects inside the box of its
    front vertices and of the points where its edges cross the plane. Those crossings project arbitrarily far out,
    so the box is clipped to the image, which still covers every pixel the body can cover.
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    z = v[:, 2] - MIN_DEPTH
    front = z >= 0
    if not front.any():
        return None
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    a, b = edges[:, 0], edges[:, 1]
    cross = front[a] != front[b]
    t = z[a[cross]] / (z[a[cross]] - z[b[cross]])  # the crossing's share of the way from a to b
    pts = np.concatenate([v[front], v[a[cross]] + t[:, None] * (v[b[cross]] - v[a[cross]])])
    uv = project(pts, K)
    h, w = image_size
    lo = np.maximum(uv.min(0), 0.0)
    hi = np.minimum(uv.max(0), (w, h))
    if not (hi > lo).all():
        return None
    return np.concatenate([lo, hi])


def in_front(vertices: np.ndarray) -> np.ndarray:
    """Per body (P,): every vertex is at z >= MIN_DEPTH."""
    v = np.asarray(vertices, float)
    return (v[..., 2] >= MIN_DEPTH).all(-1)


def box_truncation(box: np.ndarray, image_size: tuple[int, int]) -> float | None:
    """Truncation decided by the whole-body box alone: 0 inside the image, 1 wholly outside, NaN without a box;
    None when the box straddles the border (the silhouette must be sampled)."""
    x0, y0, x1, y1 = (float(b) for b in box)
    h, w = image_size
    if np.isnan(x0):
        return float("nan")
    if x0 >= 0 and y0 >= 0 and x1 <= w and y1 <= h:
        return 0.0
    if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:
        return 1.0
    return None


def box_outside_share(box: np.ndarray, image_size: tuple[int, int]) -> float:
    """Share of the box's area outside the image: the truncation fallback for bodies too thin to be sampled."""
    x0, y0, x1, y1 = (float(b) for b in box)
    h, w = image_size
    inside = max(0.0, min(x1, w) - max(x0, 0)) * max(0.0, min(y1, h) - max(y0, 0))
    area = (x1 - x0) * (y1 - y0)
    return 1.0 - inside / area if area > 0 else float("nan")


def on_canvas(boxes: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(N,) bool: xyxy ``boxes`` (N, 4) or (4,) that overlap the (H, W) image or canvas [0, W] x [0, H] with a
    positive area (x0 < W, x1 > max(x0, 0), and the same for y); a box with a NaN coordinate does not."""
    h, w = size
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    return (b[:, 2] > np.maximum(b[:, 0], 0)) & (b[:, 3] > np.maximum(b[:, 1], 0)) & (b[:, 0] < w) & (b[:, 1] < h)
