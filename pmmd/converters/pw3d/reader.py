"""3DPW sequence files: safe loading, key/shape checks, and the camera-frame SMPL math (datasets/3dpw.md).

A sequence pickle (Python 2, ``encoding='latin1'``) holds per-actor lists (``genders``, ``betas``, ``poses``,
``trans``, ``poses2d``, ``jointPositions``, ``campose_valid``) and per-sequence arrays (``cam_poses`` world ->
camera, ``cam_intrinsics``, ``img_frame_ids``). Frame k of the 30 Hz arrays is ``image_{k:05d}.jpg``.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmmd.body.safe_pickle import SEQUENCE, load_file
from pmmd.geometry import rigid_transform_smpl

SPLITS = ("train", "validation", "test")
REQUIRED_KEYS = ("sequence", "genders", "betas", "poses", "trans", "poses2d", "jointPositions", "cam_poses",
                 "campose_valid", "cam_intrinsics")
GENDER_CODES = {"m": "male", "f": "female"}
# 3DPW's cam_intrinsics and OpenPose poses2d put pixel centres at integers; pmmd puts them at c + 0.5.
PIXEL_OFFSET = 0.5

# OpenPose COCO-18 keypoints as (name, indices into smplx's 45 SMPL joints, averaged): 24 SMPL joints, then
# smplx's landmarks 24 nose, 25 reye, 26 leye, 27 rear, 28 lear. OpenPose's neck is the shoulder midpoint.
COCO18 = (
    ("nose", (24,)), ("neck", (16, 17)), ("right_shoulder", (17,)), ("right_elbow", (19,)), ("right_wrist", (21,)),
    ("left_shoulder", (16,)), ("left_elbow", (18,)), ("left_wrist", (20,)), ("right_hip", (2,)),
    ("right_knee", (5,)), ("right_ankle", (8,)), ("left_hip", (1,)), ("left_knee", (4,)), ("left_ankle", (7,)),
    ("right_eye", (25,)), ("left_eye", (26,)), ("right_ear", (27,)), ("left_ear", (28,)),
)
COCO18_CONF_MIN = 0.3  # OpenPose confidence above which a joint counts in the 2D self-check


def coco18_regressor(num_joints: int = 45) -> np.ndarray:
    """(18, num_joints) matrix mapping smplx SMPL joints to OpenPose COCO-18 positions."""
    w = np.zeros((len(COCO18), num_joints))
    for i, (_, idx) in enumerate(COCO18):
        w[i, list(idx)] = 1.0 / len(idx)
    return w


class Pw3dFormatError(ValueError):
    """A sequence file is not in the 3DPW release format; the message names the file and the key."""


def _as_str(value) -> str:
    """``sequence`` / gender values may be str, bytes or a 0-d numpy string array."""
    if isinstance(value, np.ndarray):
        value = value.item() if value.ndim == 0 else value.tolist()
    if isinstance(value, bytes):
        value = value.decode("latin1")
    return str(value)


@dataclass
class Sequence:
    """One 3DPW sequence file, normalised: A actors, N frames."""

    path: str
    name: str
    genders: list[str]  # 'male' / 'female'
    betas: np.ndarray  # (A, 10) float64: betas[:10] of each actor
    betas_len: list[int]  # stored length of each actor's betas
    poses: np.ndarray  # (A, N, 72) world frame
    trans: np.ndarray  # (A, N, 3) world frame
    poses2d: np.ndarray  # (A, N, 18, 3) x, y, confidence as stored (pixel centres at integers)
    joint_positions: np.ndarray  # (A, N, 24, 3) world frame
    cam_poses: np.ndarray  # (N, 4, 4) world -> camera
    campose_valid: np.ndarray  # (A, N) bool
    K: np.ndarray  # (3, 3) as stored

    @property
    def num_actors(self) -> int:
        return len(self.genders)

    @property
    def num_frames(self) -> int:
        return int(self.cam_poses.shape[0])

    def valid(self) -> np.ndarray:
        """(A, N) official-evaluation validity: camera pose aligned and poses2d not all zero (3dpw-eval)."""
        return self.campose_valid & self.has_poses2d()

    def has_poses2d(self) -> np.ndarray:
        return np.abs(self.poses2d).reshape(self.num_actors, self.num_frames, -1).sum(-1) > 0


def _array(data: dict, key: str, path: str, i: int | None, shape: tuple) -> np.ndarray:
    """``data[key]`` (or its actor ``i``) as an array of ``shape`` (None = any length)."""
    a = np.asarray(data[key] if i is None else data[key][i])
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        where = key if i is None else f"{key}[{i}]"
        want = tuple("N" if s is None else s for s in shape)
        raise Pw3dFormatError(f"{path}: {where} has shape {a.shape}, expected {want}")
    return a


def load_sequence(path: str | os.PathLike) -> Sequence:
    """Read and check one ``sequenceFiles/<split>/<name>.pkl``; ``Pw3dFormatError`` names file and key."""
    path = str(path)
    try:
        data = load_file(path, SEQUENCE)
    except pickle.UnpicklingError as e:  # refused global, truncated or garbage: the message names the file
        raise Pw3dFormatError(str(e)) from None
    except OSError as e:
        raise Pw3dFormatError(f"{path}: cannot read the 3DPW sequence file ({e.strerror or e})") from None
    if not isinstance(data, dict):
        raise Pw3dFormatError(f"{path}: holds a {type(data).__name__}, expected the 3DPW dict")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise Pw3dFormatError(f"{path}: 3DPW sequence file lacks key(s) {missing}; keys present: {sorted(data)}")
    genders = [_as_str(g).strip().lower() for g in data["genders"]]
    bad = [g for g in genders if g not in GENDER_CODES]
    if bad:
        raise Pw3dFormatError(f"{path}: genders holds {bad}, expected 'm' or 'f'")
    a = len(genders)
    if a == 0:
        raise Pw3dFormatError(f"{path}: genders is empty (a 3DPW sequence has one or two actors)")
    cam = _array(data, "cam_poses", path, None, (None, 4, 4)).astype(np.float64)
    n = cam.shape[0]
    per = {k: [] for k in ("betas", "poses", "trans", "poses2d", "jointPositions", "campose_valid")}
    for k in per:
        if len(data[k]) != a:
            raise Pw3dFormatError(f"{path}: {k} has {len(data[k])} entries for {a} actors (genders)")
    for i in range(a):
        b = np.asarray(data["betas"][i], np.float64).ravel()
        if b.size < 10:
            raise Pw3dFormatError(f"{path}: betas[{i}] has {b.size} values, expected at least 10")
        per["betas"].append(b)
        per["poses"].append(_array(data, "poses", path, i, (n, 72)))
        per["trans"].append(_array(data, "trans", path, i, (n, 3)))
        per["poses2d"].append(_array(data, "poses2d", path, i, (n, 3, 18)).transpose(0, 2, 1))
        per["jointPositions"].append(_array(data, "jointPositions", path, i, (n, 72)).reshape(n, 24, 3))
        per["campose_valid"].append(_array(data, "campose_valid", path, i, (n,)))

    def stack(k: str) -> np.ndarray:  # a >= 1 (checked above)
        return np.stack(per[k]).astype(np.float64)

    return Sequence(
        path=path, name=_as_str(data["sequence"]), genders=[GENDER_CODES[g] for g in genders],
        betas=np.stack([b[:10] for b in per["betas"]]),
        betas_len=[int(b.size) for b in per["betas"]],
        poses=stack("poses"), trans=stack("trans"), poses2d=stack("poses2d"), joint_positions=stack("jointPositions"),
        cam_poses=cam,
        campose_valid=np.stack(per["campose_valid"]) != 0,
        K=_array(data, "cam_intrinsics", path, None, (3, 3)).astype(np.float64),
    )


def sequence_files(root: str | os.PathLike, split: str) -> list[Path]:
    """``sequenceFiles/<split>/*.pkl`` sorted by name (3DPW's folder is 'validation', not 'val')."""
    if split not in SPLITS:
        raise ValueError(f"3DPW split must be one of {SPLITS}, got {split!r}")
    folder = Path(root) / "sequenceFiles" / split
    if not folder.is_dir():
        raise FileNotFoundError(f"no 3DPW sequence folder {folder} (release layout: sequenceFiles/{split}/*.pkl)")
    return sorted(folder.glob("*.pkl"))


def image_path(name: str, frame: int) -> str:
    """Image of 30 Hz frame ``frame`` relative to the 3DPW root (frame index, not ``img_frame_ids``)."""
    return f"imageFiles/{name}/image_{frame:05d}.jpg"


def pmmd_intrinsics(K: np.ndarray) -> np.ndarray:
    """3DPW ``cam_intrinsics`` in pmmd's pixel-corner convention."""
    K = np.array(K, np.float64)
    K[0, 2] += PIXEL_OFFSET
    K[1, 2] += PIXEL_OFFSET
    return K


def pmmd_joints2d(poses2d: np.ndarray) -> np.ndarray:
    """OpenPose (..., 18, 3) in pmmd's pixel convention; undetected joints (all zero) stay zero."""
    out = np.array(poses2d, np.float64)
    found = np.abs(out).sum(-1) > 0
    out[..., :2] += np.where(found[..., None], PIXEL_OFFSET, 0.0)
    return out


def camera_frame_params(rest_pelvis: np.ndarray, poses: np.ndarray, trans: np.ndarray, cam_poses: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame (global_orient, transl, pelvis) of world-frame ``poses[..., :3]``, ``trans`` under
    ``cam_poses`` (world -> camera), pivoting about ``rest_pelvis`` = J0(betas) of the chosen model."""
    R, t = cam_poses[..., :3, :3], cam_poses[..., :3, 3]
    return rigid_transform_smpl(poses[..., :3], trans, rest_pelvis, R, t)


def world_to_camera(points: np.ndarray, cam_poses: np.ndarray) -> np.ndarray:
    """Points (..., J, 3) -> camera frame with per-frame ``cam_poses`` (..., 4, 4)."""
    R, t = cam_poses[..., :3, :3], cam_poses[..., :3, 3]
    return np.einsum("...ij,...kj->...ki", R, points) + t[..., None, :]
