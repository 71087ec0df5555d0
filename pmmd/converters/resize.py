"""Pixel-area downscaling of the converters' images: ``cv2.INTER_AREA``'s result, with a fast exact path for 3:2.

OpenCV's INTER_AREA runs a general table-driven loop for non-integer ratios; at 3:2 (1920 x 1080 -> 1280 x 720,
3DPW's portrait frames and any 1080p video stored at long side 1280) it costs about as much as decoding the JPEG.
The 3:2 kernel (:mod:`.resize_kernel`, numba) computes the same pixel-area average in one pass, 3-4x faster,
and rounds exactly as OpenCV does (bit-identical output; the kernel's docstring says why,
tests/converters/test_resize.py compares them). Every other ratio goes to OpenCV. Both are pixel-area aligned:
destination pixel (r, c) covers source [c s_x, (c + 1) s_x) x [r s_y, (r + 1) s_y), so K and 2D points scale by
exactly (W'/W, H'/H).
"""

from __future__ import annotations

import cv2
import numpy as np


def _kernel():
    from pmmd.converters import resize_kernel  # imports numba; compiles (or loads the cache) on first use

    return resize_kernel


def is_3to2(src_size: tuple[int, int], dst_size: tuple[int, int]) -> bool:
    """(H, W) -> (H', W') is exactly 3:2 in both axes."""
    (h, w), (hh, ww) = src_size, dst_size
    return 2 * h == 3 * hh and 2 * w == 3 * ww and hh > 0 and ww > 0


def area_resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` (H, W) or (H, W, C) resized to ``size`` = (H', W') by pixel-area averaging: the array
    ``cv2.resize(image, (W', H'), interpolation=cv2.INTER_AREA)`` returns (uint8 C-contiguous images at exactly
    3:2 take the kernel, the rest OpenCV)."""
    hh, ww = (int(v) for v in size)
    if (image.dtype != np.uint8 or not image.flags.c_contiguous or image.ndim not in (2, 3)
            or not is_3to2(image.shape[:2], (hh, ww))):
        return cv2.resize(image, (ww, hh), interpolation=cv2.INTER_AREA)
    src = image if image.ndim == 3 else image[..., None]
    out = np.empty((hh, ww, src.shape[2]), np.uint8)
    _kernel().area_3to2(src, out)
    return out if out.shape[2] > 1 else out[..., 0]  # as OpenCV, which returns (H', W') for one channel


def warm() -> None:
    """Load (or compile) the kernel for the argument types conversions call it with (the forkserver's preload)."""
    area_resize(np.zeros((3, 3, 3), np.uint8), (2, 2))
