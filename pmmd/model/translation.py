"""Global + local translation heads, the RoI-relative parameterisation of the canonical pelvis, and the head's
targets and loss terms (``trans``, ``vert_global``).

Parameterisation (canonical camera: focal f0, principal point (W/2, H/2) of the canvas; RoI = the centre-padded
square of centre (cx, cy) and side b in canvas pixels). For the pelvis P = (X, Y, Z), projected to
(u, v) = (f0 X / Z + W/2, f0 Y / Z + H/2):

    t = (du, dv, d) = ((u - cx) / b, (v - cy) / b, log(Z b / f0))

du, dv: pelvis pixel offset from the RoI centre in RoI units; d: log of the metric extent the RoI side spans at the
pelvis depth (a standing adult in a whole-body RoI gives d ~ log 1.8 whatever the distance, so the head
regresses a scale-free quantity). Inverse: Z = exp(d) f0 / b, u = cx + b du, X = (u - W/2) Z / f0 (same for Y):
exact for every Z > 0 (tested to 1e-6).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
from torch import nn

from pmmd.geometry import CANONICAL_FOCAL

from . import losses as L

TERMS = ("trans", "vert_global")  # the head's loss terms (weights under the config's ``losses``)


def roi_geometry(boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Centre x, centre y and side of the square RoI of each xyxy box (max side, as centre padding uses)."""
    cx = (boxes[:, 0] + boxes[:, 2]) / 2
    cy = (boxes[:, 1] + boxes[:, 3]) / 2
    side = torch.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]).clamp_min(1e-3)
    return cx, cy, side


def encode_translation(pelvis: torch.Tensor, boxes: torch.Tensor, image_size: tuple[int, int],
                       f0: float = CANONICAL_FOCAL, margin: float = 0.0) -> torch.Tensor:
    """Canonical pelvis (K, 3) -> (du, dv, d) relative to the (K, 4) boxes' square RoIs on an (H, W) canvas."""
    h, w = image_size
    cx, cy, side = roi_geometry(boxes)
    side = side * (1 + margin)
    z = pelvis[:, 2]
    u = f0 * pelvis[:, 0] / z + w / 2
    v = f0 * pelvis[:, 1] / z + h / 2
    return torch.stack([(u - cx) / side, (v - cy) / side, torch.log(z * side / f0)], 1)


def decode_translation(t: torch.Tensor, boxes: torch.Tensor, image_size: tuple[int, int], f0: float = CANONICAL_FOCAL,
                       margin: float = 0.0) -> torch.Tensor:
    """Exact inverse of :func:`encode_translation`: (K, 3) parameters -> canonical pelvis (X, Y, Z) in metres."""
    h, w = image_size
    cx, cy, side = roi_geometry(boxes)
    side = side * (1 + margin)
    z = torch.exp(t[:, 2]) * f0 / side
    u = cx + side * t[:, 0]
    v = cy + side * t[:, 1]
    return torch.stack([(u - w / 2) * z / f0, (v - h / 2) * z / f0, z], 1)


