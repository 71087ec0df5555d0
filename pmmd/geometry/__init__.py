"""Exact camera geometry: intrinsics and their updates, SMPL frame changes, projection, boxes."""

from .camera import crop_K, flip_K, intrinsics_from_mm, intrinsics_from_px, pad_K, resize_K, scale_K
from .canonical import CANONICAL_FOCAL, CANVAS_SIZE, canonical_focal_for, canvas_K, fit_to_canvas, from_canonical_focal, to_canonical_focal
from .projection import project, whole_body_box
from .rotation import axis_angle_to_matrix, matrix_to_axis_angle
from .transforms import rigid_transform_smpl, world_to_camera_points

__all__ = [
    "CANONICAL_FOCAL", "CANVAS_SIZE", "axis_angle_to_matrix", "canonical_focal_for", "canvas_K", "crop_K", "fit_to_canvas", "flip_K", "from_canonical_focal", "intrinsics_from_mm",
    "intrinsics_from_px", "matrix_to_axis_angle", "pad_K", "project", "resize_K", "rigid_transform_smpl",
    "scale_K", "to_canonical_focal", "whole_body_box", "world_to_camera_points",
]
