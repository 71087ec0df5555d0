"""SMPL bodies mirrored through the camera's x = 0 plane (X -> -X): what :class:`pmmd.augment.HorizontalFlip` does
to the bodies, and what the converters pose for the stored ``bbox_body_flipped``."""

from __future__ import annotations

import numpy as np

from .keypoints import family_permutation

SMPL24_PERM = family_permutation("smpl24")  # SMPL joints' left / right swap (pairs found by joint name)


def mirror_axis_angle(aa: np.ndarray) -> np.ndarray:
    """Axis-angle of M R M with M = diag(-1, 1, 1): (x, y, z) -> (x, -y, -z)."""
    return np.asarray(aa) * np.array([1.0, -1.0, -1.0], dtype=np.asarray(aa).dtype)


def mirror_smpl_pose(global_orient: np.ndarray, body_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SMPL pose of the body mirrored through the camera's x = 0 plane: joints swapped, axis-angles mirrored."""
    p = global_orient.shape[0]
    full = np.concatenate([global_orient.reshape(p, 1, 3), body_pose.reshape(p, 23, 3)], 1)[:, SMPL24_PERM]
    full = mirror_axis_angle(full)
    return full[:, 0].astype(global_orient.dtype), full[:, 1:].reshape(p, 69).astype(body_pose.dtype)


def mirror_bodies(global_orient: np.ndarray, body_pose: np.ndarray, transl: np.ndarray, pelvis: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """HorizontalFlip's bodies (float32, as stored): pose mirrored, pelvis mirrored (X' = -X) and
    transl' = pelvis' - J0(betas), J0 = pelvis - transl (the converters pose these for ``bbox_body_flipped``)."""
    go, bp = mirror_smpl_pose(global_orient, body_pose)
    j0 = np.asarray(pelvis).astype(np.float64) - transl
    pel = pelvis * np.array([-1, 1, 1], np.float32)
    return go, bp, (pel - j0).astype(np.float32), pel
