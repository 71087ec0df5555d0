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
    ``antialias_below``, first area-resize the source window the output shows (:func:`source_window`) to
    whole pixels (an exact u' = s u step), then warp with the small residual."""
    h, w = int(size[0]), int(size[1])
    A = np.asarray(A, float)
    if pixel_exact(A):
        return warp_nearest(image, A, size, pad_value)
    s = linear_scale(A)
    if s < antialias_below and A[0, 1] == 0 and A[1, 0] == 0:
        (x0, x1), (y0, y1) = source_window(A, image.shape[:2], (h, w))
        sub = image[y0:y1, x0:x1]
        nw, nh = max(1, round((x1 - x0) * abs(A[0, 0]))), max(1, round((y1 - y0) * abs(A[1, 1])))
        image = cv2.resize(sub, (nw, nh), interpolation=cv2.INTER_AREA)
        A = A @ np.array([[(x1 - x0) / nw, 0, x0], [0, (y1 - y0) / nh, y0], [0, 0, 1.0]])
    border = pad_value if np.isscalar(pad_value) else tuple(float(v) for v in pad_value)
    return cv2.warpAffine(image, to_cv(A), (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=border)


def source_window(A: np.ndarray, src_size: tuple[int, int], size: tuple[int, int]):
    """((x0, x1), (y0, y1)): the whole source pixels an axis-aligned shrinking map ``A`` brings onto the output
    of ``size``, with a margin of 2 output pixels (the bilinear taps), clipped to the source (at least 1 px).
    Pre-shrinking only this window is an exact u' = s u map like shrinking all of it: what a sub-window
    changes is the phase of the area grid, never where a point lands."""
    sh, sw = int(src_size[0]), int(src_size[1])
    h, w = int(size[0]), int(size[1])
    Ai = np.linalg.inv(np.asarray(A, float))
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float) @ Ai[:2, :2].T + Ai[:2, 2]
    out = []
    for ax, n in ((0, sw), (1, sh)):
        m = 2.0 / abs(A[ax, ax])
        lo = int(np.clip(np.floor(corners[:, ax].min() - m), 0, n - 1))
        hi = int(np.clip(np.ceil(corners[:, ax].max() + m), lo + 1, n))
        out.append((lo, hi))
    return out


def warp_nearest(m: np.ndarray, A: np.ndarray, size: tuple[int, int], pad_value=0) -> np.ndarray:
    h, w = int(size[0]), int(size[1])
    border = pad_value if np.isscalar(pad_value) else tuple(float(v) for v in pad_value)
    return cv2.warpAffine(m, to_cv(A), (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=border)


#: largest max/min depth ratio - 1 of the 4 source pixels a bilinear sample may blend (a bigger spread is a
#: depth jump, e.g. an arm in front of the torso, and gets nearest like a silhouette). A smooth surface at
#: slope theta spreads by about sqrt(2) tan(theta) / f per pixel: 0.5 % passes 75 degrees at f = 1000 px.
DEPTH_JUMP = 0.005


def warp_depth_instance(depth: np.ndarray, instance: np.ndarray, A: np.ndarray, size: tuple[int, int],
                        depth_jump: float = DEPTH_JUMP) -> tuple[np.ndarray, np.ndarray]:
    """Instance ids by nearest neighbour. Depth at each output pixel centre's source position by bilinear
    interpolation of 1/z (float64) when its 4 source neighbours are one body (the output pixel's id) with a
    depth spread (max/min - 1) below ``depth_jump``; by nearest neighbour elsewhere (silhouettes and depth
    jumps), so depth is never blended across bodies, with the background or across a self-occlusion. For a
    planar facet 1/z is affine in the pixel coordinates, so this is exact inside a triangle and close across
    neighbouring, nearly coplanar ones (measured in docs/augmentation.md)."""
    inst = warp_nearest(instance, A, size)
    near = warp_nearest(depth, A, size)
    if pixel_exact(A):
        return near, inst
    sh, sw = depth.shape
    w = int(size[1])
    idx = np.flatnonzero(inst.ravel())
    if not len(idx):
        return near, inst
    r, c = np.divmod(idx, w)
    # source position of the output pixel centres, pixel-centre coordinates (source pixel (i, j) at (j, i))
    Ai = np.linalg.inv(np.asarray(A, float))
    uc, vc = c + 0.5, r + 0.5
    xs = Ai[0, 0] * uc + Ai[0, 1] * vc + Ai[0, 2] - 0.5
    ys = Ai[1, 0] * uc + Ai[1, 1] * vc + Ai[1, 2] - 0.5
    x0, y0 = np.floor(xs), np.floor(ys)
    fx, fy = xs - x0, ys - y0
    x0, y0 = x0.astype(np.intp), y0.astype(np.intp)
    inb = (x0 >= 0) & (y0 >= 0) & (x0 < sw - 1) & (y0 < sh - 1)
    idx, x0, y0, fx, fy = idx[inb], x0[inb], y0[inb], fx[inb], fy[inb]
    i00 = y0 * sw + x0
    corners = (i00, i00 + 1, i00 + sw, i00 + sw + 1)
    ids = instance.ravel()
    zs = depth.ravel()
    me = inst.ravel()[idx]
    ok = np.ones(len(idx), bool)
    for q in corners:
        ok &= ids[q] == me
    z = [zs[q].astype(np.float64) for q in corners]
    zmin = np.minimum(np.minimum(z[0], z[1]), np.minimum(z[2], z[3]))
    zmax = np.maximum(np.maximum(z[0], z[1]), np.maximum(z[2], z[3]))
    ok &= (zmin > 0) & (zmax <= zmin * (1.0 + depth_jump))
    gx, gy = 1.0 - fx, 1.0 - fy
    with np.errstate(divide="ignore", invalid="ignore"):  # background corners (z = 0) are masked by ``ok``
        inv = gx * gy / z[0] + fx * gy / z[1] + gx * fy / z[2] + fx * fy / z[3]
    out = near.ravel().copy()
    out[idx[ok]] = 1.0 / inv[ok]
    return out.reshape(near.shape), inst
