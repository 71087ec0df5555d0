"""PMMD's person-level losses as pure functions of aligned prediction / GT tensors (one row per RoI), and the
helpers the heads gather their GT rows with (each head's module holds its own targets and terms).

Each loss returns the mean over the RoIs whose supervision flag is set (0 with a graph when none is), so that a
COCO person with 2D joints only contributes to ``j2d`` and ``mask``. Conventions: squared errors are squared
Euclidean norms per point averaged over points (``trans``: the squared norm of the 3-vector, Eq. 3 / 5 of the
paper); ``pose``: CRMH's MSE over the 24 rotation matrices' entries; ``betas``: MSE over the 10 shape entries.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import torch
import torch.nn.functional as F

from pmmd.record import INSTANCE_UNLABELLED


def unlabelled_pixels(target: Mapping[str, Any], size: tuple[int, int], device) -> torch.Tensor:
    """(H, W) bool: the target's pixels of bodies that are present but no target (``instance`` ==
    :data:`pmmd.record.INSTANCE_UNLABELLED`); none where the target has no instance map."""
    if "instance" not in target:
        return torch.zeros(size, dtype=torch.bool, device=device)
    return target["instance"].to(device) == INSTANCE_UNLABELLED


def gather_rows(targets: Sequence[Mapping[str, Any]], person: Sequence[torch.Tensor], device,
                rows: Callable[[int, Mapping[str, Any], torch.Tensor], dict[str, torch.Tensor]]
                ) -> dict[str, torch.Tensor]:
    """GT rows of the sampled RoIs, concatenated over the images: ``rows(i, targets[i], idx)`` gives image i's
    tensors for ``idx`` = ``person[i]`` on ``device`` (the matched person of each of its RoIs, (R_i,) int64)."""
    parts: dict[str, list[torch.Tensor]] = {}
    for i, (t, idx) in enumerate(zip(targets, person)):
        for k, v in rows(i, t, idx.to(device)).items():
            parts.setdefault(k, []).append(v)
    return {k: torch.cat(v) for k, v in parts.items()}


def masked_mean(per_roi: torch.Tensor, flag: torch.Tensor) -> torch.Tensor:
    """Mean of ``per_roi`` (K,) over ``flag`` (K,) bool; exactly 0 (still connected to the graph) when none."""
    w = flag.to(per_roi.dtype)
    per_roi = torch.where(flag, per_roi, torch.zeros_like(per_roi))  # NaN in unsupervised rows must not leak
    return (per_roi * w).sum() / w.sum().clamp_min(1.0)


def labelled(gt: torch.Tensor, flag: torch.Tensor) -> torch.Tensor:
    """``gt`` (K, ...) with the rows outside ``flag`` (K,) bool set to 0. The GT of an unlabelled row may be NaN
    (a person without SMPL or translation); a loss must not compute with it even where :func:`masked_mean` drops the
    row, since the backward of a difference with NaN is NaN times the zero weight, i.e. NaN."""
    return torch.where(flag.reshape(-1, *([1] * (gt.dim() - 1))), gt, torch.zeros((), dtype=gt.dtype, device=gt.device))


def point_sq(a: torch.Tensor, b: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Per row: mean over points (..., N, 3) of the squared distance, over ``valid`` (K, N) points only."""
    d = ((a - b) ** 2).sum(-1)
    if valid is None:
        return d.mean(-1)
    v = valid.to(d.dtype)
    return (torch.where(valid, d, torch.zeros_like(d)) * v).sum(-1) / v.sum(-1).clamp_min(1.0)


def loss_betas(pred: torch.Tensor, gt: torch.Tensor, has_smpl: torch.Tensor) -> torch.Tensor:
    """MSE of the first ``pred.shape[1]`` betas (the predicted body is the neutral adult; a kid's 11th beta,
    the kid-template weight, reaches it only through the vertex losses)."""
    return masked_mean(((pred - labelled(gt[:, :pred.shape[1]], has_smpl)) ** 2).mean(1), has_smpl)


def loss_pose(pred_rotmat: torch.Tensor, gt_rotmat: torch.Tensor, has_smpl: torch.Tensor) -> torch.Tensor:
    return masked_mean(((pred_rotmat - labelled(gt_rotmat, has_smpl)) ** 2).flatten(1).mean(1), has_smpl)


