"""Multi-level Center-Padding RoI pooling over FPN levels, its plain torchvision counterpart, and the mask
targets (and their weights outside unlabelled pixels) resampled into the same CP-RoI geometry (docs/model.md,
"Center-Padding RoI-Align")."""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor, nn
from torchvision.ops import roi_align

from pmmd.render.torch_zbuffer import mask_boxes

from .cp_roi_align import cp_roi_align, output_side, square_rois

_EPS = 1e-6  # torchvision's LevelMapper epsilon


def rois_from_boxes(boxes: Sequence[Tensor]) -> Tensor:
    """Per-image (Ki, 4) boxes -> (sum Ki, 5) = (batch index, x1, y1, x2, y2)."""
    if not boxes:
        return torch.zeros(0, 5)
    ref = boxes[0]
    idx = [torch.full((len(b), 1), i, dtype=ref.dtype, device=ref.device) for i, b in enumerate(boxes)]
    return torch.cat([torch.cat(idx), torch.cat([b.to(ref) for b in boxes])], 1)


def valid_boxes_from_masks(valid: Tensor) -> Tensor:
    """(N, H, W) bool image-content masks (the loaders' ``valid``) -> (N, 4) boxes [c_min, r_min, c_max + 1,
    r_max + 1] (pixel-corner convention); an item without content gets (0, 0, 0, 0), i.e. all padding. A
    rotated image's mask is not a rectangle: its box also covers the padded corners."""
    if valid.dim() != 3:
        raise ValueError(f"valid masks must be (N, H, W), got shape {tuple(valid.shape)}")
    return mask_boxes(valid, empty=0.0)


def infer_scale(feature_hw: Sequence[int], image_size: Sequence[int]) -> float:
    """torchvision's rule: 2^round(log2(feature / image)) per axis; both axes must agree."""
    scales = [2.0 ** round(math.log2(float(f) / float(s))) for f, s in zip(feature_hw, image_size)]
    if scales[0] != scales[1]:
        raise ValueError(f"cannot infer a feature scale: map {tuple(feature_hw)} vs canvas {tuple(image_size)} "
                         f"gives {scales[0]} and {scales[1]}")
    return scales[0]


class CPRoIPooler(nn.Module):
    """Multi-level CP-RoI-Align (``plain=False``) or torchvision's ``MultiScaleRoIAlign`` (``plain=True``).

    Each RoI goes to the FPN level floor(canonical_level + log2(side / canonical_scale) + 1e-6), clamped to the
    available levels, where side is the CP square's side max(w, h)(1 + margin) (plain: sqrt of the box area,
    torchvision's LevelMapper). Scales are inferred from the map and canvas sizes as torchvision does. Plain
    mode pools the boxes as given with ``roi_align(aligned=False)`` and ignores ``valid_boxes`` and ``margin``:
    it is the Table-4 "plain RoI-Align" ablation.
    """

    def __init__(self, featmap_names: Sequence[str] = ("0", "1", "2", "3"), output_size=14, sampling_ratio: int = 2,
                 canonical_scale: float = 224, canonical_level: int = 4, margin: float = 0.0, plain: bool = False
                 ) -> None:
        super().__init__()
        if int(sampling_ratio) < 1:
            raise ValueError(f"CPRoIPooler: sampling_ratio must be >= 1, got {sampling_ratio}")
        self.featmap_names = [str(n) for n in featmap_names]
        self.output_size = output_side(output_size)
        self.sampling_ratio = int(sampling_ratio)
        self.canonical_scale, self.canonical_level = float(canonical_scale), int(canonical_level)
        self.margin, self.plain = float(margin), bool(plain)

    def extra_repr(self) -> str:
        return (f"featmap_names={self.featmap_names}, output_size={self.output_size}, "
                f"sampling_ratio={self.sampling_ratio}, margin={self.margin}, plain={self.plain}")

    def _maps(self, features: dict[str, Tensor], image_size) -> tuple[list[Tensor], list[float]]:
        missing = [n for n in self.featmap_names if n not in features]
        if missing:
            raise ValueError(f"CPRoIPooler: no feature map named {missing} (have {sorted(features)})")
        maps = [features[n] for n in self.featmap_names]
        return maps, [infer_scale(m.shape[-2:], image_size) for m in maps]

    def levels(self, boxes: Sequence[Tensor], image_size, features: dict[str, Tensor]) -> Tensor:
        """Index into ``featmap_names`` of every RoI (concatenated over images)."""
        _, scales = self._maps(features, image_size)
        return self._levels(torch.cat(list(boxes)), scales)

    def _levels(self, b: Tensor, scales: list[float]) -> Tensor:
        k_min, k_max = -math.log2(scales[0]), -math.log2(scales[-1])
        if self.plain:
            size = torch.sqrt((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]))
        else:
            sq = square_rois(b, self.margin)
            size = sq[:, 2] - sq[:, 0]
        k = torch.floor(self.canonical_level + torch.log2(size / self.canonical_scale) + _EPS)
        return (k.clamp(min=k_min, max=k_max) - k_min).to(torch.int64)

    def forward(self, features: dict[str, Tensor], boxes: Sequence[Tensor], image_size: tuple[int, int],
                valid_boxes: Tensor | None = None) -> Tensor:
        """``features`` name -> (N, C, h, w); ``boxes`` N tensors (Ki, 4) in canvas pixels; ``image_size`` the
        canvas (H, W); ``valid_boxes`` (N, 4) image-content boxes (None: the whole canvas) ->
        (sum Ki, C, S, S), RoIs in the order of ``boxes``."""
        maps, scales = self._maps(features, image_size)
        n, c = maps[0].shape[:2]
        if len(boxes) != n:
            raise ValueError(f"CPRoIPooler: got boxes for {len(boxes)} images but features for {n}")
        rois = rois_from_boxes([b.to(maps[0].device) for b in boxes])
        s = self.output_size
        out = maps[0].new_zeros((len(rois), c, s, s))
        if len(rois) == 0:
            return out
        if valid_boxes is None:
            H, W = image_size
            valid_boxes = maps[0].new_tensor([[0.0, 0.0, float(W), float(H)]]).expand(n, 4)
        lv = self._levels(rois[:, 1:], scales)
        for i, (fmap, scale) in enumerate(zip(maps, scales)):
            sel = torch.nonzero(lv == i).flatten()
            if len(sel) == 0:
                continue
            if self.plain:
                pooled = roi_align(fmap, rois[sel].to(fmap.dtype), (s, s), spatial_scale=scale,
                                   sampling_ratio=self.sampling_ratio, aligned=False)
            else:
                pooled = cp_roi_align(fmap, rois[sel], s, scale, self.sampling_ratio, valid_boxes, self.margin)
            out = out.index_copy(0, sel, pooled.to(out.dtype))
        return out


