"""One joint layout for every dataset: ``COMMON_JOINTS`` (62) with per-joint validity (docs/joints.md).

Slots 0-44 are smplx's 45 SMPL joints (24 kinematic joints, then its 21 vertex landmarks: nose, eyes, ears, feet,
finger tips). OpenPose's nose, eyes and ears are the landmarks smplx picks its vertices for, so they share those
slots; OpenPose's neck, shoulders, elbows, wrists, hips, knees and ankles are placed differently from SMPL's
kinematic joints (OpenPose hips are wider and higher, for instance), so they get slots of their own (45-57) rather
than being mixed into SMPL's. A dataset's format fills the slots it has; every other slot is invalid.
"""

from __future__ import annotations

import numpy as np

from pmmd.augment.tables import FORMAT_FAMILY, format_table_entry

SMPL24_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
SMPLX_LANDMARK_NAMES = (  # smplx.vertex_joint_selector order for SMPL
    "nose", "right_eye", "left_eye", "right_ear", "left_ear", "left_big_toe", "left_small_toe", "left_heel",
    "right_big_toe", "right_small_toe", "right_heel", "left_thumb", "left_index", "left_middle", "left_ring",
    "left_pinky", "right_thumb", "right_index", "right_middle", "right_ring", "right_pinky",
)
OPENPOSE_COCO18_NAMES = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow", "left_wrist",
    "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle", "right_eye", "left_eye",
    "right_ear", "left_ear",
)
COCO17_NAMES = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
    "right_ankle",
)  # COCO's body keypoints are placed like OpenPose's (OpenPose learnt them from COCO), so they share its slots
_OPENPOSE_OWN = tuple(n for n in OPENPOSE_COCO18_NAMES if n not in SMPLX_LANDMARK_NAMES)
MPII16_NAMES = (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle", "pelvis", "thorax", "upper_neck",
    "head_top", "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
)
LSP14_NAMES = (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle", "right_wrist", "right_elbow",
    "right_shoulder", "left_shoulder", "left_elbow", "left_wrist", "upper_neck", "head_top",
)  # LSP's "neck" is MPII's upper neck (SPIN puts both into its one neck slot)
# Annotated joints no model joint or OpenPose joint stands for (MPII / LSP), slots of their own after OpenPose's.
ANNOTATED_OWN = ("annotated_pelvis", "annotated_thorax", "annotated_upper_neck", "annotated_head_top")
COMMON_JOINTS: tuple[str, ...] = (SMPL24_NAMES + SMPLX_LANDMARK_NAMES + tuple(f"openpose_{n}" for n in _OPENPOSE_OWN)
                                  + ANNOTATED_OWN)
NUM_COMMON = len(COMMON_JOINTS)
COMMON_JOINTS_FORMAT = f"pmmd_common{NUM_COMMON}"


def _openpose_slot(name: str) -> int:
    """Slot of a human-annotated joint: smplx's landmark (face), OpenPose's (body), else its own (MPII / LSP)."""
    if f"annotated_{name}" in COMMON_JOINTS:
        return COMMON_JOINTS.index(f"annotated_{name}")
    return COMMON_JOINTS.index(name if name in SMPLX_LANDMARK_NAMES else f"openpose_{name}")


_SLOTS = {"smpl45": np.arange(45), "smpl24": np.arange(24),
          "coco18": np.array([_openpose_slot(n) for n in OPENPOSE_COCO18_NAMES]),
          "coco17": np.array([_openpose_slot(n) for n in COCO17_NAMES]),
          "mpii16": np.array([_openpose_slot(n) for n in MPII16_NAMES]),
          "lsp14": np.array([_openpose_slot(n) for n in LSP14_NAMES])}
# shard attribute joints2d_format / joints3d_format (lower case) -> common slot of each of the format's joints
TO_COMMON: dict[str, np.ndarray] = {name: _SLOTS[fam] for name, fam in FORMAT_FAMILY.items()}


def common_slots(fmt: str, num_joints: int) -> np.ndarray:
    """Common slot of each joint of format ``fmt``; unknown formats are refused (a silent empty layout would
    train on nothing). A format with no joints (J = 0) maps to nothing."""
    return format_table_entry(TO_COMMON, fmt, num_joints, "common-joint mapping",
                              "pmmd.augment.tables.FORMAT_FAMILY and pmmd.data.joints")


def to_common(joints: np.ndarray, fmt: str, *, confidence: bool = False, present: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """(P, J, D) joints of format ``fmt`` -> ((P, 62, D) common layout, (P, 62) bool validity).

    A slot is valid where the format has the joint and its values are finite; with ``confidence`` (2D joints
    stored as x, y, confidence) also where the confidence is > 0; ``present`` (P,) (e.g. ``has_joints2d``) masks
    whole persons. Invalid slots hold 0 (so a 2D slot's confidence is 0)."""
    joints = np.asarray(joints)
    p, j, d = joints.shape
    slots = common_slots(fmt, j)
    ok = np.isfinite(joints).all(-1)
    if confidence:
        ok &= joints[..., -1] > 0
    if present is not None:
        ok &= np.asarray(present, bool)[:, None]
    out = np.zeros((p, NUM_COMMON, d), joints.dtype)
    valid = np.zeros((p, NUM_COMMON), bool)
    out[:, slots] = np.where(ok[..., None], joints, 0)
    valid[:, slots] = ok
    return out, valid


def from_common(common: np.ndarray, fmt: str, num_joints: int) -> np.ndarray:
    """The joints of format ``fmt`` taken back out of the common layout (inverse of :func:`to_common` on valid
    joints)."""
    return np.asarray(common)[:, common_slots(fmt, num_joints)]
