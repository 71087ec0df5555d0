"""The numba z-buffer kernel (one compiled function, cached on disk). Imported only on the first render,
so that importing :mod:`pmmd.render` neither imports numba nor compiles anything.

Rules (docs/rendering.md, "Z-buffer"): sample (r, c) lies at grid point ``(c + 0.5, r + 0.5)``; a triangle
covers a sample when each edge function is > 0, or == 0 on a top or left edge (top-left fill rule, edge
functions evaluated with the edge's end points in a canonical order (:func:`_edge_setup`), so the two triangles sharing an edge
get exactly opposite values and exactly one of them takes a sample on it); depth is the screen-affine 1/z;
a fragment replaces the stored one only if its 1/z is strictly larger, and bodies are drawn in order, so at
exactly equal 1/z the lower body index keeps the pixel; polygons are clipped against z = near first.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..cache import use_numba_cache

use_numba_cache()


@nb.njit(cache=True, inline="always")
def _edge_setup(ax, ay, bx, by):
    """Edge a -> b as (base x, base y, dx, dy, sign) with the end points in canonical (lexicographic) order:
    E(p) = sign * (dx * (py - base y) - dy * (px - base x)), so that E(a, b, p) == -E(b, a, p) bit for bit."""
    if ax < bx or (ax == bx and ay < by):
        return ax, ay, bx - ax, by - ay, 1.0
    return bx, by, ax - bx, ay - by, -1.0


@nb.njit(cache=True, inline="always")
def _edge(ax, ay, bx, by, px, py):
    x0, y0, dx, dy, sg = _edge_setup(ax, ay, bx, by)
    return sg * (dx * (py - y0) - dy * (px - x0))


@nb.njit(cache=True, inline="always")
def _top_left(ax, ay, bx, by):
    # for triangles with positive area in the y-down grid: interior right of / below the edge
    dy = by - ay
    return dy < 0 or (dy == 0 and bx - ax > 0)


@nb.njit(cache=True, error_model="numpy")
def rasterize(verts, faces, face_lo, face_hi, vert_start, cam, grid, near, cull, iz_buf, inst, stamp, alone,
              depth, visible, vbox):
    """Draw bodies b = 0..P-1 (faces[face_lo[b]:face_hi[b]] index verts[vert_start[b]:]) into
    ``iz_buf`` (1/z, 0 = empty) and ``inst`` (b + 1), and count in ``alone[b]`` the samples b covers at all
    (``stamp`` holds the last body that covered a sample; initialise it to -1; an empty ``stamp``: no
    counts). Then, in one pass over the
    samples: ``depth`` (float32 z, 0 = empty), ``visible[b]`` samples won by b and ``vbox[b]`` their box
    [cmin, rmin, cmax + 1, rmax + 1] (initialise to (w, h, 0, 0): empty).

    cam = (fx, skew, cx, fy, cy); grid = (ox, oy, sx, sy): sample (r, c) is the image point
    (ox + (c + 0.5) sx, oy + (r + 0.5) sy). ``cull``: drop faces whose projected area has the sign of a
    back face, the winding of each body taken from the sign of its volume."""
    counting = stamp.size > 0
    fx, sk, cx, fy, cy = cam[0], cam[1], cam[2], cam[3], cam[4]
    ox, oy, sx, sy = grid[0], grid[1], grid[2], grid[3]
    h, w = iz_buf.shape
    n = verts.shape[0]
    gx = np.empty(n)
    gy = np.empty(n)
    for i in range(n):  # project once per vertex (vertices at z <= near are only used through clipping)
        z = verts[i, 2]
        if z > near:
            gx[i] = ((fx * verts[i, 0] + sk * verts[i, 1]) / z + cx - ox) / sx
            gy[i] = ((fy * verts[i, 1]) / z + cy - oy) / sy
    qx = np.empty(4)
    qy = np.empty(4)
    qz = np.empty(4)
    P = np.empty((3, 3))
    idx = np.empty(3, np.int64)
    nbody = face_lo.shape[0]
    for b in range(nbody):
        f0, f1, v0 = face_lo[b], face_hi[b], vert_start[b]
        front = 0.0
        if cull:  # orientation from the signed volume: > 0 for outward-wound meshes
            vol = 0.0
            for t in range(f0, f1):
                a, bb, c = faces[t, 0] + v0, faces[t, 1] + v0, faces[t, 2] + v0
                vol += (verts[a, 0] * (verts[bb, 1] * verts[c, 2] - verts[bb, 2] * verts[c, 1])
                        - verts[a, 1] * (verts[bb, 0] * verts[c, 2] - verts[bb, 2] * verts[c, 0])
                        + verts[a, 2] * (verts[bb, 0] * verts[c, 1] - verts[bb, 1] * verts[c, 0]))
            front = -1.0 if vol >= 0 else 1.0  # sign of the projected area of a front face
        label = np.uint8(b + 1)
        for t in range(f0, f1):
            nin = 0
            for j in range(3):
                idx[j] = faces[t, j] + v0
                for d in range(3):
                    P[j, d] = verts[idx[j], d]
                if P[j, 2] > near:
                    nin += 1
            if nin == 0:
                continue
            m = 0
            if nin == 3:
                for j in range(3):
                    qx[j], qy[j], qz[j] = gx[idx[j]], gy[idx[j]], P[j, 2]
                m = 3
            else:  # Sutherland-Hodgman against z = near: a triangle or a quad, all at z >= near
                for j in range(3):
                    k = (j + 1) % 3
                    zj, zk = P[j, 2], P[k, 2]
                    if zj > near:
                        qx[m], qy[m], qz[m] = gx[idx[j]], gy[idx[j]], zj
                        m += 1
                    if (zj > near) != (zk > near):
                        s = (near - zj) / (zk - zj)
                        X = P[j, 0] + s * (P[k, 0] - P[j, 0])
                        Y = P[j, 1] + s * (P[k, 1] - P[j, 1])
                        qx[m] = ((fx * X + sk * Y) / near + cx - ox) / sx
                        qy[m] = ((fy * Y) / near + cy - oy) / sy
                        qz[m] = near
                        m += 1
            for tri in range(m - 2):  # fan
                ax, ay, az = qx[0], qy[0], qz[0]
                bx, by, bz = qx[tri + 1], qy[tri + 1], qz[tri + 1]
                ccx, ccy, ccz = qx[tri + 2], qy[tri + 2], qz[tri + 2]
                area = _edge(ax, ay, bx, by, ccx, ccy)
                if not (area != 0.0 and abs(area) < np.inf) or (cull and area * front < 0.0):  # 0, NaN, inf: skip
                    continue
                c0 = max(0.0, min(float(w), np.ceil(min(ax, bx, ccx) - 0.5)))
                c1 = max(-1.0, min(float(w - 1), np.floor(max(ax, bx, ccx) - 0.5)))
                r0 = max(0.0, min(float(h), np.ceil(min(ay, by, ccy) - 0.5)))
                r1 = max(-1.0, min(float(h - 1), np.floor(max(ay, by, ccy) - 0.5)))
                if c1 < c0 or r1 < r0:  # no sample centre in its box (small or off-grid triangles): no setup
                    continue
                if area < 0.0:  # orient to positive area (both windings drawn when not culling)
                    bx, by, bz, ccx, ccy, ccz = ccx, ccy, ccz, bx, by, bz
                    area = -area
                ia, ib, ic = 1.0 / az, 1.0 / bz, 1.0 / ccz
                tl0 = _top_left(bx, by, ccx, ccy)
                tl1 = _top_left(ccx, ccy, ax, ay)
                tl2 = _top_left(ax, ay, bx, by)
                x0, y0, dx0, dy0, s0 = _edge_setup(bx, by, ccx, ccy)
                x1, y1, dx1, dy1, s1 = _edge_setup(ccx, ccy, ax, ay)
                x2, y2, dx2, dy2, s2 = _edge_setup(ax, ay, bx, by)
                for r in range(int(r0), int(r1) + 1):
                    py = r + 0.5
                    q0, q1, q2 = py - y0, py - y1, py - y2
                    for c in range(int(c0), int(c1) + 1):
                        px = c + 0.5
                        e0 = s0 * (dx0 * q0 - dy0 * (px - x0))
                        if not (e0 > 0.0 or (e0 == 0.0 and tl0)):  # NaN: not covered
                            continue
                        e1 = s1 * (dx1 * q1 - dy1 * (px - x1))
                        if not (e1 > 0.0 or (e1 == 0.0 and tl1)):  # NaN: not covered
                            continue
                        e2 = s2 * (dx2 * q2 - dy2 * (px - x2))
                        if not (e2 > 0.0 or (e2 == 0.0 and tl2)):  # NaN: not covered
                            continue
                        iz = (e0 * ia + e1 * ib + e2 * ic) / (e0 + e1 + e2)
                        if counting and stamp[r, c] != b:
                            stamp[r, c] = b
                            alone[b] += 1
                        if iz > iz_buf[r, c]:
                            iz_buf[r, c] = iz
                            inst[r, c] = label
    for r in range(h):
        for c in range(w):
            k = inst[r, c]
            if k > 0:
                depth[r, c] = np.float32(1.0 / iz_buf[r, c])
                k -= 1
                visible[k] += 1
                vbox[k, 0] = min(vbox[k, 0], c)
                vbox[k, 1] = min(vbox[k, 1], r)
                vbox[k, 2] = max(vbox[k, 2], c + 1)
                vbox[k, 3] = max(vbox[k, 3], r + 1)
