"""SMPL's linear blend skinning on the CPU without autograd: the loaders', converters' and CPU step's one forward.

The same mathematics as ``smplx.lbs.lbs`` (shape blend shapes, pose correctives, the kinematic chain, skinning),
arranged for posing the ~10 bodies of one image cheaply (benchmarks/bench_body.py):

- the two dense products (``shapedirs`` betas and ``posedirs`` pose_feature) are float32 matrix products under
  the fixed forward thread count (:data:`pmmd.threads.FORWARD_THREADS`), as smplx does them;
- the rest joints come from the joint-space shape directions ``J = J_regressor v_template + (J_regressor
  shapedirs) betas`` instead of regressing them from the 6890 shaped vertices of every body;
- the chain and the skinning run in one numba kernel (:mod:`.lbs_kernel`) in float64, blending only each
  vertex's non-zero weights (SMPL and the stand-in have at most 4), rounded to float32 once.

Vertices and joints are float32 at zero translation; ``transl`` is then added in float32, as smplx adds it, so
that a body posed here with its translation equals one posed at zero translation plus that translation, bit for
bit, and a body's vertices do not depend on which other bodies share its forward (:data:`BLOCK_ROWS`): the
loaders pose subsets of an image's bodies (those a crop or canvas shows) and :mod:`pmmd.augment.deferred` poses them
all, and the maps must agree bit for bit. Against smplx the difference is float32 rounding only (measured in
tests/body/test_lbs.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pmmd.threads import torch_threads


#: rows of each of the two blend products: the bodies are posed in blocks of this many rows (zero rows pad the
#: last), one product of one shape per block. BLAS computes a row differently for 1, 2-8 and more rows, and on
#: some instruction sets also by its position in a large product (MKL's AVX2 path: the last rows of a 31- or
#: 32-row product; measured, the last float32 bit of a vertex moves), so a body posed alone, with its neighbours
#: of a crop or with all bodies of the image gets the same vertices bit for bit (tested, also under AVX2)
BLOCK_ROWS = 16


@dataclass(frozen=True)
class PoseTables:
    """What the CPU forward of one body model needs, taken from its smplx buffers once."""

    v_template: np.ndarray  # (V, 3) float64
    shapedirs: torch.Tensor  # (NB, 3V) float32
    posedirs: torch.Tensor  # (207, 3V) float32 (smplx's own buffer, not a copy)
    J_template: np.ndarray  # (J, 3) float64
    J_shapedirs: np.ndarray  # (J, 3, NB) float64
    parents: np.ndarray  # (J,) int64, parents[0] = -1
    idx: np.ndarray  # (V, k) int64: each vertex's joints with a non-zero weight (padded with joint 0)
    wts: np.ndarray  # (V, k) float64: their weights (0 for the padding)
    extra: np.ndarray  # (E,) int64: vertices appended as landmark joints
    packed: torch.Tensor | None = None  # posedirs packed once for MKL's BLOCK_ROWS-row product (None: no MKL)


def _packed(posedirs: torch.Tensor) -> torch.Tensor | None:
    """``posedirs`` packed for MKL's product of BLOCK_ROWS rows (``torch.ops.mkl``, in torch's x86 builds), or None.
    A packed operand is read as it lies instead of being repacked on every call: the product of a block, which
    streams the 17 MB matrix from memory, costs less (docs/performance.md, "bench_body.py"; the script times the
    whole forward, warm and cold). The
    same block shape always takes the same packed path, so a row's result still does not depend on the others."""
    mkl = getattr(torch.ops, "mkl", None)
    if not torch.backends.mkl.is_available() or mkl is None or not hasattr(mkl, "_mkl_reorder_linear_weight"):
        return None
    try:
        return mkl._mkl_reorder_linear_weight(posedirs.T.contiguous(), BLOCK_ROWS)
    except RuntimeError:  # an MKL build without the packed API
        return None