def cp_roi_mask_targets(masks: Tensor, boxes: Tensor, output_size, valid_box: Tensor, margin: float = 0.0,
                        sampling_ratio: int = 2, index: Tensor | None = None) -> Tensor:
    """Visible masks (P, H, W) bool of one canvas item and RoI boxes (R, 4) -> (R, S, S) float targets in [0, 1]:
    the mask resampled into exactly the CP-RoI geometry of the pooled features (same square, bins and sample
    positions; bilinear on the canvas pixel grid; samples outside ``valid_box`` ((4,) or (R, 4)) read 0).
    ``index`` (R,) picks the mask of each RoI (default: RoI r uses mask r, R = P); each distinct mask is
    converted once, however many RoIs use it. Use the pooler's ``margin`` and ``sampling_ratio``; the
    targets are fractional at the silhouette."""
    if masks.dim() != 3 or boxes.dim() != 2 or boxes.shape[1] != 4:
        raise ValueError(f"cp_roi_mask_targets: need masks (P, H, W) and boxes (R, 4), got {tuple(masks.shape)} "
                         f"and {tuple(boxes.shape)}")
    r = boxes.shape[0]
    if index is None:
        if r != masks.shape[0]:
            raise ValueError(f"cp_roi_mask_targets: {r} boxes for {masks.shape[0]} masks (pass index=)")
        index = torch.arange(r, device=masks.device)
    index = index.to(device=masks.device, dtype=torch.int64).reshape(-1)
    if len(index) != r or (r and (index.min() < 0 or index.max() >= masks.shape[0])):
        raise ValueError(f"cp_roi_mask_targets: index must hold {r} mask numbers in [0, {masks.shape[0] - 1}]")
    s = output_side(output_size)
    if r == 0:
        return torch.zeros(0, s, s, device=masks.device)
    valid = valid_box.to(device=masks.device, dtype=torch.float32).reshape(-1, 4)
    if len(valid) == 1:
        used, inv = torch.unique(index, return_inverse=True)
        valid = valid.expand(len(used), 4)
    elif len(valid) == r:  # a valid box per RoI: each RoI reads its own copy of its mask
        used, inv = index, torch.arange(r, device=masks.device)
    else:
        raise ValueError(f"cp_roi_mask_targets: valid_box must be (4,) or ({r}, 4), got {tuple(valid_box.shape)}")
    rois = torch.cat([inv.to(torch.float32)[:, None], boxes.to(device=masks.device, dtype=torch.float32)], 1)
    return cp_roi_align(masks[used][:, None].float(), rois, s, 1.0, sampling_ratio, valid, margin)[:, 0]


def cp_roi_labelled_mask_targets(masks: Tensor, unlabelled: Tensor, boxes: Tensor, output_size, valid_box: Tensor,
                                 margin: float = 0.0, sampling_ratio: int = 2, index: Tensor | None = None
                                 ) -> tuple[Tensor, Tensor]:
    """:func:`cp_roi_mask_targets` over the labelled pixels only: visible masks (P, H, W) bool, ``unlabelled``
    (H, W) bool (pixels of a body that is present but no target, instance
    :data:`pmmd.record.INSTANCE_UNLABELLED`), RoI boxes (R, 4) -> (targets (R, S, S), weights (R, S, S)), both in
    [0, 1]. A bin's weight is the share of its resampling that reads labelled pixels (1 - the resampled
    ``unlabelled`` map; 1 where the canvas has none) and its target the mask's mean over those (the resampled
    mask outside ``unlabelled`` divided by the weight; 0 where the weight is 0), so neither depends on the
    masks' values at unlabelled pixels."""
    t = cp_roi_mask_targets(masks & ~unlabelled, boxes, output_size, valid_box, margin, sampling_ratio, index)
    if not bool(unlabelled.any()):
        return t, torch.ones_like(t)
    zero = torch.zeros(len(boxes), dtype=torch.int64, device=masks.device)
    w = (1.0 - cp_roi_mask_targets(unlabelled[None], boxes, output_size, valid_box, margin, sampling_ratio, zero)
         ).clamp(0.0, 1.0)
    return torch.where(w > _EPS, t / w.clamp(min=_EPS), torch.zeros_like(t)).clamp(0.0, 1.0), w
