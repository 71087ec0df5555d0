"""Pinhole intrinsics and their exact updates for image resize, crop, pad and flip.

Pixel convention (docs/conventions.md): pixel (row r, col c) covers [c, c+1) x [r, r+1), its centre is
(c + 0.5, r + 0.5). In this convention resizing an image by (sx, sy) with pixel-area alignment (what
``cv2.resize`` does) maps u -> sx * u exactly, so K scales without half-pixel terms.
"""

from __future__ import annotations

import numpy as np


def intrinsics_from_px(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def intrinsics_from_mm(focal_mm: float, sensor_mm: tuple[float, float], image_size: tuple[int, int],
                       principal_point: tuple[float, float] | None = None) -> np.ndarray:
    """K from a focal length in mm and the sensor size (width, height) in mm; ``image_size`` is (H, W).

    The principal point defaults to the image centre (W/2, H/2) in the pixel-corner convention.
    """
    h, w = image_size
    fx = focal_mm / sensor_mm[0] * w
    fy = focal_mm / sensor_mm[1] * h
    cx, cy = principal_point if principal_point is not None else (w / 2.0, h / 2.0)
    return intrinsics_from_px(fx, fy, cx, cy)


def scale_K(K: np.ndarray, sx: float, sy: float | None = None) -> np.ndarray:
    """K after scaling the image by (sx, sy): u' = sx * u, v' = sy * v."""
    sy = sx if sy is None else sy
    return np.diag([sx, sy, 1.0]) @ np.asarray(K, float)


def resize_K(K: np.ndarray, old_size: tuple[int, int], new_size: tuple[int, int]) -> np.ndarray:
    """K after resizing an image from ``old_size`` to ``new_size`` (both (H, W))."""
    return scale_K(K, new_size[1] / old_size[1], new_size[0] / old_size[0])


def crop_K(K: np.ndarray, x0: float, y0: float) -> np.ndarray:
    """K after cropping with the crop's top-left corner at pixel-corner coordinates (x0, y0)."""
    K = np.array(K, float)
    K[0, 2] -= x0
    K[1, 2] -= y0
    return K


def pad_K(K: np.ndarray, left: float, top: float) -> np.ndarray:
    """K after padding ``left`` columns and ``top`` rows."""
    return crop_K(K, -left, -top)


def flip_K(K: np.ndarray, width: int) -> np.ndarray:
    """K of a horizontally flipped image (u' = W - u) whose 3D content is mirrored (X' = -X).

    Keeping fx positive requires mirroring the scene as well; see pmmd.augment for the SMPL side.
    """
    K = np.array(K, float)
    K[0, 2] = width - K[0, 2]
    K[0, 1] = -K[0, 1]
    return K
