"""Left/right tables for the horizontal flip: SMPL joints and the 2D / 3D keypoint formats pmmd stores."""

from __future__ import annotations

import numpy as np

# SMPL's 24 joints (smplx order): left/right pairs.
SMPL_PAIRS = ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21), (22, 23))
# smplx's 21 extra SMPL joints (vertex_joint_selector order): nose, reye, leye, rear, lear, LBigToe, LSmallToe,
# LHeel, RBigToe, RSmallToe, RHeel, l{thumb,index,middle,ring,pinky}, r{thumb,index,middle,ring,pinky}.
SMPL45_EXTRA_PAIRS = ((25, 26), (27, 28), (29, 32), (30, 33), (31, 34), (35, 40), (36, 41), (37, 42), (38, 43),
                      (39, 44))
# OpenPose COCO-18: nose, neck, RShoulder, RElbow, RWrist, LShoulder, LElbow, LWrist, RHip, RKnee, RAnkle,
# LHip, LKnee, LAnkle, REye, LEye, REar, LEar.
COCO18_PAIRS = ((2, 5), (3, 6), (4, 7), (8, 11), (9, 12), (10, 13), (14, 15), (16, 17))
# MS-COCO 17: nose, left/right eye, ear, shoulder, elbow, wrist, hip, knee, ankle (left before right).
COCO17_PAIRS = ((1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16))
# MPII 16: r ankle, r knee, r hip, l hip, l knee, l ankle, pelvis, thorax, upper neck, head top, r wrist, r elbow,
# r shoulder, l shoulder, l elbow, l wrist.
MPII16_PAIRS = ((0, 5), (1, 4), (2, 3), (10, 15), (11, 14), (12, 13))
# LSP 14: r ankle, r knee, r hip, l hip, l knee, l ankle, r wrist, r elbow, r shoulder, l shoulder, l elbow, l wrist,
# neck, head top.
LSP14_PAIRS = ((0, 5), (1, 4), (2, 3), (6, 11), (7, 10), (8, 9))


def permutation(n: int, pairs) -> np.ndarray:
    """Index array that swaps every pair: ``flipped = points[perm]``."""
    perm = np.arange(n)
    for a, b in pairs:
        perm[a], perm[b] = b, a
    return perm


SMPL24_PERM = permutation(24, SMPL_PAIRS)
SMPL45_PERM = permutation(45, SMPL_PAIRS + SMPL45_EXTRA_PAIRS)
COCO18_PERM = permutation(18, COCO18_PAIRS)
COCO17_PERM = permutation(17, COCO17_PAIRS)
MPII16_PERM = permutation(16, MPII16_PAIRS)
LSP14_PERM = permutation(14, LSP14_PAIRS)

# Keypoint format name (shard attribute joints2d_format / joints3d_format, lower case) -> its joint family.
FORMAT_FAMILY: dict[str, str] = {
    "smpl_24": "smpl24", "smpl24": "smpl24", "smpl24_jointpositions": "smpl24",
    "smpl_45": "smpl45", "smpl45": "smpl45", "agora_smpl45": "smpl45",
    "coco_18": "coco18", "coco18": "coco18", "openpose_coco18": "coco18", "openpose_18": "coco18",
    "coco17": "coco17", "coco_17": "coco17",
    "mpii16": "mpii16", "mpii_16": "mpii16",
    "lsp14": "lsp14", "lsp_14": "lsp14",
}
# Keypoint format name -> swap permutation.
KEYPOINT_PERMS: dict[str, np.ndarray] = {
    name: {"smpl24": SMPL24_PERM, "smpl45": SMPL45_PERM, "coco18": COCO18_PERM, "coco17": COCO17_PERM,
           "mpii16": MPII16_PERM, "lsp14": LSP14_PERM}[fam]
    for name, fam in FORMAT_FAMILY.items()
}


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


def keypoint_permutation(fmt: str, num_joints: int) -> np.ndarray:
    """Swap permutation of a keypoint format; an empty format (J = 0) needs none. Unknown formats are refused,
    since flipping keypoints without swapping left and right silently corrupts them."""
    return format_table_entry(KEYPOINT_PERMS, fmt, num_joints, "left/right table",
                              "pmmd.augment.tables.KEYPOINT_PERMS")


def mirror_axis_angle(aa: np.ndarray) -> np.ndarray:
    """Axis-angle of M R M with M = diag(-1, 1, 1): (x, y, z) -> (x, -y, -z)."""
    return np.asarray(aa) * np.array([1.0, -1.0, -1.0], dtype=np.asarray(aa).dtype)


def mirror_smpl_pose(global_orient: np.ndarray, body_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SMPL pose of the body mirrored through the camera's x = 0 plane: joints swapped, axis-angles mirrored."""
    p = global_orient.shape[0]
    full = np.concatenate([global_orient.reshape(p, 1, 3), body_pose.reshape(p, 23, 3)], 1)[:, SMPL24_PERM]
    full = mirror_axis_angle(full)
    return full[:, 0].astype(global_orient.dtype), full[:, 1:].reshape(p, 69).astype(body_pose.dtype)
