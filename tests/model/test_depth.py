"""Global depth head: shapes, positivity, every FPN level reaching the output; the masked canonical depth loss."""

import numpy as np
import pytest
import torch

from pmmd.augment import add_canonical
from pmmd.model.depth_head import DepthHead, canonical_depth_factor, depth_loss

H, W = 64, 96


def _fpn(n=2, c=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {str(i): torch.randn(n, c, H // 2 ** (i + 2), W // 2 ** (i + 2), generator=g) for i in range(4)}


def _K(f, cx=W / 2, cy=H / 2, fy=None):
    return torch.tensor([[f, 0.0, cx], [0.0, f if fy is None else fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)


def test_depth_head_shapes_init_and_every_level_matters():
    torch.manual_seed(0)
    head = DepthHead(16, channels=32, groups=8, init_depth=8.0)
    feats = _fpn()
    depth, merged = head(feats)
    assert depth.shape == (2, 1, H // 4, W // 4) and merged.shape == (2, 32, H // 4, W // 4)
    assert head.out_channels == 32 and (depth > 0).all()
    assert torch.allclose(depth, torch.full_like(depth, 8.0), rtol=0.05)
    for name in "0123":  # each level changes the merged map and receives gradient
        f2 = dict(feats)
        f2[name] = feats[name] + 1.0
        assert not torch.allclose(head(f2)[1], merged)
    head.zero_grad()
    (depth.sum() + merged.sum()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in head.parameters())
    with pytest.raises(ValueError, match="feature map"):
        head({k: v for k, v in feats.items() if k != "3"})


def test_canonical_factor_is_the_loaders_rule():
    K = torch.stack([_K(1778.0), _K(900.0, fy=950.0, cx=40.0, cy=30.0)])
    np.testing.assert_allclose(canonical_depth_factor(K).numpy(), [1000 / 1778, 1000 / 925], rtol=1e-6)
    # same ratio as the loaders' pelvis_canonical (pmmd.augment.targets.add_canonical)
    rec = {"image_size": np.array([H, W]), "K": K[1].numpy(), "pelvis": np.array([[0.3, -0.2, 7.0]]),
           "transl": np.array([[0.3, -0.4, 7.0]])}
    add_canonical(rec)
    np.testing.assert_allclose(rec["pelvis_canonical"][0, 2] / 7.0, canonical_depth_factor(K)[1], rtol=1e-6)
    with pytest.raises(ValueError, match="3, 3"):
        canonical_depth_factor(K[0])


def _scene():
    """Two canvases with a disc of body pixels whose depth is an affine function of the pixel centre, and the
    1/4-resolution prediction equal to the canonical GT (bilinear upsampling reproduces affine functions)."""
    yy, xx = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    disc = (xx - 50) ** 2 + (yy - 30) ** 2 < 17 ** 2
    plane = lambda x, y: 6.0 + 0.01 * x - 0.02 * y  # noqa: E731
    gt = torch.stack([torch.where(disc, plane(xx, yy), 0.0), torch.where(disc.flip(1), 2 * plane(xx, yy), 0.0)])
    K = torch.stack([_K(1778.0), _K(800.0, fy=820.0)])
    fac = canonical_depth_factor(K)
    ys, xs = torch.meshgrid(torch.arange(H // 4) * 4 + 2.0, torch.arange(W // 4) * 4 + 2.0, indexing="ij")
    pred = torch.stack([plane(xs, ys) * fac[0], 2 * plane(xs, ys) * fac[1]])[:, None]
    return pred, gt, K, disc


def test_depth_loss_zero_at_gt_positive_when_perturbed_and_background_ignored():
    pred, gt, K, disc = _scene()
    assert float(depth_loss(pred, gt, K)) < 1e-5
    assert float(depth_loss(pred * 1.1, gt, K)) > 0.1
    # wrong canonicalisation (metric depth as target) is caught
    assert float(depth_loss(pred / canonical_depth_factor(K)[:, None, None, None], gt, K)) > 1.0
    # prediction cells whose bilinear support holds no body pixel do not matter
    far = pred.clone()
    far[:, :, :, :4] = 1e3
    assert float(depth_loss(far, gt, K)) < 1e-5
    # at canvas resolution exactly the body pixels count: the mean |error| over them
    up = torch.nn.functional.interpolate(pred, size=(H, W), mode="bilinear", align_corners=False)
    noisy = torch.where(torch.stack([disc, disc.flip(1)])[:, None], up, up + 50.0)
    assert float(depth_loss(noisy, gt, K)) < 1e-5
    noisy[0, 0, 30, 50] += 2.0 * float(disc.sum() + disc.sum())  # one body pixel off by 2 x (body pixels)
    assert abs(float(depth_loss(noisy, gt, K)) - 2.0) < 1e-3


def test_depth_loss_without_bodies_and_errors():
    pred = torch.ones(2, 1, H // 4, W // 4, requires_grad=True)
    loss = depth_loss(pred, torch.zeros(2, H, W), torch.stack([_K(1000.0)] * 2))
    assert loss.item() == 0.0
    loss.backward()
    assert pred.grad is not None and pred.grad.abs().sum() == 0
    with pytest.raises(ValueError, match="pred"):
        depth_loss(pred[:, 0], torch.zeros(2, H, W), torch.stack([_K(1000.0)] * 2))
