"""Left/right tables for the horizontal flip: SMPL joints and the 2D / 3D keypoint formats pmmd stores (their
joint names live in :mod:`pmmd.body.keypoints`; the SMPL pose's mirror in :mod:`pmmd.body.mirror`)."""

from __future__ import annotations

import numpy as np

from pmmd.body.keypoints import FAMILIES, FORMAT_FAMILY, family_permutation, format_table_entry
from pmmd.body.mirror import SMPL24_PERM, mirror_axis_angle, mirror_smpl_pose

SMPL45_PERM = family_permutation("smpl45")
COCO18_PERM = family_permutation("coco18")
# Keypoint format name -> swap permutation (pairs found by joint name, pmmd.body.keypoints).
KEYPOINT_PERMS: dict[str, np.ndarray] = {name: family_permutation(fam) for name, fam in FORMAT_FAMILY.items()}
__all__ = ["COCO18_PERM", "FAMILIES", "FORMAT_FAMILY", "KEYPOINT_PERMS", "SMPL24_PERM", "SMPL45_PERM",
           "format_table_entry", "keypoint_permutation", "mirror_axis_angle", "mirror_smpl_pose"]


def keypoint_permutation(fmt: str, num_joints: int) -> np.ndarray:
    """Swap permutation of a keypoint format; an empty format (J = 0) needs none. Unknown formats are refused,
    since flipping keypoints without swapping left and right silently corrupts them."""
    return format_table_entry(KEYPOINT_PERMS, fmt, num_joints, "left/right table",
                              "pmmd.body.keypoints.FORMAT_FAMILY")
