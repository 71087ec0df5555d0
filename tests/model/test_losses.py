"""The masked losses of pmmd.model.losses on a batch mixing labelled rows and rows whose GT is unknown (NaN: a
2D-only person has no SMPL and no translation): every gradient is finite, and equals the gradient of the labelled
rows alone (the unlabelled rows get exactly 0)."""

from __future__ import annotations

import pytest
import torch

from pmmd.model import losses as L

K, V = 7, 12
FLAG = torch.tensor([True, False, True, True, False, False, True])


def _gt(*shape: int) -> torch.Tensor:
    g = torch.randn(K, *shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    g[~FLAG] = float("nan")
    return g


def _pred(*shape: int) -> torch.Tensor:
    return torch.randn(K, *shape, generator=torch.Generator().manual_seed(2), dtype=torch.float64).requires_grad_()


CASES = {
    "betas": (lambda p, g, f: L.loss_betas(p[0], g[0], f), [(10,)], [(11,)]),
    "pose": (lambda p, g, f: L.loss_pose(p[0], g[0], f), [(24, 3, 3)], [(24, 3, 3)]),
    "trans": (lambda p, g, f: L.loss_trans(p[0], g[0], f), [(3,)], [(3,)]),
    "vert_local": (lambda p, g, f: L.loss_vert_local(p[0], g[0], f), [(V, 3)], [(V, 3)]),
    "vert_global": (lambda p, g, f: L.loss_vert_global(p[0], p[1], g[0], g[1], f), [(V, 3), (3,)], [(V, 3), (3,)]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_unlabelled_rows_with_nan_gt_give_finite_gradients_equal_to_the_labelled_rows_alone(name):
    fn, pshapes, gshapes = CASES[name]
    pred = [_pred(*s) for s in pshapes]
    gt = [_gt(*s) for s in gshapes]
    loss = fn(pred, gt, FLAG)
    loss.backward()
    assert torch.isfinite(loss)
    for p in pred:
        assert torch.isfinite(p.grad).all(), f"{name}: NaN in the gradient"
        assert (p.grad[~FLAG] == 0).all()

    sub = [p.detach()[FLAG].clone().requires_grad_() for p in pred]
    alone = fn(sub, [g[FLAG] for g in gt], torch.ones(int(FLAG.sum()), dtype=torch.bool))
    alone.backward()
    torch.testing.assert_close(loss.detach(), alone.detach(), rtol=1e-15, atol=0)
    for p, s in zip(pred, sub):
        torch.testing.assert_close(p.grad[FLAG], s.grad, rtol=0, atol=1e-15)


def test_a_batch_without_labelled_rows_is_exactly_zero_and_in_the_graph():
    p = _pred(V, 3)
    loss = L.loss_vert_local(p, torch.full((K, V, 3), float("nan"), dtype=torch.float64), torch.zeros(K, dtype=bool))
    loss.backward()
    assert loss.item() == 0.0 and (p.grad == 0).all()
