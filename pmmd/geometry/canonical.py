"""The PMMD / CRMH canonical-focal normalisation, kept apart from the exact geometry.

Detectors in this family regress translations as if every image had been taken with a focal length
f0 = 1000 px and the principal point at the image centre. For a point at camera coordinates (X, Y, Z)
seen at pixel (u, v) through K, the canonical point is the one on the same pixel ray of the canonical
camera with depth Z' = Z * f0 / f, where f = (fx + fy) / 2:

    Z' = Z f0 / f,   X' = (u - W/2) Z' / f0,   Y' = (v - H/2) Z' / f0.

It is exact for the pelvis itself (its pixel and its depth ratio are preserved, which is where the
paper's "scale s => depth z / s" comes from) but NOT for the rest of the body. With the principal
point at the image centre the canonical pelvis is (X, Y, Z f0 / f); a body point at depth offset dZ from
the pelvis, moved rigidly with it, then projects to

    u_can - c = (u - c) (Z + dZ) / (Z + dZ f / f0)

instead of u: a relative error of dZ (1 - f/f0) / (Z + dZ f/f0) in its offset from the principal
point. Example: f = 1778 px (AGORA 50 mm at 1280 px), Z = 10 m, dZ = 0.15 m gives -1.1 %, i.e. 2.3 px
for a vertex 200 px from the centre. tests/geometry/test_geometry.py checks this formula to 1e-8 px.

On a canvas other than the paper's 512 x 832, f0 scales with it (:func:`canonical_focal_for`): an image fitted into
a canvas half as large is scaled by half, so with f0 = 500 every body keeps the canonical depth it has on the
paper's canvas at f0 = 1000, and depth ranges, translation targets and their losses mean the same on every canvas.
"""

from __future__ import annotations

import numpy as np

CANONICAL_FOCAL = 1000.0
CANVAS_SIZE = (512, 832)  # the paper's Step-2 network canvas, H x W


def canonical_focal_for(canvas_size: tuple[int, int]) -> float:
    """f0 of the canonical camera of an (H, W) canvas: :data:`CANONICAL_FOCAL` times the scale an image fitted into
    :data:`CANVAS_SIZE` gets when it is fitted into ``canvas_size`` instead (1000 on 512 x 832, 500 on 256 x 416)."""
    hc, wc = (float(v) for v in canvas_size)
    return CANONICAL_FOCAL * min(hc / CANVAS_SIZE[0], wc / CANVAS_SIZE[1])


def fit_to_canvas(image_size: tuple[int, int], canvas_size: tuple[int, int] = CANVAS_SIZE) -> tuple[float, float, float]:
    """(s, tx, ty) of the stored image fitted into the canvas and centred: u_canvas = s u + tx, v_canvas = s v + ty."""
    h, w = image_size
    hc, wc = canvas_size
    s = min(wc / w, hc / h)
    return s, (wc - s * w) / 2.0, (hc - s * h) / 2.0


def canvas_K(K: np.ndarray, image_size: tuple[int, int], canvas_size: tuple[int, int] = CANVAS_SIZE) -> np.ndarray:
    """Intrinsics of the stored image once fitted into the canvas and centred (see :func:`fit_to_canvas`)."""
    s, tx, ty = fit_to_canvas(image_size, canvas_size)
    return np.array([[s, 0.0, tx], [0.0, s, ty], [0.0, 0.0, 1.0]]) @ np.asarray(K, float)


def _focal(K: np.ndarray) -> float:
    K = np.asarray(K, float)
    return float((K[0, 0] + K[1, 1]) / 2.0)


def to_canonical_focal(points: np.ndarray, K: np.ndarray, image_size: tuple[int, int],
                       f0: float = CANONICAL_FOCAL) -> np.ndarray:
    """Camera-frame points (..., 3) -> the canonical camera's points (focal f0, principal point at the centre)."""
    p = np.asarray(points, float)
    K = np.asarray(K, float)
    h, w = image_size
    uv = (p @ K.T)[..., :2] / p[..., 2:3]
    z = p[..., 2] * f0 / _focal(K)
    return np.stack([(uv[..., 0] - w / 2.0) * z / f0, (uv[..., 1] - h / 2.0) * z / f0, z], -1)


def from_canonical_focal(points: np.ndarray, K: np.ndarray, image_size: tuple[int, int],
                         f0: float = CANONICAL_FOCAL) -> np.ndarray:
    """Inverse of :func:`to_canonical_focal`: canonical points back to the real camera K."""
    p = np.asarray(points, float)
    K = np.asarray(K, float)
    h, w = image_size
    u = p[..., 0] * f0 / p[..., 2] + w / 2.0
    v = p[..., 1] * f0 / p[..., 2] + h / 2.0
    z = p[..., 2] * _focal(K) / f0
    x = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], -1)
