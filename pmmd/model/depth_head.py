"""Global depth head: FPN levels P2-P5 merged to one 1/4-resolution map (semantic-FPN pattern) that predicts the
body-surface depth at the canonical focal f0 = 1000 px, and its masked loss with the targets it reads
(docs/model.md, "Global depth head").
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pmmd.geometry import CANONICAL_FOCAL, to_canonical_focal

from .losses import unlabelled_pixels

_MAX_LOG_DEPTH = math.log(1e4)  # 10 km: keeps exp finite under AMP; never reached by a sane prediction


def _block(cin: int, cout: int, groups: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.GroupNorm(min(groups, cout), cout),
                         nn.ReLU(inplace=True))


class DepthHead(nn.Module):
    """Semantic-FPN merge + depth predictor.

    Level i of ``featmap_names`` (P2 = index 0, stride 4) gets max(i, 1) stages of 3x3 conv + GroupNorm + ReLU,
    the last i of them each followed by a 2x bilinear upsampling to the next finer level's size, so every level
    arrives at P2's resolution; the sum is the merged map (``out_channels`` channels, returned for the
    translation head's CP-RoI pooling). A 1x1 conv predicts the log canonical depth; depth = exp(.), positive,
    initialised to ``init_depth`` metres everywhere (the bias).
    """

    def __init__(self, in_channels: int, channels: int = 128, featmap_names: Sequence[str] = ("0", "1", "2", "3"),
                 groups: int = 32, init_depth: float = 8.0) -> None:
        super().__init__()
        if init_depth <= 0:
            raise ValueError(f"depth_head init_depth must be > 0 metres, got {init_depth}")
        self.featmap_names = [str(n) for n in featmap_names]
        self.out_channels = int(channels)
        self.stages = nn.ModuleList()
        for i in range(len(self.featmap_names)):
            n = max(i, 1)
            self.stages.append(nn.ModuleList([_block(in_channels if j == 0 else channels, channels, groups)
                                               for j in range(n)]))
        self.predictor = nn.Conv2d(channels, 1, 1)
        nn.init.normal_(self.predictor.weight, std=1e-3)
        nn.init.constant_(self.predictor.bias, math.log(init_depth))

    def forward(self, features: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """``features`` name -> (N, C, h_i, w_i) -> (canonical depth (N, 1, h_0, w_0) in metres, > 0;
        merged map (N, out_channels, h_0, w_0))."""
        missing = [n for n in self.featmap_names if n not in features]
        if missing:
            raise ValueError(f"DepthHead: no feature map named {missing} (have {sorted(features)})")
        maps = [features[n] for n in self.featmap_names]
        merged = None
        for i, (x, stage) in enumerate(zip(maps, self.stages)):
            for j, block in enumerate(stage):
                x = block(x)
                if i > 0:  # upsample to the next finer level after each of level i's i stages
                    x = F.interpolate(x, size=maps[i - 1 - j].shape[-2:], mode="bilinear", align_corners=False)
            merged = x if merged is None else merged + x
        log_depth = self.predictor(merged).float().clamp(max=_MAX_LOG_DEPTH)
        return log_depth.exp(), merged


def canonical_depth_factor(K: Tensor | np.ndarray, f0: float = CANONICAL_FOCAL) -> Tensor:
    """(N, 3, 3) canvas intrinsics -> (N,) factors f0 / f (f = (fx + fy) / 2) that turn metric depth into the
    canonical camera's depth, taken from :func:`pmmd.geometry.to_canonical_focal` (depth of a unit-depth point)."""
    Kn = K.detach().cpu().double().numpy() if isinstance(K, Tensor) else np.asarray(K, np.float64)
    if Kn.ndim != 3 or Kn.shape[1:] != (3, 3):
        raise ValueError(f"K must be (N, 3, 3), got shape {Kn.shape}")
    unit = np.array([[0.0, 0.0, 1.0]])
    out = [to_canonical_focal(unit, k, (1, 1), f0)[0, 2] for k in Kn]
    dev = K.device if isinstance(K, Tensor) else "cpu"
    return torch.tensor(out, dtype=torch.float32, device=dev)


