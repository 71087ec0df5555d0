"""pmmd.body.lbs, the CPU forward the loaders, converters and the CPU step pose with: smplx's bodies up to float32
rounding, translation added as smplx adds it, and the same bodies in any batch (a sample is one forward)."""

import numpy as np
import pytest
import torch

from pmmd.body import lbs

#: largest vertex / joint difference from smplx's float32 forward (metres): float32 rounding at up to ~15 m
TOL = 2e-6


def _bodies(n, seed=0, kid=True):
    g = np.random.default_rng(seed)
    betas = g.normal(0, 1.0, (n, 11)).astype(np.float32)
    betas[:, 10] = np.where(np.arange(n) % 3 == 0, 0.4, 0.0) if kid else 0.0
    go = g.normal(0, 1.5, (n, 3)).astype(np.float32)
    go[0] = 0.0  # the zero rotation (smplx's 1e-8 shift of the angle)
    bp = g.normal(0, 0.4, (n, 69)).astype(np.float32)
    tr = np.stack([g.uniform(-3, 3, n), g.uniform(-1, 1, n), g.uniform(2, 15, n)], 1).astype(np.float32)
    return betas, go, bp, tr


def test_pose_is_smplx_up_to_float32_rounding(standin_model):
    betas, go, bp, tr = _bodies(7)
    with torch.no_grad():
        ref = {k: v.numpy() for k, v in standin_model(betas, go, bp, tr).items()}
    out = standin_model.pose(betas, go, bp, tr)
    for k in ("vertices", "joints", "pelvis"):
        assert out[k].dtype == np.float32 and out[k].shape == ref[k].shape, k
        assert np.abs(out[k] - ref[k]).max() <= TOL, k
    # against smplx in float64, the CPU forward is no worse than smplx's own float32 forward
    import copy

    d = copy.deepcopy(standin_model).double()
    with torch.no_grad():
        exact = d(*(a.astype(np.float64) for a in (betas, go, bp, tr)))["vertices"].numpy()
    assert np.abs(out["vertices"] - exact).max() <= np.abs(ref["vertices"] - exact).max() + 1e-7


def test_translation_is_added_as_smplx_adds_it_and_batches_do_not_matter(standin_model):
    betas, go, bp, tr = _bodies(6, seed=1)
    full = standin_model.pose(betas, go, bp, tr)
    zero = standin_model.pose(betas, go, bp)
    assert np.array_equal(full["vertices"], zero["vertices"] + tr[:, None])  # bit for bit (pmmd.augment.deferred)
    assert np.array_equal(full["joints"], zero["joints"] + tr[:, None])
    for sel in ([2], [1, 2], [0, 2, 3, 4, 5]):  # alone, with a neighbour, with all but one (BLAS kernels differ)
        part = standin_model.pose(betas[sel], go[sel], bp[sel], tr[sel])
        assert np.array_equal(part["vertices"], full["vertices"][sel])
    many = [np.concatenate([a] * 4) for a in (betas, go, bp, tr)]  # 24 bodies: two blocks
    assert np.array_equal(standin_model.pose(*many)["vertices"][18:], full["vertices"])


def test_sparse_weights_hold_every_nonzero_weight():
    g = np.random.default_rng(3)
    w = np.where(g.random((50, 24)) < 0.12, g.random((50, 24)), 0.0)
    w[0] = 0.0
    w[1, 5] = 1.0
    idx, wk = lbs.sparse_weights(w)
    assert idx.shape == wk.shape and idx.shape[1] == int((w != 0).sum(1).max())
    back = np.zeros_like(w)
    np.add.at(back, (np.repeat(np.arange(50), idx.shape[1]), idx.ravel()), wk.ravel())
    assert np.array_equal(back, w)


def test_a_tree_with_a_child_before_its_parent_is_refused(standin_model):
    class Fake:
        pass

    s = standin_model.smpl
    f = Fake()
    for k in ("shapedirs", "J_regressor", "v_template", "lbs_weights", "posedirs", "vertex_joint_selector"):
        setattr(f, k, getattr(s, k))
    parents = s.parents.clone()
    parents[3] = 5
    f.parents = parents
    with pytest.raises(ValueError, match="parent"):
        lbs.pose_tables(f)


_BLOCKS = """
import numpy as np
from pmmd.body import standin_body_model
m = standin_body_model()
g = np.random.default_rng(5)
n = 40
betas = g.normal(0, 1, (n, 11)).astype(np.float32); betas[:, 10] = 0
go = g.normal(0, 1, (n, 3)).astype(np.float32); bp = g.normal(0, 0.4, (n, 69)).astype(np.float32)
alone = np.concatenate([m.pose(betas[i:i + 1], go[i:i + 1], bp[i:i + 1])["vertices"] for i in range(n)])
for k in (2, 9, 16, 17, 31, 32, 33, 40):
    assert np.array_equal(m.pose(betas[:k], go[:k], bp[:k])["vertices"], alone[:k]), k
print("ok")
"""


@pytest.mark.slow
@pytest.mark.parametrize("isa", [None, "AVX2"])
def test_any_batch_size_gives_the_bodies_posed_alone(isa, tmp_path):
    """Batches past one block (17-40 bodies), also with MKL on its AVX2 path (as on AMD hosts), where one large
    product computes its last rows differently; a subprocess, as MKL reads the setting when it loads."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PMMD_CACHE=os.environ.get("PMMD_CACHE", str(tmp_path)))
    if isa:
        env["MKL_ENABLE_INSTRUCTIONS"] = isa
    r = subprocess.run([sys.executable, "-c", _BLOCKS], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
