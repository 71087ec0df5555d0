"""Dense-attention local SMPL head: RoI mask branch whose confidence map is concatenated onto the RoI features,
then CRMH's regressor (4 convs, pooling, 3 iterations of error feedback) for 6D pose, betas and local
translation features; the RoIs it trains on, its targets and its loss terms (``betas``, ``pose``, ``j3d``,
``j2d``, ``mask``, ``vert_local``)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
from torch import nn

from . import losses as L
from .bodies import ModelBodies
from .joints import NUM_MODEL_JOINTS, ROOT_GROUPS, common_targets, predicted_common
from .poolers import CPRoIPooler, cp_roi_labelled_mask_targets
from .rotation import rot6d_to_matrix
from .translation import project_to_canvas

NUM_JOINTS = 24
TERMS = ("betas", "pose", "j3d", "j2d", "mask", "vert_local")  # the head's loss terms (weights under ``losses``)


def conv_bn_relu(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class MaskBranch(nn.Module):
    """``num_convs`` 3x3 convs + ReLU, then a 1x1 conv to one logit per RoI bin (the instance-mask confidence)."""

    def __init__(self, in_channels: int, channels: int = 256, num_convs: int = 2) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for i in range(num_convs):
            layers += [nn.Conv2d(in_channels if i == 0 else channels, channels, 3, 1, 1), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.logits = nn.Conv2d(channels if num_convs else in_channels, 1, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.logits.weight, std=0.001)  # detectron2's mask predictor init: start near 0.5

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits(self.convs(x))


def initial_pose6d() -> torch.Tensor:
    """Rest pose with the root rotated by pi about x (SMPL's y-up body upright in the y-down camera), 6D (144,).

    CRMH starts from SPIN's mean SMPL parameters (a licensed-data file pmmd does not ship) with the same root."""
    R = torch.eye(3).repeat(NUM_JOINTS, 1, 1)
    R[0] = torch.tensor([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    return torch.cat([R[:, :, 0], R[:, :, 1]], -1).reshape(-1)


class SMPLHead(nn.Module):
    """RoI features (K, C, S, S) -> pose (K, 24, 3, 3), betas (K, 10), local translation features (K, L), mask
    logits (K, 1, S, S). ``dense_attention=False`` (Table 4 ablation) regresses from the RoI features alone."""

    def __init__(self, in_channels: int, *, dense_attention: bool = True, mask_channels: int = 256,
                 mask_convs: int = 2, conv_channels: int = 256, hidden: int = 1024, iterations: int = 3,
                 local_dim: int = 3, dropout: float = 0.5, num_betas: int = 10) -> None:
        super().__init__()
        self.dense_attention = bool(dense_attention)
        self.iterations = int(iterations)
        self.num_betas, self.local_dim = int(num_betas), int(local_dim)
        self.mask = MaskBranch(in_channels, mask_channels, mask_convs)
        cin = in_channels + (1 if self.dense_attention else 0)
        self.convs = nn.Sequential(conv_bn_relu(cin, conv_channels), conv_bn_relu(conv_channels, conv_channels),
                                   conv_bn_relu(conv_channels, conv_channels),
                                   conv_bn_relu(conv_channels, conv_channels, stride=2))
        self.pool = nn.AdaptiveAvgPool2d(1)
        nstate = NUM_JOINTS * 6 + self.num_betas + self.local_dim
        self.fc1 = nn.Linear(conv_channels + nstate, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.drop = nn.Dropout(dropout)
        self.dec = nn.Linear(hidden, nstate)
        nn.init.xavier_uniform_(self.dec.weight, gain=0.01)
        nn.init.zeros_(self.dec.bias)
        init = torch.cat([initial_pose6d(), torch.zeros(self.num_betas + self.local_dim)])
        self.register_buffer("init_state", init)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        mask_logits = self.mask(x)
        if self.dense_attention:
            x = torch.cat([x, torch.sigmoid(mask_logits)], 1)
        feat = self.pool(self.convs(x)).flatten(1)
        state = self.init_state.expand(len(feat), -1)
        for _ in range(self.iterations):
            h = self.drop(torch.relu(self.fc1(torch.cat([feat, state], 1))))
            h = self.drop(torch.relu(self.fc2(h)))
            state = state + self.dec(h)
        p6 = state[:, :NUM_JOINTS * 6].reshape(-1, NUM_JOINTS, 6)
        betas = state[:, NUM_JOINTS * 6:NUM_JOINTS * 6 + self.num_betas]
        local = state[:, NUM_JOINTS * 6 + self.num_betas:]
        return {"pose6d": p6, "rotmat": rot6d_to_matrix(p6), "betas": betas, "local_feat": local,
                "mask_logits": mask_logits}



def sample_rois(rois: list[torch.Tensor], person: list[torch.Tensor], rois_per_image: int
                ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """At most ``rois_per_image`` (<= 0: all) of each image's positive RoIs (R_i, 4) and their matched persons
    (R_i,), a random subset (torch's generator), for the SMPL branch."""
    if rois_per_image <= 0:
        return rois, person
    out_b, out_p = [], []
    for b, p in zip(rois, person):
        if len(b) > rois_per_image:
            sel = torch.randperm(len(b), device=b.device)[:rois_per_image]
            b, p = b[sel], p[sel]
        out_b.append(b)
        out_p.append(p)
    return out_b, out_p


def predicted_bodies(bodies: ModelBodies, rotmat: torch.Tensor, betas: torch.Tensor) -> dict[str, torch.Tensor]:
    """The predicted neutral bodies (rotations (R, 24, 3, 3), betas (R, 10)), pelvis-centred: ``vertices``
    (R, 6890, 3) and ``joints`` (R, J, 3) in the trained common slots (:func:`pmmd.model.joints.predicted_common`)."""
    body = bodies.predicted(rotmat, betas)
    root = body["joints"][:, :1]
    return {"vertices": body["vertices"] - root, "joints": predicted_common(body["joints"] - root)}


def smpl_targets(targets: Sequence[Mapping[str, Any]], person: Sequence[torch.Tensor], bodies: ModelBodies,
                 device) -> dict[str, torch.Tensor]:
    """GT rows of the sampled RoIs' matched persons: ``rotmat`` (R, 24, 3, 3) and pelvis-centred ``vertices``
    (R, V, 3) of the record's gendered body (:meth:`ModelBodies.ground_truth`), ``betas`` (R, 11), ``boxes``
    (R, 4), the canvas ``K`` (R, 3, 3), common-layout ``joints2d`` / ``joints3d``
    (:func:`pmmd.model.joints.common_targets`) and the flags ``has_smpl``, ``has_joints2d``, ``has_joints3d``."""
    def rows(i, t, idx):
        body = bodies.ground_truth(t, device)
        j2, j3 = common_targets(t, device)
        f = lambda k: t[k].to(device)[idx]  # noqa: E731
        return {"rotmat": body["rotmat"][idx], "vertices": body["vertices"][idx], "betas": f("betas").float(),
                "boxes": f("boxes").float(), "K": t["K"].to(device).float().expand(len(idx), 3, 3),
                "joints2d": j2[idx], "joints3d": j3[idx], "has_smpl": f("has_smpl").bool(),
                "has_joints2d": f("has_joints2d").bool(), "has_joints3d": f("has_joints3d").bool()}

    return L.gather_rows(targets, person, device, rows)


def mask_targets(targets: Sequence[Mapping[str, Any]], person: Sequence[torch.Tensor], rois: Sequence[torch.Tensor],
                 valid: torch.Tensor, pooler: CPRoIPooler, device) -> dict[str, torch.Tensor]:
    """Mask-branch GT of the sampled RoIs (R_i, 4) per image: each matched person's visible mask resampled into
    the RoI's CP-RoI geometry of ``pooler`` over the labelled pixels (``valid`` (B, 4) content boxes;
    :func:`pmmd.model.poolers.cp_roi_labelled_mask_targets`): ``mask`` and ``mask_weight`` (R, S, S), and
    ``has_mask`` (R,) False for the RoIs of a target without ``masks``."""
    s = pooler.output_size

    def rows(i, t, idx):
        if "masks" not in t:
            return {"mask": torch.zeros(len(idx), s, s, device=device),
                    "mask_weight": torch.ones(len(idx), s, s, device=device),
                    "has_mask": torch.zeros(len(idx), dtype=torch.bool, device=device)}
        masks = t["masks"].to(device)
        mask, weight = cp_roi_labelled_mask_targets(
            masks, L.unlabelled_pixels(t, tuple(masks.shape[-2:]), device), rois[i], s, valid[i], pooler.margin,
            pooler.sampling_ratio, index=idx)
        return {"mask": mask, "mask_weight": weight, "has_mask": torch.ones(len(idx), dtype=torch.bool, device=device)}

    return L.gather_rows(targets, person, device, rows)


def smpl_losses(pred: Mapping[str, torch.Tensor], body: Mapping[str, torch.Tensor], gt: Mapping[str, torch.Tensor],
                size: tuple[int, int], f0: float, weights: Mapping[str, float]) -> dict[str, torch.Tensor]:
    """The head's unweighted terms of non-zero weight (:data:`TERMS`). ``pred``: the head's ``betas``, ``rotmat``
    and ``mask_logits`` with the translation head's canonical ``pelvis``; ``body``: :func:`predicted_bodies`;
    ``gt``: :func:`smpl_targets` and :func:`mask_targets` rows; ``size`` (H, W) and ``f0``: the canvas and the
    canonical focal (the 2D joints are projected with each canvas's own K, :func:`project_to_canvas`)."""
    m = gt["has_mask"]
    terms = {"betas": lambda: L.loss_betas(pred["betas"], gt["betas"], gt["has_smpl"]),
             "pose": lambda: L.loss_pose(pred["rotmat"], gt["rotmat"], gt["has_smpl"]),
             "j3d": lambda: L.loss_j3d(body["joints"], gt["joints3d"], gt["has_joints3d"], ROOT_GROUPS),
             "j2d": lambda: L.loss_j2d(project_to_canvas(body["joints"], pred["pelvis"], gt["K"], size, f0),
                                       gt["joints2d"], gt["boxes"], gt["has_joints2d"], NUM_MODEL_JOINTS),
             "mask": lambda: L.loss_mask(pred["mask_logits"][m], gt["mask"][m], gt["mask_weight"][m]),
             "vert_local": lambda: L.loss_vert_local(body["vertices"], gt["vertices"], gt["has_smpl"])}
    return {k: term() for k, term in terms.items() if weights[k]}