def depth_loss(pred: Tensor, gt_depth_canvas: Tensor, K_canvas: Tensor | np.ndarray, f0: float = CANONICAL_FOCAL,
               unlabelled: Tensor | None = None) -> Tensor:
    """Masked L1 between the predicted canonical depth and the canonical body-surface depth.

    ``pred`` (N, 1, h, w) canonical metres (any resolution, normally 1/4 of the canvas); ``gt_depth_canvas``
    (N, H, W) the loaders' ``depth`` (metres for the canvas K, 0 = background); ``K_canvas`` (N, 3, 3);
    ``unlabelled`` (N, H, W) bool: pixels of bodies that are present but no target (instance
    :data:`pmmd.record.INSTANCE_UNLABELLED`), never supervised whatever depth they hold. The target is
    depth * f0 / f. The loss is taken at canvas resolution: ``pred`` is bilinearly upsampled to (H, W)
    (``align_corners=False``: pixel centres line up) and compared on the labelled body pixels (gt > 0 and finite,
    not unlabelled) only, as one mean over all those pixels of the batch. The rendered GT silhouettes and depths
    are exact per canvas pixel; pooling them to 1/4 would invent labels at every 4 x 4 block a silhouette or an
    occlusion edge crosses (a min-pool shifts edges by up to 3 px and makes thin limbs either vanish or swallow
    their block), while the upsampled prediction is supervised exactly where the labels are. A batch without
    labelled body pixels gives 0 (with a graph); the pixels left out get no gradient, whatever they hold.
    """
    if pred.dim() != 4 or pred.shape[1] != 1 or gt_depth_canvas.dim() != 3 or len(gt_depth_canvas) != len(pred):
        raise ValueError(f"depth_loss: need pred (N, 1, h, w) and gt (N, H, W), got {tuple(pred.shape)} and "
                         f"{tuple(gt_depth_canvas.shape)}")
    gt = gt_depth_canvas.to(device=pred.device, dtype=torch.float32)
    target = gt * canonical_depth_factor(K_canvas, f0).to(pred.device)[:, None, None]
    up = pred.float()
    if tuple(up.shape[-2:]) != tuple(gt.shape[-2:]):
        up = F.interpolate(up, size=gt.shape[-2:], mode="bilinear", align_corners=False)
    body = (gt > 0) & torch.isfinite(gt)
    if unlabelled is not None:
        if unlabelled.shape != gt.shape:
            raise ValueError(f"depth_loss: unlabelled must be {tuple(gt.shape)}, got {tuple(unlabelled.shape)}")
        body &= ~unlabelled.to(device=gt.device, dtype=torch.bool)
    target = torch.where(body, target, torch.zeros_like(target))  # no NaN / inf reaches the graph
    diff = torch.where(body, (up[:, 0] - target).abs(), up.new_zeros(()))
    return diff.sum() / body.sum().clamp(min=1)


def depth_head_loss(depth: Tensor, targets: Sequence[dict], f0: float = CANONICAL_FOCAL) -> Tensor:
    """The depth head's term: :func:`depth_loss` of ``depth`` (B, 1, h, w) over the images whose target has a
    ``depth`` map (with its ``K``; its unlabelled pixels left out, :func:`pmmd.model.losses.unlabelled_pixels`) in
    the canonical camera of focal ``f0`` (the model's ``canonical_focal``); 0 with a graph when none has."""
    have = [i for i, t in enumerate(targets) if "depth" in t]
    if not have:
        return depth.sum() * 0.0
    dev = depth.device
    gt = torch.stack([targets[i]["depth"].to(dev, torch.float32) for i in have])
    K = torch.stack([targets[i]["K"].to(dev, torch.float32) for i in have])
    unlabelled = torch.stack([unlabelled_pixels(targets[i], tuple(gt.shape[-2:]), dev) for i in have])
    return depth_loss(depth[have], gt, K, f0, unlabelled=unlabelled)
