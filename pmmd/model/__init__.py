"""The PMMD model (docs/model.md): one module per component."""

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .config import ModelConfigError, load_model_config
from .cp_roi_align import cp_roi_align
from .depth_head import DepthHead, depth_loss
from .pmmd import LOSS_NAMES, PMMD, build_model, count_parameters
from .poolers import (CPRoIPooler, cp_roi_labelled_mask_targets, cp_roi_mask_targets, rois_from_boxes,
                      valid_boxes_from_masks)
from .translation import decode_translation, encode_translation

__all__ = ["CPRoIPooler", "CheckpointError", "DepthHead", "LOSS_NAMES", "ModelConfigError", "PMMD", "build_model",
           "count_parameters", "cp_roi_align", "cp_roi_labelled_mask_targets", "cp_roi_mask_targets",
           "decode_translation", "depth_loss", "encode_translation", "load_checkpoint", "load_model_config",
           "rois_from_boxes", "save_checkpoint", "valid_boxes_from_masks"]
