"""Left/right tables for the horizontal flip: SMPL joints and the 2D / 3D keypoint formats pmmd stores (their
joint names live in :mod:`pmmd.body.keypoints`)."""

from __future__ import annotations

import numpy as np

from pmmd.body.keypoints import FAMILIES, FORMAT_FAMILY, family_permutation, format_table_entry

SMPL24_PERM = family_permutation("smpl24")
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


def mirror_axis_angle(aa: np.ndarray) -> np.ndarray:
    """Axis-angle of M R M with M = diag(-1, 1, 1): (x, y, z) -> (x, -y, -z)."""
    return np.asarray(aa) * np.array([1.0, -1.0, -1.0], dtype=np.asarray(aa).dtype)


def mirror_smpl_pose(global_orient: np.ndarray, body_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SMPL pose of the body mirrored through the camera's x = 0 plane: joints swapped, axis-angles mirrored."""
    p = global_orient.shape[0]
    full = np.concatenate([global_orient.reshape(p, 1, 3), body_pose.reshape(p, 23, 3)], 1)[:, SMPL24_PERM]
    full = mirror_axis_angle(full)
    return full[:, 0].astype(global_orient.dtype), full[:, 1:].reshape(p, 69).astype(body_pose.dtype)
