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


def axis_scales(A: np.ndarray) -> np.ndarray:
    """Output pixels per source pixel along the source x and y axes (1 / the source extent of an output pixel's
    step, ``1 / |row of A^-1|``): the axis scales of an axis-aligned ``A``, the scale of a similarity."""
    Ai = np.linalg.inv(np.asarray(A, float))[:2, :2]
    return 1.0 / np.hypot(Ai[:, 0], Ai[:, 1])


def prefilter_sigma(scale: float) -> float:
    """Gaussian low-pass sigma (source pixels) before a bilinear warp that shrinks an axis by ``scale``: fitted
    against float64 area and Lanczos-3 resamples of the same map on photo-like images and a zone plate
    (benchmarks/bench_antialias.py, docs/augmentation.md)."""
    return 0.35 / scale - 0.1


def antialias(image: np.ndarray, A: np.ndarray, size: tuple[int, int], below: float = 0.75):
    """``(source, A')``: what the bilinear warp of a map ``A`` that shrinks an axis below ``below`` reads, and
    the map from it to the output. The source window the output shows (:func:`source_window`) is area-shrunk
    by the power of two k <= 0.5 / scale per axis where that is >= 2 (exact u' = u / 2 steps: OpenCV's 2 x 2
    INTER_AREA, 4x faster than its other whole factors), then blurred by a separable Gaussian of
    :func:`prefilter_sigma` of the remaining scale (in (0.25, 0.75)). Both are symmetric averages over whole
    source pixels, so no point moves: only ``A`` is composed with the window offset and k. Maps that do not
    shrink come back unchanged."""
    A = np.asarray(A, float)
    scale = axis_scales(A)
    if scale.min() >= below:
        return image, A
    k = 2 ** np.maximum(0, np.floor(np.log2(0.5 / scale))).astype(int)
    rest = scale * k
    sigma = np.array([prefilter_sigma(r) if r < below else 0.0 for r in rest])
    radius = np.where(sigma > 0, np.maximum(1, np.rint(2.5 * sigma)), 0).astype(int)
    (x0, x1), (y0, y1) = source_window(A, image.shape[:2], size, margin=k * (radius + 2))
    sub = image[y0:y1, x0:x1]
    if k.max() > 1:
        # whole groups of k: move the window's start back, else reflect the last partial group
        # (beyond the image edge by < k source pixels, under half an output pixel)
        x0, y0 = max(0, x0 - (-(x1 - x0)) % k[0]), max(0, y0 - (-(y1 - y0)) % k[1])
        sub = image[y0:y1, x0:x1]
        px, py = (-sub.shape[1]) % k[0], (-sub.shape[0]) % k[1]
        if px or py:
            sub = cv2.copyMakeBorder(sub, 0, int(py), 0, int(px), cv2.BORDER_REFLECT_101)
        left = k.copy()
        while left.max() > 1:
            f = np.where(left > 1, 2, 1)
            sub = cv2.resize(sub, (sub.shape[1] // f[0], sub.shape[0] // f[1]), interpolation=cv2.INTER_AREA)
            left //= f
    if radius.any():
        sub = cv2.GaussianBlur(sub, (2 * int(radius[0]) + 1, 2 * int(radius[1]) + 1), sigmaX=float(sigma[0]),
                               sigmaY=float(sigma[1]) or float(sigma[0]))
    return sub, A @ np.array([[k[0], 0, x0], [0, k[1], y0], [0, 0, 1.0]])


def warp_image(image: np.ndarray, A: np.ndarray, size: tuple[int, int], pad_value=0,
               antialias_below: float = 0.75) -> np.ndarray:
    """Resample an (H, W, C) image with bilinear interpolation; a map that shrinks an axis below
    ``antialias_below`` is low-passed first (:func:`antialias`)."""
    h, w = int(size[0]), int(size[1])
    A = np.asarray(A, float)
    if pixel_exact(A):
        return warp_nearest(image, A, size, pad_value)
    image, A = antialias(image, A, (h, w), antialias_below)
    border = pad_value if np.isscalar(pad_value) else tuple(float(v) for v in pad_value)
    return cv2.warpAffine(image, to_cv(A), (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=border)


def source_window(A: np.ndarray, src_size: tuple[int, int], size: tuple[int, int], margin=None):
    """((x0, x1), (y0, y1)): the whole source pixels a shrinking map ``A`` brings onto the output of ``size``,
    with ``margin`` source pixels per axis (default: 2 output pixels, the bilinear taps), clipped to the
    source (at least 1 px). Filtering only this window is exact like filtering all of it when the margin
    covers the filter's taps: what a sub-window changes is where a box grid starts, never where a point lands."""
    sh, sw = int(src_size[0]), int(src_size[1])
    h, w = int(size[0]), int(size[1])
    A = np.asarray(A, float)
    Ai = np.linalg.inv(A)
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float) @ Ai[:2, :2].T + Ai[:2, 2]
    m = 2.0 / axis_scales(A) if margin is None else np.broadcast_to(np.asarray(margin, float), (2,))
    out = []
    for ax, n in ((0, sw), (1, sh)):
        lo = int(np.clip(np.floor(corners[:, ax].min() - m[ax]), 0, n - 1))
        hi = int(np.clip(np.ceil(corners[:, ax].max() + m[ax]), lo + 1, n))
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
