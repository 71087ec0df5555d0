"""numba kernel of :func:`pmmd.converters.resize.area_resize`'s 3:2 path, cached on disk and imported only on the
first such resize, so importing :mod:`pmmd.converters` neither imports numba nor compiles.

With source pixels a, b, c (of three rows or columns) and the two destination pixels covering them, pixel-area
averaging gives (2a + b) / 3 and (b + 2c) / 3; in 2D each destination pixel is S / 9 with S an integer weighted sum
(weights 4, 2, 2, 1) of its 2 x 2 source taps. S / 9 is never exactly k + 1/2, so rounding it to the nearest integer
is unambiguous: S is exact in float32 (at most 9 * 255), the product with float32(1/9) is off by less than 2e-4,
far below the 1/18 distance to a rounding boundary, so the kernel returns round(S / 9) exactly, as OpenCV's
INTER_AREA does.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..cache import use_numba_cache

use_numba_cache()


@nb.njit(cache=True, boundscheck=False, fastmath=True)  # fastmath: integer-valued float32 sums stay exact
def area_3to2(src, out):
    """``src`` (3R, 3Q, C) uint8 (C-contiguous) -> ``out`` (2R, 2Q, C) uint8 (C-contiguous), returned."""
    h, w, c = src.shape
    n = w * c
    rows = src.reshape(h, n)
    orows = out.reshape(out.shape[0], out.shape[1] * c)
    v0 = np.empty(n, np.float32)  # 2a + b of source rows 3r, 3r + 1: destination row 2r, before the columns
    v1 = np.empty(n, np.float32)  # b + 2c of source rows 3r + 1, 3r + 2: destination row 2r + 1
    ninth, half, two = np.float32(1.0 / 9.0), np.float32(0.5), np.float32(2.0)
    for r in range(h // 3):
        a, b, cc = rows[3 * r], rows[3 * r + 1], rows[3 * r + 2]
        for k in range(n):
            bk = np.float32(b[k])
            v0[k] = two * np.float32(a[k]) + bk
            v1[k] = bk + two * np.float32(cc[k])
        o0, o1 = orows[2 * r], orows[2 * r + 1]
        s = 0
        d = 0
        for _ in range(w // 3):
            for ch in range(c):
                x0 = s + ch
                x1 = x0 + c
                x2 = x1 + c
                m0, m1 = v0[x1], v1[x1]
                o0[d + ch] = np.uint8(np.int32((two * v0[x0] + m0) * ninth + half))
                o0[d + c + ch] = np.uint8(np.int32((m0 + two * v0[x2]) * ninth + half))
                o1[d + ch] = np.uint8(np.int32((two * v1[x0] + m1) * ninth + half))
                o1[d + c + ch] = np.uint8(np.int32((m1 + two * v1[x2]) * ninth + half))
            s += 3 * c
            d += 2 * c
    return out
