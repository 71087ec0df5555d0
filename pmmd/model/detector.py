"""The two-stage person detector frame on torchvision parts: RPN and box head with a 2-class predictor, run on the
canvas as the loaders give it (normalised inside, never resized). Both stages honour the targets' ignore regions
(``ignore_boxes``): an anchor or proposal mostly inside one is never a negative (docs/model.md, "Ignore regions")."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.roi_heads import RoIHeads, fastrcnn_loss
from torchvision.models.detection.rpn import RegionProposalNetwork, RPNHead
from torchvision.ops import MultiScaleRoIAlign, batched_nms, box_area, remove_small_boxes

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class Normalize(nn.Module):
    """uint8 RGB (B, 3, H, W) -> float, ImageNet mean / std (the statistics torchvision's backbones expect)."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) * 255.0, persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1) * 255.0, persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be (B, 3, H, W), got {tuple(images.shape)}")
        return (images.to(self.mean.dtype) - self.mean) / self.std


IGNORE_IOF = 0.5  # default ignore_iof of the RPN and the box head (mmdetection's ignore_iof_thr convention)
IGNORED = -1  # the label torchvision gives matches between its thresholds; BalancedPositiveNegativeSampler skips it


def ignore_regions(target: dict[str, Any]) -> torch.Tensor:
    """A target's ignore regions (G, 4) float32 xyxy canvas pixels: ``ignore_boxes`` without the padding rows of
    :func:`pmmd.data.collate_padded` (``ignore_valid`` False), non-finite rows and rows without area."""
    g = target.get("ignore_boxes")
    if g is None:
        return torch.zeros(0, 4)
    g = g.to(torch.float32).reshape(-1, 4)
    ok = torch.isfinite(g).all(1) & (g[:, 2] > g[:, 0]) & (g[:, 3] > g[:, 1])
    if "ignore_valid" in target:
        ok &= target["ignore_valid"].to(device=g.device, dtype=torch.bool).reshape(-1)
    return g[ok]


def box_iof(boxes: torch.Tensor, regions: torch.Tensor) -> torch.Tensor:
    """Intersection over the foreground: (N, 4) boxes x (G, 4) regions (xyxy) -> (N, G) share of each box's own
    area inside each region, in [0, 1] (0 for a box without area)."""
    lt = torch.maximum(boxes[:, None, :2], regions[None, :, :2])
    rb = torch.minimum(boxes[:, None, 2:], regions[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area = box_area(boxes)[:, None]
    return torch.where(area > 0, inter / area.clamp(min=torch.finfo(inter.dtype).tiny), torch.zeros_like(inter))


def ignore_negatives(labels: torch.Tensor, boxes: torch.Tensor, regions: torch.Tensor, thresh: float
                     ) -> torch.Tensor:
    """``labels`` (N,) of ``boxes`` (N, 4) (1 / class: positive, 0: negative, -1: discarded) with every negative
    whose IoF with some region of ``regions`` (G, 4) is above ``thresh`` set to :data:`IGNORED`, so the sampler
    draws it neither as a positive nor as a negative. Positives stay positives (docs/model.md, "Ignore regions")."""
    if not len(regions) or not len(boxes):
        return labels
    inside = box_iof(boxes.float(), regions.to(boxes.device, torch.float32)).amax(1) > thresh
    return torch.where((labels == 0) & inside, torch.full_like(labels, IGNORED), labels)


def _check_iof(value: Any) -> float:
    v = float(value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"ignore_iof must be in [0, 1] (1: ignore regions off), got {value!r}")
    return v


class PersonRPN(RegionProposalNetwork):
    """torchvision's RPN whose anchors inside a target's ignore regions (IoF > ``ignore_iof``) are never negatives;
    ``targets`` may carry ``ignore_boxes`` (and ``ignore_valid``, see :func:`ignore_regions`)."""

    def __init__(self, *args, ignore_iof: float = IGNORE_IOF, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.ignore_iof = _check_iof(ignore_iof)

    def assign_targets_to_anchors(self, anchors: list[torch.Tensor], targets: list[dict[str, torch.Tensor]]
                                  ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        labels, matched = super().assign_targets_to_anchors(anchors, targets)
        labels = [ignore_negatives(lab, a, ignore_regions(t), self.ignore_iof)
                  for lab, a, t in zip(labels, anchors, targets)]
        return labels, matched


class PersonRoIHeads(RoIHeads):
    """torchvision's box head whose proposals inside a target's ignore regions (IoF > ``ignore_iof``) are never
    sampled as negatives (:meth:`select_training_samples` is torchvision's, with the ignore regions passed to
    :meth:`assign_targets_to_proposals`)."""

    def __init__(self, *args, ignore_iof: float = IGNORE_IOF, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.ignore_iof = _check_iof(ignore_iof)

    def assign_targets_to_proposals(self, proposals, gt_boxes, gt_labels, ignore_boxes=None):
        """torchvision's matching, then :func:`ignore_negatives` with ``ignore_boxes`` (per image (G, 4))."""
        matched, labels = super().assign_targets_to_proposals(proposals, gt_boxes, gt_labels)
        if ignore_boxes is not None:
            labels = [ignore_negatives(lab, p, g, self.ignore_iof)
                      for lab, p, g in zip(labels, proposals, ignore_boxes)]
        return matched, labels

    def select_training_samples(self, proposals, targets):
        """-> (sampled proposals, their matched GT indices, labels, regression targets) per image, as torchvision's
        (GT boxes appended to the proposals, balanced sampling), never drawing a negative inside an ignore region."""
        self.check_targets(targets)
        dtype = proposals[0].dtype
        gt_boxes = [t["boxes"].to(dtype) for t in targets]
        proposals = self.add_gt_proposals(proposals, gt_boxes)
        matched, labels = self.assign_targets_to_proposals(proposals, gt_boxes, [t["labels"] for t in targets],
                                                           [ignore_regions(t) for t in targets])
        sampled = self.subsample(labels)
        proposals = [p[s] for p, s in zip(proposals, sampled)]
        labels = [lab[s] for lab, s in zip(labels, sampled)]
        matched = [m[s] for m, s in zip(matched, sampled)]
        matched_boxes = [(g if g.numel() else g.new_zeros(1, 4))[m] for g, m in zip(gt_boxes, matched)]
        return proposals, matched, labels, self.box_coder.encode(matched_boxes, proposals)


def build_rpn(cfg: dict[str, Any], channels: int) -> PersonRPN:
    sizes = tuple((int(s),) for s in cfg["anchor_sizes"])
    ratios = (tuple(float(r) for r in cfg["aspect_ratios"]),) * len(sizes)
    gen = AnchorGenerator(sizes, ratios)
    return PersonRPN(
        gen, RPNHead(channels, gen.num_anchors_per_location()[0]), float(cfg["fg_iou"]),
        float(cfg["bg_iou"]), int(cfg["batch_size_per_image"]),
        float(cfg["positive_fraction"]),
        dict(training=int(cfg["pre_nms_top_n_train"]), testing=int(cfg["pre_nms_top_n_test"])),
        dict(training=int(cfg["post_nms_top_n_train"]), testing=int(cfg["post_nms_top_n_test"])),
        float(cfg["nms_thresh"]), float(cfg["score_thresh"]),
        ignore_iof=cfg["ignore_iof"])


def build_box_heads(cfg: dict[str, Any], channels: int) -> PersonRoIHeads:
    res = int(cfg["pool_size"])
    rep = int(cfg["representation"])
    return PersonRoIHeads(
        MultiScaleRoIAlign(["0", "1", "2", "3"], res, int(cfg["sampling_ratio"])),
        TwoMLPHead(channels * res * res, rep), FastRCNNPredictor(rep, 2), float(cfg["fg_iou"]),
        float(cfg["bg_iou"]), int(cfg["batch_size_per_image"]),
        float(cfg["positive_fraction"]), None, float(cfg["score_thresh"]),
        float(cfg["nms_thresh"]), int(cfg["detections_per_img"]),
        ignore_iof=cfg["ignore_iof"])


def detection_targets(targets: list[dict[str, Any]], device) -> tuple[list[dict[str, torch.Tensor]],
                                                                        list[torch.Tensor]]:
    """Per image the detector's targets (``boxes`` float32, ``labels`` all 1, ``ignore_boxes``: see
    :func:`ignore_regions`) and the indices into the target's persons of those boxes: a person whose whole-body
    box is not finite or thinner than 1 px is no detection target (and so gets no loss)."""
    det, keep = [], []
    for t in targets:
        bx = t["boxes"].to(device, torch.float32).reshape(-1, 4)
        ok = torch.isfinite(bx).all(1) & (bx[:, 2] - bx[:, 0] >= 1) & (bx[:, 3] - bx[:, 1] >= 1)
        keep.append(torch.nonzero(ok).flatten())
        det.append({"boxes": bx[ok], "labels": torch.ones(int(ok.sum()), dtype=torch.int64, device=device),
                    "ignore_boxes": ignore_regions(t).to(device)})
    return det, keep


def box_losses(heads: RoIHeads, features: dict[str, torch.Tensor], proposals: list[torch.Tensor],
               image_sizes: list[tuple[int, int]], targets: list[dict[str, torch.Tensor]]):
    """torchvision's box-head training step, also returning the positive RoIs and their matched GT indices
    (what the SMPL branch trains on, as Mask R-CNN's mask branch does)."""
    proposals, matched, labels, reg_targets = heads.select_training_samples(proposals, targets)
    feats = heads.box_head(heads.box_roi_pool(features, proposals, image_sizes))
    logits, reg = heads.box_predictor(feats)
    loss_cls, loss_reg = fastrcnn_loss(logits, reg, labels, reg_targets)
    pos = [torch.nonzero(lab > 0).flatten() for lab in labels]
    return loss_cls, loss_reg, [p[i] for p, i in zip(proposals, pos)], [m[i] for m, i in zip(matched, pos)]


@torch.no_grad()
def detect(heads: RoIHeads, features: dict[str, torch.Tensor], proposals: list[torch.Tensor],
           image_sizes: list[tuple[int, int]], clip: bool = False) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Person boxes and scores per image: softmax, score threshold, NMS, top-k, as torchvision's
    ``postprocess_detections`` but by default NOT clipped to the canvas: whole-body boxes of truncated people
    extend beyond it, and the centre-padded RoI must stay centred on the whole body."""
    feats = heads.box_head(heads.box_roi_pool(features, proposals, image_sizes))
    logits, reg = heads.box_predictor(feats)
    counts = [len(p) for p in proposals]
    # (R, classes, 4); spelled out because torchvision's decode of zero proposals loses the class axis
    boxes = heads.box_coder.decode(reg, proposals).reshape(len(reg), reg.shape[1] // 4, 4)[:, 1].split(counts)
    scores = F.softmax(logits, -1)[:, 1].split(counts)
    out = []
    for b, s, size in zip(boxes, scores, image_sizes):
        if clip:
            b = torch.stack([b[:, 0].clamp(0, size[1]), b[:, 1].clamp(0, size[0]), b[:, 2].clamp(0, size[1]),
                             b[:, 3].clamp(0, size[0])], 1)
        keep = torch.nonzero(s > heads.score_thresh).flatten()
        b, s = b[keep], s[keep]
        keep = remove_small_boxes(b, 1e-2)
        b, s = b[keep], s[keep]
        keep = batched_nms(b, s, torch.zeros_like(s, dtype=torch.int64), heads.nms_thresh)[:heads.detections_per_img]
        out.append((b[keep], s[keep]))
    return out
