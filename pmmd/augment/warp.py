"""One affine resampling per map, in pmmd's pixel-corner convention.

A 3x3 matrix ``A`` maps source pixel coordinates to output pixel coordinates (pixel (r, c) covers
[c, c+1) x [r, r+1)). OpenCV's ``warpAffine`` puts pixel centres at integers, so it gets
``T(-0.5) A T(+0.5)``.
"""

from __future__ import annotations

import cv2
import numpy as np

_T_PLUS = np.array([[1.0, 0, 0.5], [0, 1.0, 0.5], [0, 0, 1.0]])
_T_MINUS = np.array([[1.0, 0, -0.5], [0, 1.0, -0.5], [0, 0, 1.0]])


def to_cv(A: np.ndarray) -> np.ndarray:
    """2x3 OpenCV matrix (pixel centres at integers) of the pixel-corner map ``A``."""
    return (_T_MINUS @ np.asarray(A, float) @ _T_PLUS)[:2]


def is_identity(A: np.ndarray, src_size, dst_size) -> bool:
    return tuple(src_size) == tuple(dst_size) and np.array_equal(np.asarray(A, float), np.eye(3))


def pixel_exact(A: np.ndarray) -> bool:
    """``A`` maps pixels onto pixels (flips and integer shifts): nearest sampling is then exact, bit for bit."""
    A = np.asarray(A, float)
    return (A[0, 1] == 0 and A[1, 0] == 0 and abs(A[0, 0]) == 1 and abs(A[1, 1]) == 1
            and float(A[0, 2]).is_integer() and float(A[1, 2]).is_integer())


def linear_scale(A: np.ndarray) -> float:
    """Geometric mean of the axis scales of ``A`` (for choosing anti-aliasing)."""
    return float(np.sqrt(abs(np.linalg.det(np.asarray(A, float)[:2, :2]))))


def warp_image(image: np.ndarray, A: np.ndarray, size: tuple[int, int], pad_value=0,
               antialias_below: float = 0.75) -> np.ndarray:
    """Resample an (H, W, C) image with bilinear interpolation; when ``A`` shrinks it by more than
    ``antialias_below``, first area-resize by the integer-rounded factor (an exact u' = s u step), then warp
    with the small residual."""
    h, w = int(size[0]), int(size[1])
    A = np.asarray(A, float)
    if pixel_exact(A):
        return warp_nearest(image, A, size, pad_value)
    s = linear_scale(A)
    if s < antialias_below and A[0, 1] == 0 and A[1, 0] == 0:
        sh, sw = image.shape[:2]
        nw, nh = max(1, round(sw * abs(A[0, 0]))), max(1, round(sh * abs(A[1, 1])))
        image = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
        A = A @ np.diag([sw / nw, sh / nh, 1.0])
    border = pad_value if np.isscalar(pad_value) else tuple(float(v) for v in pad_value)
    return cv2.warpAffine(image, to_cv(A), (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=border)


def warp_nearest(m: np.ndarray, A: np.ndarray, size: tuple[int, int], pad_value=0) -> np.ndarray:
    h, w = int(size[0]), int(size[1])
    border = pad_value if np.isscalar(pad_value) else tuple(float(v) for v in pad_value)
    return cv2.warpAffine(m, to_cv(A), (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=border)


def interior(instance: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood is one body (nonzero id): a bilinear footprint around them sees no
    silhouette."""
    k = np.ones((3, 3), np.uint8)
    return (cv2.erode(instance, k) == cv2.dilate(instance, k)) & (instance > 0)


def warp_depth_instance(depth: np.ndarray, instance: np.ndarray, A: np.ndarray, size: tuple[int, int]
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Instance ids by nearest neighbour; depth interpolated bilinearly in 1/z inside a body (exact for
    every planar facet seen through one pixel footprint) and by nearest neighbour where the footprint
    touches a silhouette, so depth is never blended across bodies or with the background."""
    inst = warp_nearest(instance, A, size)
    near = warp_nearest(depth, A, size)
    if pixel_exact(A):
        return near, inst
    inv = np.zeros_like(depth)
    np.divide(1.0, depth, out=inv, where=depth > 0)
    h, w = int(size[0]), int(size[1])
    inv_w = cv2.warpAffine(inv, to_cv(A), (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                           borderValue=0)
    ok = warp_nearest(interior(instance).astype(np.uint8), A, size).astype(bool) & (inv_w > 0)
    out = near.copy()
    out[ok] = 1.0 / inv_w[ok]
    return out.astype(np.float32), inst
