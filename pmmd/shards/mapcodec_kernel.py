"""numba kernels of the ``rle-planar`` map codec (see :mod:`pmmd.shards.mapcodec`), cached on disk and imported
only on the first map encode / decode, so importing :mod:`pmmd.shards` neither imports numba nor compiles.

Stream (before zstd): a 20-byte header ``b"PMR1"``, u32 LE: segment bytes, depth pixels, extra bytes, escape
bytes; then the four sections. Segments: each row, left to right, as runs of equal instance id and equal "has
depth": one byte instance id, then a LEB128 varint ``length << 1 | has_depth``. Residuals: one 4-bit code per depth
pixel (depth != 0) in raster order, two per byte (even pixel in the low nibble): the zigzag ``zz`` of ``depth -
prediction`` when below 15, else 15 and one extra byte: ``zz`` (15..254) or 255 = escape. Escapes: the escaped
pixels' depth values, u16 LE. (Nibbles, not bytes: zstd's Huffman coder spends at least one bit per byte, and most
residuals are -1, 0 or 1; a byte of two codes lets it code pairs.)

The prediction of pixel (r, c) uses its left neighbour ``a`` (same segment), upper ``b`` and upper-left ``c``
neighbours when they hold depth of the same instance id: ``a + b - c``, else ``(a + b) >> 1`` (no c), ``a`` (no b),
``b`` (first pixel of the segment); a pixel with none of them is an escape. (Measured on rendered maps: this planar
predictor leaves 1.75 bits of residual entropy per depth pixel; MED 2.25, averaged plane estimates 2.0-2.4.)
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..cache import use_numba_cache

use_numba_cache()

MAGIC = np.frombuffer(b"PMR1", np.uint8)
HEADER = 20
ESC = 255
NIB = 15  # the nibble code saying: see the extra byte


@nb.njit(cache=True)
def _put_varint(buf, pos, v):
    while v >= 128:
        buf[pos] = (v & 127) | 128
        pos += 1
        v >>= 7
    buf[pos] = v
    return pos + 1


@nb.njit(cache=True)
def _put_u32(buf, pos, v):
    for k in range(4):
        buf[pos + k] = (v >> (8 * k)) & 255


@nb.njit(cache=True)
def _u32(s, p):
    return np.int64(s[p]) | (np.int64(s[p + 1]) << 8) | (np.int64(s[p + 2]) << 16) | (np.int64(s[p + 3]) << 24)


@nb.njit(cache=True)
def encode(depth, inst):
    """(H, W) uint16 depth and uint8 instance -> the uint8 stream (before zstd)."""
    h, w = depth.shape
    seg = np.empty(4 * h * w + 16, np.uint8)
    nib = np.zeros(h * w // 2 + 1, np.uint8)
    extra = np.empty(h * w + 1, np.uint8)
    esc = np.empty(2 * h * w + 2, np.uint8)
    ns = 0
    t = 0
    nx = 0
    nesc = 0
    for r in range(h):
        c = 0
        while c < w:
            i = inst[r, c]
            fg = depth[r, c] != 0
            k0 = c
            while c < w and inst[r, c] == i and (depth[r, c] != 0) == fg:
                c += 1
            seg[ns] = i
            ns = _put_varint(seg, ns + 1, ((c - k0) << 1) | np.int64(fg))
            if not fg:
                continue
            a = np.int32(0)
            for k in range(k0, c):
                # The predictor is written out here and in decode: as a shared njit helper (also with
                # inline="always") the decode loop measured 4-6x slower.
                v = np.int32(depth[r, k])
                ok = True
                b = np.int32(0)
                if r > 0 and inst[r - 1, k] == i:
                    b = np.int32(depth[r - 1, k])
                if k > k0:
                    if b != 0:
                        cc = np.int32(0)
                        if inst[r - 1, k - 1] == i:
                            cc = np.int32(depth[r - 1, k - 1])
                        p = a + (b - cc) if cc != 0 else (a + b) >> 1
                    else:
                        p = a
                elif b != 0:
                    p = b
                else:
                    p = np.int32(0)
                    ok = False
                d = v - p
                zz = (d << 1) ^ (d >> 31)
                code = zz if (ok and zz < NIB) else NIB
                nib[t >> 1] |= np.uint8(code << (4 * (t & 1)))
                t += 1
                if code == NIB:
                    if ok and zz < ESC:
                        extra[nx] = zz
                    else:
                        extra[nx] = ESC
                        esc[nesc] = v & 255
                        esc[nesc + 1] = v >> 8
                        nesc += 2
                    nx += 1
                a = v
    nn = (t + 1) >> 1
    out = np.empty(HEADER + ns + nn + nx + nesc, np.uint8)
    out[:4] = MAGIC
    _put_u32(out, 4, ns)
    _put_u32(out, 8, t)
    _put_u32(out, 12, nx)
    _put_u32(out, 16, nesc)
    q = HEADER
    out[q:q + ns] = seg[:ns]
    q += ns
    out[q:q + nn] = nib[:nn]
    q += nn
    out[q:q + nx] = extra[:nx]
    q += nx
    out[q:] = esc[:nesc]
    return out


@nb.njit(cache=True)
def decode(s, mm, inst, out_m, scale):
    """Stream -> ``mm`` (uint16), ``inst`` (uint8) and, if ``out_m`` has the map's shape, ``out_m`` = mm * scale
    (float32); all three zero-initialised by the caller. Returns 0, or a negative code for a malformed stream."""
    h, w = mm.shape
    metres = out_m.shape[0] == h and out_m.shape[1] == w
    n_all = s.size
    if n_all < HEADER:
        return -1
    for k in range(4):
        if s[k] != MAGIC[k]:
            return -2
    ns = _u32(s, 4)
    npx = _u32(s, 8)
    nx = _u32(s, 12)
    nesc = _u32(s, 16)
    seg_end = HEADER + ns
    nib0 = seg_end
    px = nib0 + ((npx + 1) >> 1)
    x_end = px + nx
    pe = x_end
    if pe + nesc != n_all:
        return -3
    ps = HEADER
    t = 0
    for r in range(h):
        c = 0
        while c < w:
            if ps >= seg_end:
                return -4
            i = s[ps]
            ps += 1
            n = np.int64(0)
            sh = 0
            while True:
                if ps >= seg_end or sh > 35:
                    return -4
                byte = s[ps]
                ps += 1
                n |= (np.int64(byte) & 127) << sh
                if byte < 128:
                    break
                sh += 7
            fg = n & 1
            n >>= 1
            k0 = c
            c += n
            if n == 0 or c > w:
                return -5
            if i != 0:
                inst[r, k0:c] = i
            if fg == 0:
                continue
            if t + n > npx:
                return -6
            a = np.int32(0)
            for k in range(k0, c):
                zz = (np.int32(s[nib0 + (t >> 1)]) >> (4 * (t & 1))) & NIB
                t += 1
                if zz == NIB:
                    if px >= x_end:
                        return -7
                    zz = np.int32(s[px])
                    px += 1
                if zz == ESC:
                    if pe + 2 > n_all:
                        return -7
                    v = np.int32(s[pe]) | (np.int32(s[pe + 1]) << 8)
                    pe += 2
                else:
                    b = np.int32(0)
                    if r > 0 and inst[r - 1, k] == i:
                        b = np.int32(mm[r - 1, k])
                    if k > k0:
                        if b != 0:
                            cc = np.int32(0)
                            if inst[r - 1, k - 1] == i:
                                cc = np.int32(mm[r - 1, k - 1])
                            p = a + (b - cc) if cc != 0 else (a + b) >> 1
                        else:
                            p = a
                    elif b != 0:
                        p = b
                    else:
                        return -8
                    v = p + ((zz >> 1) ^ -(zz & 1))
                    if v <= 0 or v > 65535:
                        return -9
                mm[r, k] = v
                if metres:
                    out_m[r, k] = v * scale
                a = v
    if ps != seg_end or t != npx or px != x_end or pe != n_all:
        return -10
    return 0


@nb.njit(cache=True)
def depth_to_mm(d, out, max_m):
    """float32 metres ``d`` (1-D) -> ``out`` uint16 millimetres, ``rint(d * float32(1000))`` as numpy computes it
    (float32 product, round half to even), in one branch-free pass; False (``out`` then holds garbage) if a value is
    NaN, inf, negative, above ``max_m`` or positive but rounds to 0: :func:`pmmd.shards.schema.encode_depth` then
    says which."""
    k = np.float32(1000.0)
    bad = False
    for i in range(d.size):
        v = d[i]
        m = np.rint(v * k)
        bad |= not (v >= 0) or v > max_m or (m == 0 and v > 0)  # NaN fails v >= 0
        out[i] = np.uint16(m)
    return not bad