def loss_j3d(pred: torch.Tensor, gt: torch.Tensor, has_joints3d: torch.Tensor,
             roots: tuple[tuple[int, ...], ...] = ((0,),)) -> torch.Tensor:
    """Root-centred 3D joints (K, J, 3); non-finite GT ignored. Per row the root is the mean of the first group of
    ``roots`` (joint indices) whose GT joints are all finite, the same joints on both sides (a dataset without
    SMPL's pelvis is centred on its own pelvis, or the mid-point of its hips); a row with no such group counts
    nothing."""
    fin = torch.isfinite(gt).all(-1)
    have = torch.zeros(len(gt), dtype=torch.bool, device=gt.device)
    cg, cp = torch.zeros_like(gt[:, 0]), torch.zeros_like(pred[:, 0])
    for grp in reversed(roots):  # the first group that fits wins
        g = list(grp)
        ok = fin[:, g].all(1)
        cg = torch.where(ok[:, None], torch.nan_to_num(gt[:, g]).mean(1), cg)
        cp = torch.where(ok[:, None], pred[:, g].mean(1), cp)
        have |= ok
    g = torch.nan_to_num(gt - cg[:, None])
    return masked_mean(point_sq(pred - cp[:, None], g, fin & have[:, None]), has_joints3d)


def loss_j2d(pred_uv: torch.Tensor, gt: torch.Tensor, boxes: torch.Tensor, has_joints2d: torch.Tensor,
             num_joints: int | None = None) -> torch.Tensor:
    """CRMH's box-normalised, confidence-weighted 2D joint MSE: (kp - box centre) / (box w, h) on both sides.

    ``pred_uv`` (K, J, 2) projected with the canvas's perspective camera; ``gt`` (K, J, 3) = (x, y, conf). The
    sum over joints is divided by ``num_joints`` (default J): a fixed count keeps the loss's scale when a layout
    grows slots no dataset of the batch fills."""
    centre = ((boxes[:, :2] + boxes[:, 2:]) / 2)[:, None]
    size = (boxes[:, 2:] - boxes[:, :2]).clamp_min(1.0)[:, None]
    conf = torch.nan_to_num(gt[..., 2]).clamp_min(0.0)
    ok = torch.isfinite(gt[..., :2]).all(-1) & torch.isfinite(pred_uv).all(-1)
    d = ((pred_uv - centre) / size - (torch.nan_to_num(gt[..., :2]) - centre) / size) ** 2
    d = torch.where(ok[..., None], d, torch.zeros_like(d)) * conf[..., None]
    return masked_mean(d.sum((1, 2)) / (2 * (num_joints or d.shape[1])), has_joints2d)


def loss_trans(pred: torch.Tensor, gt: torch.Tensor, has_transl: torch.Tensor) -> torch.Tensor:
    """||t_hat - t_gt||^2 of the canonical pelvis (metres)."""
    return masked_mean(((pred - labelled(gt, has_transl)) ** 2).sum(1), has_transl)


def loss_vert_local(pred: torch.Tensor, gt: torch.Tensor, has_smpl: torch.Tensor) -> torch.Tensor:
    """||M(theta, beta) - M_gt||^2 of pelvis-centred vertices (K, V, 3)."""
    return masked_mean(point_sq(pred, labelled(gt, has_smpl)), has_smpl)


def loss_vert_global(pred: torch.Tensor, pred_t: torch.Tensor, gt: torch.Tensor, gt_t: torch.Tensor,
                     flag: torch.Tensor) -> torch.Tensor:
    """||(M(theta, beta) + t_hat) - G||^2 with G = M_gt + t_gt (pelvis-centred meshes, canonical pelvis)."""
    return masked_mean(point_sq(pred + pred_t[:, None], labelled(gt, flag) + labelled(gt_t, flag)[:, None]), flag)


def loss_mask(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """BCE of the RoI mask logits (K, 1, S, S) against the CP-RoI-resampled visible masks (K, S, S) in [0, 1],
    averaged over the bins with ``weight`` (K, S, S) in [0, 1] (default 1: the plain mean; the share of a bin on
    labelled pixels, :func:`pmmd.model.poolers.cp_roi_labelled_mask_targets`: a bin on unlabelled pixels only
    counts nothing).

    BCE is not 0 at a soft target; its minimum is the target's entropy, which is subtracted so that the
    loss is 0 exactly when the confidence equals the target (same gradient)."""
    if not len(logits):
        return logits.sum() * 0.0
    t = target.to(logits.dtype)
    bce = F.binary_cross_entropy_with_logits(logits[:, 0], t, reduction="none")
    ent = -(torch.xlogy(t, t) + torch.xlogy(1 - t, 1 - t))
    if weight is None:
        return (bce - ent).mean()
    w = weight.to(bce.dtype)
    return ((bce - ent) * w).sum() / w.sum().clamp_min(1e-12)