class TranslationHead(nn.Module):
    """t = MLP([global, local, geometry]).

    global: CP-RoI features of the depth head's merged map (depth-guided, (K, Cd, S, S)) -> 2 convs -> pooled;
    local: the SMPL head's local translation features (K, L); geometry: the square RoI's centre and side on the
    canvas, (cx/W - 1/2, cy/H - 1/2, log(side/f0)), which a scale-normalised RoI no longer shows.
    ``use_global`` / ``use_local``: Table 4's "global / local translation feature" ablations.
    """

    def __init__(self, global_channels: int, local_dim: int, *, use_global: bool = True, use_local: bool = True,
                 channels: int = 128, hidden: int = 256, init_depth: float = 0.6) -> None:
        super().__init__()
        self.use_global, self.use_local = bool(use_global), bool(use_local)
        self.conv = nn.Sequential(nn.Conv2d(global_channels, channels, 3, 1, 1), nn.ReLU(inplace=True),
                                  nn.Conv2d(channels, channels, 3, 2, 1), nn.ReLU(inplace=True),
                                  nn.AdaptiveAvgPool2d(1)) if self.use_global else None
        nin = (channels if self.use_global else 0) + (local_dim if self.use_local else 0) + 3
        self.mlp = nn.Sequential(nn.Linear(nin, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden),
                                 nn.ReLU(inplace=True), nn.Linear(hidden, 3))
        nn.init.xavier_uniform_(self.mlp[-1].weight, gain=0.01)
        with torch.no_grad():
            self.mlp[-1].bias.copy_(torch.tensor([0.0, 0.0, init_depth]))

    def forward(self, global_feat: torch.Tensor | None, local_feat: torch.Tensor, boxes: torch.Tensor,
                image_size: tuple[int, int], f0: float = CANONICAL_FOCAL) -> torch.Tensor:
        h, w = image_size
        cx, cy, side = roi_geometry(boxes)
        parts = [torch.stack([cx / w - 0.5, cy / h - 0.5, torch.log(side / f0)], 1)]
        if self.use_local:
            parts.insert(0, local_feat)
        if self.use_global:
            parts.insert(0, self.conv(global_feat).flatten(1))
        return self.mlp(torch.cat(parts, 1))


def project_to_canvas(joints: torch.Tensor, pelvis: torch.Tensor, K: torch.Tensor, size: tuple[int, int],
                      f0: float) -> torch.Tensor:
    """Pelvis-centred joints (R, J, 3) placed at the canonical pelvis (R, 3), then projected with the canvas's
    own camera ``K`` (R, 3, 3) to (R, J, 2) pixels: the canonical pelvis is moved back to the canvas camera
    exactly (same pixel, depth x f / f0, as :func:`pmmd.geometry.from_canonical_focal`), so the 2D joint loss is
    0 at the GT for any focal."""
    h, w = size
    z = pelvis[:, 2].clamp_min(1e-2)
    pix = torch.stack([f0 * pelvis[:, 0] / z + w / 2, f0 * pelvis[:, 1] / z + h / 2, torch.ones_like(z)], -1)
    f = (K[:, 0, 0] + K[:, 1, 1]) / 2
    true_pelvis = torch.linalg.solve(K, pix.unsqueeze(-1)).squeeze(-1) * (z * f / f0)[:, None]
    p = (joints + true_pelvis[:, None]) @ K.transpose(1, 2)
    return p[..., :2] / p[..., 2:3].clamp_min(1e-6)


def translation_targets(targets: Sequence[Mapping[str, Any]], person: Sequence[torch.Tensor], device
                        ) -> dict[str, torch.Tensor]:
    """GT rows of the sampled RoIs' matched persons: ``pelvis`` (R, 3, the target's ``pelvis_canonical``) and
    ``has_transl`` (R,) bool."""
    return L.gather_rows(targets, person, device, lambda i, t, idx: {
        "pelvis": t["pelvis_canonical"].to(device)[idx].float(), "has_transl": t["has_transl"].to(device)[idx].bool()})


def translation_losses(pelvis: torch.Tensor, vertices: torch.Tensor, gt: Mapping[str, torch.Tensor],
                       weights: Mapping[str, float]) -> dict[str, torch.Tensor]:
    """The head's unweighted terms of non-zero weight: ``trans`` (predicted canonical pelvis (R, 3) vs GT) and
    ``vert_global`` (pelvis-centred predicted vertices (R, V, 3) placed at it vs the GT mesh at the GT pelvis).
    ``gt``: :func:`translation_targets`' rows with the SMPL head's ``vertices`` and ``has_smpl``."""
    terms = {"trans": lambda: L.loss_trans(pelvis, gt["pelvis"], gt["has_transl"]),
             "vert_global": lambda: L.loss_vert_global(vertices, pelvis, gt["vertices"], gt["pelvis"],
                                                       gt["has_smpl"] & gt["has_transl"])}
    return {k: term() for k, term in terms.items() if weights[k]}