def sparse_weights(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(index (V, k), weight (V, k)) of each vertex's non-zero skinning weights, in ascending joint order, padded
    with weight 0 on joint 0 (``k`` the largest count; adding 0 x A changes no sum)."""
    w = np.asarray(weights, np.float64)
    nz = w != 0
    k = max(1, int(nz.sum(1).max(initial=0)))
    order = np.argsort(~nz, axis=1, kind="stable")[:, :k]
    wk = np.take_along_axis(w, order, 1)
    return np.where(wk != 0, order, 0).astype(np.int64), wk


def pose_tables(smpl: Any) -> PoseTables:
    """:class:`PoseTables` of an ``smplx.SMPL`` module (its buffers on the CPU)."""
    parents = smpl.parents.detach().cpu().numpy().astype(np.int64).copy()
    parents[0] = -1
    if any(not 0 <= parents[j] < j for j in range(1, len(parents))):
        raise ValueError("the kinematic tree must list every parent before its children")
    sd = smpl.shapedirs.detach().cpu().double()  # (V, 3, NB)
    jreg = smpl.J_regressor.detach().cpu().double()
    vt = smpl.v_template.detach().cpu().double()
    idx, wts = sparse_weights(smpl.lbs_weights.detach().cpu().numpy())
    return PoseTables(
        v_template=vt.numpy(), shapedirs=smpl.shapedirs.detach().cpu().reshape(-1, sd.shape[-1]).T.contiguous(),
        posedirs=smpl.posedirs.detach().cpu(), J_template=(jreg @ vt).numpy(),
        J_shapedirs=torch.einsum("jv,vkl->jkl", jreg, sd).numpy(), parents=parents, idx=idx, wts=wts,
        extra=smpl.vertex_joint_selector.extra_joints_idxs.detach().cpu().numpy().astype(np.int64),
        packed=_packed(smpl.posedirs.detach().cpu()))


def pose(tables: PoseTables, betas: np.ndarray, full_pose: np.ndarray, transl: np.ndarray | None = None
         ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (B, V, 3) and joints (B, J + E, 3), float32, of ``betas`` (B, NB) and axis-angle ``full_pose``
    (B, 3 J: global orientation first), translated by ``transl`` (B, 3) in float32 if given."""
    from .lbs_kernel import rodrigues, skin  # numba: compiled (or loaded from its cache) on the first call

    betas = np.ascontiguousarray(betas, np.float32)
    b, nj = betas.shape[0], len(tables.parents)
    full_pose = np.asarray(full_pose, np.float32).reshape(b, nj, 3)
    rot = np.empty((b * nj, 3, 3))
    rodrigues(full_pose.reshape(-1, 3).astype(np.float64), rot)
    rot = rot.reshape(b, nj, 3, 3)
    # smplx's pose feature, float32 (its rotation matrices are float32)
    rows = -(-b // BLOCK_ROWS) * BLOCK_ROWS  # zero rows up to whole blocks: see BLOCK_ROWS
    feat = np.zeros((rows, rot.shape[1] * 9 - 9), np.float32)
    feat[:b] = (rot[:, 1:].astype(np.float32) - np.eye(3, dtype=np.float32)).reshape(b, -1)
    shape = np.zeros((rows, betas.shape[1]), np.float32)
    shape[:b] = betas
    offsets = np.empty((rows, tables.posedirs.shape[1]), np.float32)
    with torch_threads():
        for i in range(0, rows, BLOCK_ROWS):  # one product of one shape per block: see BLOCK_ROWS
            s = slice(i, i + BLOCK_ROWS)
            out = torch.from_numpy(offsets[s])
            if tables.packed is None:
                torch.addmm(torch.from_numpy(shape[s]) @ tables.shapedirs, torch.from_numpy(feat[s]),
                            tables.posedirs, out=out)
            else:  # pose correctives from the packed matrix, then the shape term added
                out.copy_(torch.ops.mkl._mkl_linear(torch.from_numpy(feat[s]), tables.packed, tables.posedirs.T,
                                                    None, BLOCK_ROWS))
                torch.addmm(out, torch.from_numpy(shape[s]), tables.shapedirs, out=out)
    nv = len(tables.v_template)
    verts = np.empty((b, nv, 3), np.float32)
    joints = np.empty((b, nj + len(tables.extra), 3), np.float32)
    skin(offsets, tables.v_template, tables.J_template, tables.J_shapedirs, betas.astype(np.float64), rot,
         tables.parents, tables.idx, tables.wts, tables.extra, verts, joints)
    if transl is not None:
        t = np.asarray(transl, np.float32).reshape(b, 1, 3)
        verts += t
        joints += t
    return verts, joints
