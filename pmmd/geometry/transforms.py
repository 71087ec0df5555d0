"""Rigid frame changes of SMPL parameters, pelvis-aware (smplx rotates the root about the pelvis: vchoutas/smplx
``smplx/body_models.py``; the same rule in open-mmlab/mmhuman3d ``transform_to_camera_frame``).

SMPL rotates the body about its rest pelvis J0(betas) and then adds ``transl``, so for X' = R X + t:
global_orient' = R R(global_orient), transl' = R (J0 + transl) + t - J0, and the pelvis moves as a
point: pelvis' = R (J0 + transl) + t. Using transl' = R transl + t is wrong by (R - I) J0.
"""

from __future__ import annotations

import numpy as np

from .rotation import axis_angle_to_matrix, matrix_to_axis_angle


def rigid_transform_smpl(global_orient: np.ndarray, transl: np.ndarray, rest_pelvis: np.ndarray,
                         R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SMPL root parameters after the rigid map X' = R X + t.

    Shapes: ``global_orient``, ``transl``, ``rest_pelvis`` (..., 3); ``R`` (3, 3) or (..., 3, 3); ``t`` (3,)
    or (..., 3). Returns (global_orient', transl', pelvis').
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    j0 = np.asarray(rest_pelvis, float)
    pelvis = np.einsum("...ij,...j->...i", R, j0 + np.asarray(transl, float)) + t
    go = matrix_to_axis_angle(R @ axis_angle_to_matrix(global_orient))
    return go, pelvis - j0, pelvis


def world_to_camera_points(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """X_c = R X_w + t for points (..., 3)."""
    return np.asarray(points, float) @ np.asarray(R, float).T + np.asarray(t, float)
