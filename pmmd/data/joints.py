"""One joint layout for every dataset: ``COMMON_JOINTS`` with per-joint validity (docs/joints.md).

Slots 0-44 are smplx's 45 SMPL joints (24 kinematic joints, then its 21 vertex landmarks: nose, eyes, ears, feet,
finger tips). Every format's nose, eyes and ears are the points smplx picks its landmark vertices for, so they share
those slots. A dataset's own body joints are defined differently from SMPL's kinematic joints (OpenPose's and the
hand-labelled hips are wider and higher, for instance), so they get slots of their own, named by
:func:`pmmd.body.keypoints.common_name` (``openpose_*``, ``lsp_*``) rather than being mixed into SMPL's. A
dataset's format fills the slots it has; every other slot is invalid.
"""

from __future__ import annotations

import numpy as np

from pmmd.body.keypoints import (FAMILIES, FORMAT_FAMILY, OPENPOSE_COCO18_NAMES, SMPL24_NAMES,  # noqa: F401
                                 SMPLX_LANDMARK_NAMES, common_name, family_joints, format_table_entry)

_OWN: list[str] = []  # the datasets' own joints, in family order, each once
for _fam in FAMILIES:
    for _n in family_joints(_fam):
        _c = common_name(_fam, _n)
        if _c not in SMPL24_NAMES + SMPLX_LANDMARK_NAMES and _c not in _OWN:
            _OWN.append(_c)
COMMON_JOINTS: tuple[str, ...] = SMPL24_NAMES + SMPLX_LANDMARK_NAMES + tuple(_OWN)
NUM_COMMON = len(COMMON_JOINTS)
COMMON_JOINTS_FORMAT = f"pmmd_common{NUM_COMMON}"

_SLOTS = {fam: np.array([COMMON_JOINTS.index(common_name(fam, n)) for n in family_joints(fam)]) for fam in FAMILIES}
# shard attribute joints2d_format / joints3d_format (lower case) -> common slot of each of the format's joints
TO_COMMON: dict[str, np.ndarray] = {name: _SLOTS[fam] for name, fam in FORMAT_FAMILY.items()}


def common_slots(fmt: str, num_joints: int) -> np.ndarray:
    """Common slot of each joint of format ``fmt``; unknown formats are refused (a silent empty layout would
    train on nothing). A format with no joints (J = 0) maps to nothing."""
    return format_table_entry(TO_COMMON, fmt, num_joints, "common-joint mapping", "pmmd.body.keypoints")


def to_common(joints: np.ndarray, fmt: str, *, confidence: bool = False, present: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """(P, J, D) joints of format ``fmt`` -> ((P, NUM_COMMON, D) common layout, (P, NUM_COMMON) bool validity).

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
