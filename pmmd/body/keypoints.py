"""The keypoint formats pmmd stores, each a tuple of joint names (one registry behind the flip tables of
:mod:`pmmd.augment.tables` and the common training layout of :mod:`pmmd.data.joints`).

A shard names its formats (``joints2d_format`` / ``joints3d_format``); :data:`FORMAT_FAMILY` maps each name to a
family and :data:`FAMILY_JOINTS` gives the family's joints in stored order. Left / right partners are found by name
(``left_x`` <-> ``right_x``), so adding a dataset's format is one tuple of names plus its aliases. Joints keep the
dataset's own definition: names say *which dataset's* joint it is where definitions differ (``openpose_`` for
OpenPose's detector joints, ``lsp_`` for the hand-labelled LSP / MPII / COCO body joints SPIN's 24 "GT joints"
share, ``h36m_`` / ``mpi3dhp_`` for the mocap skeleton joints of Human3.6M / MPI-INF-3DHP); face points (nose, eyes, ears) are
the points smplx's landmark vertices were picked for, so every format shares them (docs/joints.md).
"""

from __future__ import annotations

import numpy as np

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
FACE_NAMES = ("nose", "right_eye", "left_eye", "right_ear", "left_ear")  # shared by every format that has them
OPENPOSE_COCO18_NAMES = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow", "left_wrist",
    "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle", "right_eye", "left_eye",
    "right_ear", "left_ear",
)
COCO17_NAMES = (  # the COCO keypoint order (left before right)
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
    "right_ankle",
)
LSP14_NAMES = (  # LSP / HR-LSPET joints.mat order
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle", "right_wrist", "right_elbow",
    "right_shoulder", "left_shoulder", "left_elbow", "left_wrist", "neck", "head_top",
)
MPII16_NAMES = (  # MPII / pose-hg-train order; SPIN counts its upper neck as LSP's neck
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle", "pelvis", "thorax", "neck",
    "head_top", "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
)

MOCAP17_NAMES = (  # SPIN's 17-joint subsets of Human3.6M (32 CDF joints) and MPI-INF-3DHP (28), in SPIN's order
    "pelvis", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle", "spine", "neck",
    "head", "head_top", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist",
)

# family -> (names in stored order, prefix of its own body joints in the common layout; "" = smplx's own joints)
FAMILIES: dict[str, tuple[tuple[str, ...], str]] = {
    "smpl24": (SMPL24_NAMES, ""),
    "smpl45": (SMPL24_NAMES + SMPLX_LANDMARK_NAMES, ""),
    "coco18": (OPENPOSE_COCO18_NAMES, "openpose_"),
    "coco17": (COCO17_NAMES, "lsp_"),
    "lsp14": (LSP14_NAMES, "lsp_"),
    "mpii16": (MPII16_NAMES, "lsp_"),
    # the two mocap skeletons stay apart: 3DHP's joints are its own skeleton's, not Human3.6M's (datasets/*.md)
    "h36m17": (MOCAP17_NAMES, "h36m_"),
    "mpi3dhp17": (MOCAP17_NAMES, "mpi3dhp_"),
}
# Keypoint format name (shard attribute joints2d_format / joints3d_format, lower case) -> its family.
FORMAT_FAMILY: dict[str, str] = {
    "smpl_24": "smpl24", "smpl24": "smpl24", "smpl24_jointpositions": "smpl24",
    "smpl_45": "smpl45", "smpl45": "smpl45", "agora_smpl45": "smpl45",
    "coco_18": "coco18", "coco18": "coco18", "openpose_coco18": "coco18", "openpose_18": "coco18",
    "coco17": "coco17", "coco_17": "coco17", "lsp14": "lsp14", "lsp_14": "lsp14", "mpii16": "mpii16",
    "mpii_16": "mpii16", "h36m17": "h36m17", "h36m17_d2": "h36m17", "h36m17_d3_mono": "h36m17",
    "mpi_inf_3dhp17": "mpi3dhp17",
}


def family_joints(family: str) -> tuple[str, ...]:
    """A family's joint names in stored order."""
    return FAMILIES[family][0]


def common_name(family: str, name: str) -> str:
    """The common-layout name of joint ``name`` of ``family``: face points and smplx's joints as they are, a
    dataset's own body joints with the family's prefix."""
    prefix = FAMILIES[family][1]
    return name if (not prefix or name in FACE_NAMES) else prefix + name


def mirror_name(name: str) -> str:
    """``left_knee`` <-> ``right_knee`` (also inside a prefix: ``lsp_left_hip``); other names stay."""
    for a, b in (("left_", "right_"), ("right_", "left_")):
        if a in name:
            return name.replace(a, b, 1)
    return name


def family_permutation(family: str) -> np.ndarray:
    """Index array that swaps every left / right pair of ``family``: ``flipped = points[perm]``."""
    names = family_joints(family)
    perm = np.array([names.index(mirror_name(n)) for n in names])
    assert np.array_equal(perm[perm], np.arange(len(names))), family  # an involution: every partner present
    return perm


def format_table_entry(table: dict[str, np.ndarray], fmt: str, num_joints: int, what: str, where: str) -> np.ndarray:
    """``table[fmt]`` (one entry per joint of format ``fmt``), refusing unknown formats and wrong joint counts;
    an empty format (J = 0) gives an empty array."""
    if num_joints == 0:
        return np.arange(0)
    entry = table.get(str(fmt).lower())
    if entry is None:
        raise ValueError(f"no {what} for keypoint format {fmt!r}; known: {sorted(table)} (add one to {where})")
    if len(entry) != num_joints:
        raise ValueError(f"keypoint format {fmt!r} has {len(entry)} joints, the record has {num_joints}")
    return entry
