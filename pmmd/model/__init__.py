"""The PMMD model (docs/model.md): one module per component.

Names are imported on first use (PEP 562, :mod:`pmmd.lazy`), so reading a model config
(``pmmd.model.config``, which pmmd-train's recipe checks use) does not import torch."""

from __future__ import annotations

from pmmd.lazy import lazy_namespace

_WHERE = {
    "CheckpointError": "checkpoint", "load_checkpoint": "checkpoint", "save_checkpoint": "checkpoint",
    "ModelConfigError": "config", "load_model_config": "config", "cp_roi_align": "cp_roi_align",
    "DepthHead": "depth_head", "depth_loss": "depth_head", "LOSS_NAMES": "pmmd", "PMMD": "pmmd",
    "build_model": "pmmd", "count_parameters": "pmmd", "CPRoIPooler": "poolers",
    "cp_roi_labelled_mask_targets": "poolers", "cp_roi_mask_targets": "poolers", "rois_from_boxes": "poolers",
    "valid_boxes_from_masks": "poolers", "decode_translation": "translation", "encode_translation": "translation",
}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_namespace(__name__, _WHERE)
