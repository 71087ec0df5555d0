"""The anti-aliased image warp (pmmd.augment.warp.warp_image): content lands exactly where A says, frequencies
the output cannot hold are removed, and those it can hold are kept."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pmmd.augment.warp import to_cv, warp_image


def _map(sx, sy, tx, ty, deg=0.0):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c * sx, -s * sy, tx], [s * sx, c * sy, ty], [0, 0, 1.0]])


def _blob(h, w, cx, cy, sigma):
    yy, xx = np.mgrid[0:h, 0:w] + 0.5  # pixel centres, pixel-corner coordinates
    return 40 + 200 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma ** 2))


def _centroid(img, bg):
    v = img.astype(np.float64)[..., 0] - bg
    yy, xx = np.mgrid[0:v.shape[0], 0:v.shape[1]] + 0.5
    return np.array([(v * xx).sum(), (v * yy).sum()]) / v.sum()


@pytest.mark.parametrize("sx, sy, deg", [(0.65, 0.65, 0), (0.52, 0.52, 0), (0.3, 0.3, 0), (0.2, 0.2, 0),
                                         (0.13, 0.13, 0), (0.09, 0.09, 0), (0.6, 0.3, 0), (0.5, 0.5, 30),
                                         (0.23, 0.23, -20)])
@pytest.mark.parametrize("window", ["whole", "part"])
def test_content_lands_where_the_map_says(sx, sy, deg, window):
    """A smooth blob's centroid after the warp is A applied to its centre (pixel-corner) on every path: Gaussian
    prefilter, 2 x 2 area halvings (s <= 0.25; the 603 x 805 image needs the reflected partial group), the
    output showing the whole image or a part of it (a source window inside the image), anisotropic, rotated.
    To 0.003 output px in float32 (what is left is OpenCV's 1/32-px bilinear weights), 0.02 px in uint8."""
    h, w, cx, cy = 603, 805, 403.37, 291.81
    src = _blob(h, w, cx, cy, 9.0)
    A = _map(sx, sy, 7.43, 5.29, deg)
    out_size = (int(h * sy) + 20, int(w * sx) + 20)
    if window == "part":  # a third of the width and height around the blob
        out_size = (out_size[0] // 3, out_size[1] // 3)
        A[:2, 2] += np.array(out_size[::-1]) / 2 - (A @ [cx, cy, 1.0])[:2]
    want = (A @ [cx, cy, 1.0])[:2]
    for img, tol in ((src.astype(np.float32), 0.003), (np.rint(src).astype(np.uint8), 0.02)):
        img = np.repeat(img[..., None], 3, 2)
        out = warp_image(img, A, out_size, pad_value=40)  # the background is 40: it cancels exactly
        assert out.shape == out_size + (3,) and out.dtype == img.dtype
        np.testing.assert_allclose(_centroid(out, 40.0), want, atol=tol)


def _grating(h, w, f):
    xx = np.arange(w) + 0.5
    row = 128 + 100 * np.cos(2 * np.pi * f * xx)
    return np.repeat(np.rint(np.broadcast_to(row, (h, w))).astype(np.uint8)[..., None], 3, 2)


def _amplitude(img):
    v = img.astype(np.float64)[10:-10, 10:-10, 0]
    return np.sqrt(2) * v.std()


def test_frequencies_above_the_output_nyquist_are_removed_and_lower_ones_kept():
    """At s = 0.5 a grating of 0.4 cycles / source px (0.8 cycles / output px: it aliases to 0.2) keeps under
    35 % of its amplitude as a false pattern (plain bilinear: over 75 % at some phases), while one of 0.1 cycles
    / source px (0.2 / output px, representable) keeps at least 85 %."""
    high, low = _grating(120, 800, 0.4), _grating(120, 800, 0.1)
    size = (60, 380)
    aliased, kept, plain = [], [], []
    for t in (0.0, 0.15, 0.3):
        A = _map(0.5, 0.5, t, 0.0)
        plain.append(_amplitude(cv2.warpAffine(high, to_cv(A), size[::-1], flags=cv2.INTER_LINEAR)))
        aliased.append(_amplitude(warp_image(high, A, size)))
        kept.append(_amplitude(warp_image(low, A, size)))
    assert max(plain) > 75  # the aliasing the prefilter must remove
    assert max(aliased) < 35 and min(kept) > 85
