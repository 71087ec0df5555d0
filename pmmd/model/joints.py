"""Which body-model joint predicts each slot of the common joint layout (:mod:`pmmd.data.joints`), so that the 2D /
3D joint losses of a mixed-dataset batch read one layout: the targets' ``joints2d_common`` / ``joints3d_common``
and their validity, whatever each dataset's own format is."""

from __future__ import annotations

import numpy as np
import torch

from pmmd.data.joints import COMMON_JOINTS, NUM_COMMON, SMPL24_NAMES

NUM_MODEL_JOINTS = 45  # smplx's SMPL joints: 24 kinematic + 21 vertex landmarks = common slots 0-44
# A dataset's own body joint (openpose_*, lsp_*, h36m_*, mpi3dhp_*) is predicted by SMPL's kinematic joint of the
# same name for the limb joints, the pelvis and the neck. SMPL's hips sit inside the pelvis, a few cm medial of
# OpenPose's and the hand-labelled hips, and its neck joint is lower: an approximation CRMH / SPIN-style SMPL heads
# share without a joint regressor (docs/model.md). The slots stay apart in the data so that a regressor can
# replace it without relabelling. Joints whose definitions differ too much (head, head top, thorax, spine: the
# datasets disagree even among themselves on "head") are not trained.
OWN_PREFIXES = ("openpose_", "lsp_", "h36m_", "mpi3dhp_")
PREDICTED_BY_NAME = tuple(f"{s}_{j}" for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
                          for s in ("left", "right")) + ("pelvis", "neck")


def common_predictor() -> np.ndarray:
    """(NUM_COMMON,) int: the model joint predicting each common slot, -1 where none does (not trained)."""
    out = np.full(NUM_COMMON, -1, np.int64)
    out[:NUM_MODEL_JOINTS] = np.arange(NUM_MODEL_JOINTS)
    for i, name in enumerate(COMMON_JOINTS[NUM_MODEL_JOINTS:], NUM_MODEL_JOINTS):
        base = next((name[len(p):] for p in OWN_PREFIXES if name.startswith(p)), None)
        if base in PREDICTED_BY_NAME:
            out[i] = SMPL24_NAMES.index(base)
    return out


_PRED = common_predictor()
TRAINED_SLOTS = torch.from_numpy(np.flatnonzero(_PRED >= 0))  # common slots the joint losses compare
PREDICTING_JOINTS = torch.from_numpy(_PRED[_PRED >= 0])  # the model joint of each of those slots
# The 3D joint loss's root, first that a person's GT has (positions in TRAINED_SLOTS): SMPL's pelvis, a dataset's
# own pelvis, else the mid-point of its hips. For AGORA / 3DPW it is SMPL's pelvis.
_ROOT_NAMES = (("pelvis",), ("h36m_pelvis",), ("mpi3dhp_pelvis",), ("lsp_pelvis",),
               ("lsp_left_hip", "lsp_right_hip"), ("openpose_left_hip", "openpose_right_hip"))
ROOT_GROUPS = tuple(tuple(TRAINED_SLOTS.tolist().index(COMMON_JOINTS.index(n)) for n in grp) for grp in _ROOT_NAMES)


def predicted_common(joints: torch.Tensor) -> torch.Tensor:
    """(R, 45, D) model joints -> (R, S, D) predictions of the trained common slots (``TRAINED_SLOTS`` order)."""
    return joints[:, PREDICTING_JOINTS.to(joints.device)]


def common_targets(t: dict, dev: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """A target's (P, S, 3) 2D joints (x, y, confidence; 0 where invalid) and (P, S, 3) 3D joints (NaN where
    invalid) at the trained common slots."""
    slots = TRAINED_SLOTS.to(dev)
    j2 = t["joints2d_common"].to(dev).float()[:, slots]
    j2 = j2 * t["joints2d_common_valid"].to(dev)[:, slots, None]
    j3 = t["joints3d_common"].to(dev).float()[:, slots]
    j3 = torch.where(t["joints3d_common_valid"].to(dev)[:, slots, None], j3, torch.full_like(j3, float("nan")))
    return j2, j3
