"""Numba kernels of :mod:`pmmd.body.lbs` (cached on disk). Imported on the first CPU pose only, so that importing
:mod:`pmmd.body` neither imports numba nor compiles anything."""

from __future__ import annotations

import numba as nb
import numpy as np

from ..cache import use_numba_cache

use_numba_cache()


@nb.njit(cache=True)
def rodrigues(rot_vecs, out):
    """(N, 3) axis-angle -> (N, 3, 3) rotation matrices, float64, with smplx's ``batch_rodrigues`` formula
    (the angle is the norm of ``rot_vecs + 1e-8``, so a zero vector gives the identity)."""
    for i in range(rot_vecs.shape[0]):
        x, y, z = rot_vecs[i, 0], rot_vecs[i, 1], rot_vecs[i, 2]
        a = np.sqrt((x + 1e-8) ** 2 + (y + 1e-8) ** 2 + (z + 1e-8) ** 2)
        rx, ry, rz = x / a, y / a, z / a
        s, c1 = np.sin(a), 1.0 - np.cos(a)
        # R = I + sin K + (1 - cos) K K, K the cross-product matrix of the unit axis
        out[i, 0, 0] = 1.0 + c1 * (-rz * rz - ry * ry)
        out[i, 0, 1] = -s * rz + c1 * (rx * ry)
        out[i, 0, 2] = s * ry + c1 * (rx * rz)
        out[i, 1, 0] = s * rz + c1 * (rx * ry)
        out[i, 1, 1] = 1.0 + c1 * (-rz * rz - rx * rx)
        out[i, 1, 2] = -s * rx + c1 * (ry * rz)
        out[i, 2, 0] = -s * ry + c1 * (rx * rz)
        out[i, 2, 1] = s * rx + c1 * (ry * rz)
        out[i, 2, 2] = 1.0 + c1 * (-ry * ry - rx * rx)


@nb.njit(cache=True)
def skin(offsets, v_template, J_template, J_shapedirs, betas, rot, parents, idx, wts, extra, out_v, out_j):
    """Pose bodies b = 0..B-1 at zero translation.

    ``offsets`` (B, 3V) float32: the shape and pose blend offsets (shapedirs betas + posedirs pose_feature);
    ``rot`` (B, J, 3, 3) the local rotations; ``parents`` (J,) with every parent before its child; ``idx`` /
    ``wts`` (V, k) each vertex's non-zero skinning weights; ``extra`` (E,) the vertices smplx appends as
    landmark joints. Writes vertices ``out_v`` (B, V, 3) and joints ``out_j`` (B, J + E, 3), float32, computed in
    float64 and rounded once."""
    nb_, nj = rot.shape[0], rot.shape[1]
    nv, k = idx.shape
    nl = betas.shape[1]
    J = np.empty((nj, 3))
    Rw = np.empty((nj, 3, 3))
    tw = np.empty((nj, 3))
    A = np.empty((nj, 12))
    for b in range(nb_):
        for j in range(nj):
            for a in range(3):
                s = J_template[j, a]
                for q in range(nl):
                    s += J_shapedirs[j, a, q] * betas[b, q]
                J[j, a] = s
        for j in range(nj):
            p = parents[j]
            if p < 0:
                for a in range(3):
                    tw[j, a] = J[j, a]
                    for c in range(3):
                        Rw[j, a, c] = rot[b, j, a, c]
            else:
                for a in range(3):
                    s = tw[p, a]
                    for c in range(3):
                        s += Rw[p, a, c] * (J[j, c] - J[p, c])
                    tw[j, a] = s
                    for c in range(3):
                        Rw[j, a, c] = Rw[p, a, 0] * rot[b, j, 0, c] + Rw[p, a, 1] * rot[b, j, 1, c] \
                            + Rw[p, a, 2] * rot[b, j, 2, c]
        for j in range(nj):  # the relative transform [Rw | tw - Rw J] of each joint, row-major 3 x 4
            for a in range(3):
                A[j, 4 * a] = Rw[j, a, 0]
                A[j, 4 * a + 1] = Rw[j, a, 1]
                A[j, 4 * a + 2] = Rw[j, a, 2]
                A[j, 4 * a + 3] = tw[j, a] - (Rw[j, a, 0] * J[j, 0] + Rw[j, a, 1] * J[j, 1] + Rw[j, a, 2] * J[j, 2])
                out_j[b, j, a] = tw[j, a]
        for v in range(nv):
            x = v_template[v, 0] + offsets[b, 3 * v]
            y = v_template[v, 1] + offsets[b, 3 * v + 1]
            z = v_template[v, 2] + offsets[b, 3 * v + 2]
            for a in range(3):
                r0 = 0.0
                r1 = 0.0
                r2 = 0.0
                r3 = 0.0
                for q in range(k):
                    wq = wts[v, q]
                    jq = idx[v, q]
                    r0 += wq * A[jq, 4 * a]
                    r1 += wq * A[jq, 4 * a + 1]
                    r2 += wq * A[jq, 4 * a + 2]
                    r3 += wq * A[jq, 4 * a + 3]
                out_v[b, v, a] = r0 * x + r1 * y + r2 * z + r3
        for e in range(extra.shape[0]):
            for a in range(3):
                out_j[b, nj + e, a] = out_v[b, extra[e], a]
