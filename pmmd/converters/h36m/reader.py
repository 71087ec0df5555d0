"""Human3.6M release files: ``metadata.xml`` cameras and sequence names, pose CDFs, NeuralAnnot / MoSh fits
(datasets/h36m.md, which names the public readers each fact was checked against).

Layout: ``S<k>/Videos/<sequence>.<camera>.mp4``, ``S<k>/MyPoseFeatures/D3_Positions_mono/<sequence>.<camera>.cdf``
(32 joints x 3, millimetres, camera frame), ``S<k>/MyPoseFeatures/D2_Positions/<sequence>.<camera>.cdf`` (32 x 2,
pixels), ``metadata.xml`` at the root. ``<sequence>`` is the action with an optional take number ("Directions 1");
``_ALL`` sequences are skipped.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmmd.body.keypoints import MOCAP17_NAMES
from pmmd.geometry.rotation import rot_x, rot_y, rot_z

CAMERAS = ("54138969", "55011271", "58860488", "60457274")  # metadata dbcameras/index2id order, index 0..3
SUBJECTS = {"train": ("S1", "S5", "S6", "S7", "S8"), "val": ("S9", "S11"), "test": ("S9", "S11")}
SPLITS = tuple(SUBJECTS)
PROTOCOL_CAMERAS = {1: CAMERAS, 2: ("60457274",)}  # P1 all four cameras, P2 the frontal 60457274 (SPIN's h36m.py)
NUM_SUBJECTS = 11  # w0 holds extrinsics for S1..S11 (S2, S3, S4 unreleased)
SKIPPED_SEQUENCE = "_ALL"
# (H, W) of the release's videos, which metadata.xml's intrinsics and D2_Positions are in pixels of (the release
# states no size; mmhuman3d's h36m converter, ROMP's camera_parameters.py): 1000 x 1000, or 1002 high for two cameras.
RELEASE_SIZES = {"54138969": (1002, 1000), "55011271": (1000, 1000), "58860488": (1000, 1000),
                 "60457274": (1002, 1000)}
# Pixel convention of D2_Positions / the metadata principal point: not stated by the release; pmmd adds nothing
# (UNVERIFIED, at most half a pixel; datasets/h36m.md).
PIXEL_OFFSET = 0.0

# The 17 of the 32 CDF joints used by SPIN / mmhuman3d, in their order (the first is the root) (nkolot/SPIN
# datasets/preprocess/h36m_train.py).
H36M17_FROM_32 = (11, 6, 7, 8, 1, 2, 3, 12, 24, 14, 15, 17, 18, 19, 25, 26, 27)
H36M17_NAMES = MOCAP17_NAMES  # pmmd.body.keypoints (family h36m17)
# Joint-set mapping of the 3D / 2D self-checks without a joint regressor: each H36M-17 joint's nearest smplx SMPL
# joint (0-23 SMPL, 24 = smplx's nose landmark). An approximation: mocap joints are not SMPL joints (hips and
# head differ by centimetres on real data), hence the thresholds' size; --joint-regressor makes it exact.
SMPL_FOR_H36M17 = (0, 1, 4, 7, 2, 5, 8, 6, 12, 24, 15, 16, 18, 20, 17, 19, 21)
PELVIS = 0  # index of the root in H36M-17


class H36mFormatError(ValueError):
    """A release file that is not in the Human3.6M format; the message names the file and what is wrong."""


# ------------------------------------------------------------------------------------------------ metadata.xml
@dataclass(frozen=True)
class Camera:
    """One camera of one subject as metadata.xml stores it: X_cam = R (X_world - C), millimetres."""

    R: np.ndarray  # (3, 3) world -> camera
    C: np.ndarray  # (3,) camera centre in world coordinates, mm
    f: np.ndarray  # (2,) px
    c: np.ndarray  # (2,) px
    k: np.ndarray  # (3,) radial
    p: np.ndarray  # (2,) tangential, in the release's order

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.f[0], 0.0, self.c[0] + PIXEL_OFFSET], [0.0, self.f[1], self.c[1] + PIXEL_OFFSET],
                         [0.0, 0.0, 1.0]])

    @property
    def t(self) -> np.ndarray:
        """Translation (metres) of X_cam = R X_world + t: t = -R C."""
        return -self.R @ self.C / 1000.0


def rotation_from_angles(a: np.ndarray) -> np.ndarray:
    """World -> camera rotation of metadata's three angles (radians): R = Rx(a0) Ry(a1) Rz(a2)."""
    d = np.rad2deg(np.asarray(a, float))
    return rot_x(d[0]) @ rot_y(d[1]) @ rot_z(d[2])


@dataclass
class Metadata:
    """metadata.xml: subjects, (action id, subaction id) -> sequence name per subject, camera ids, w0."""

    path: str
    subjects: list[str]
    sequences: dict[str, dict[tuple[int, int], str]]  # subject -> (action, subaction) -> sequence name
    action_names: list[str]
    camera_ids: list[str]
    w0: np.ndarray  # (300,)

    def camera(self, subject: str, camera_id: str) -> Camera:
        """The camera ``camera_id`` of ``subject`` ('S1'); extrinsics are per subject, intrinsics per camera."""
        s, c = int(subject[1:]), self.camera_ids.index(camera_id)
        ext = self.w0[6 * (c * NUM_SUBJECTS + s - 1):][:6]
        intr = self.w0[6 * 4 * NUM_SUBJECTS + 9 * c:][:9]
        return Camera(R=rotation_from_angles(ext[:3]), C=ext[3:6].copy(), f=intr[0:2].copy(), c=intr[2:4].copy(),
                      k=intr[4:7].copy(), p=intr[7:9].copy())

    def action_subaction(self, subject: str, sequence: str) -> tuple[int, int] | None:
        """(action id, subaction id) of a release sequence name, as NeuralAnnot's JSON keys use them."""
        for key, name in self.sequences.get(subject, {}).items():
            if name == sequence:
                return key
        return None


def read_metadata(path: str | os.PathLike) -> Metadata:
    """Parse metadata.xml; ``H36mFormatError`` (one line, naming the file) if it is not the release's."""
    path = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise H36mFormatError(f"{path}: not found (the release has metadata.xml at its root)") from None
    except (ET.ParseError, OSError) as e:
        raise H36mFormatError(f"{path}: not readable XML ({e})") from None
    try:
        rows = [[(td.text or "").strip() for td in tr] for tr in root.find("mapping")]
        subjects = rows[0][2:]
        sequences: dict[str, dict[tuple[int, int], str]] = {s: {} for s in subjects}
        for row in rows[1:]:
            if len(row) != 2 + len(subjects):
                raise ValueError(f"mapping row {row[:2]} has {len(row) - 2} names for {len(subjects)} subjects")
            for s, name in zip(subjects, row[2:]):
                sequences[s][(int(row[0]), int(row[1]))] = name
        names = [(e.text or "").strip() for e in root.find("actionnames")]
        cams = [(e.text or "").strip() for e in root.find("dbcameras/index2id")]
        text = (root.find("w0").text or "").strip()
        if not (text.startswith("[") and text.endswith("]")):
            raise ValueError("w0 is not a bracketed list of numbers")
        w0 = np.array([float(v) for v in text[1:-1].split()])
    except (TypeError, AttributeError, ValueError, IndexError) as e:
        what = str(e) if isinstance(e, ValueError) else "lacks mapping / actionnames / dbcameras/index2id / w0"
        raise H36mFormatError(f"{path}: not Human3.6M metadata ({what})") from None
    if w0.size < 6 * 4 * NUM_SUBJECTS + 9 * 4 or not np.isfinite(w0).all():
        raise H36mFormatError(f"{path}: w0 holds {w0.size} numbers, expected 300 finite ones")
    if sorted(cams) != sorted(CAMERAS):
        raise H36mFormatError(f"{path}: dbcameras/index2id is {cams}, expected the four cameras {list(CAMERAS)}")
    return Metadata(path, subjects, sequences, names, cams, w0)


def calibration_scale(size: tuple[int, int], calibrated: tuple[int, int]) -> tuple[float, float] | None:
    """(sx, sy) from the calibration's pixels (frames of ``calibrated`` (H0, W0)) to a decoded frame of ``size``
    (H, W), or None where no scale is provably right.

    A frame whose sides are one common factor of the calibrated ones, each within the pixel an encoder rounds it by
    (to an even number for most codecs), i.e. ``|H W0 - W H0| <= H0 + W0``, is taken as the calibrated frame resized
    whole (a uniformly re-encoded video: ffmpeg's ``scale`` filter), for which u' = u W / W0, v' = v H / H0 hold
    exactly; had the encoder cropped or padded that pixel instead, a label is off by at most one pixel at the far
    border. Any other size changes the aspect ratio: a crop, a pad and a stretch cannot be told apart, so None."""
    h, w = (int(v) for v in size)
    h0, w0 = (int(v) for v in calibrated)
    if min(h, w, h0, w0) <= 0 or abs(h * w0 - w * h0) > h0 + w0:
        return None
    return w / w0, h / h0


# ------------------------------------------------------------------------------------------------- projection
def project_distorted(points: np.ndarray, cam: Camera) -> np.ndarray:
    """Pixels (..., 2) of camera-frame points (..., 3) (any unit) with the release's distortion model, as in the
    projection of una-dinosauria/3d-pose-baseline (src/cameras.py), which H36M's D2_Positions are said to follow
    (UNVERIFIED; the converter's ``d2_residual_px`` figure measures it per sequence): radial 1 + k1 r^2 + k2 r^4 +
    k3 r^6, tangential ``p`` in the release's order, which is not OpenCV's (p1, p2) form."""
    X = np.asarray(points, float)
    xy = X[..., :2] / X[..., 2:3]
    r2 = (xy ** 2).sum(-1, keepdims=True)
    k, p = cam.k, cam.p
    radial = 1 + k[0] * r2 + k[1] * r2 ** 2 + k[2] * r2 ** 3
    tan = p[0] * xy[..., 1:2] + p[1] * xy[..., 0:1]
    d = xy * (radial + tan) + r2 * p[::-1]
    return d * cam.f + cam.c + PIXEL_OFFSET


# ------------------------------------------------------------------------------------------------------ files
_NAME = re.compile(r"^(?P<sequence>.+)\.(?P<camera>\d{8})\.(?P<ext>cdf|mp4)$")


@dataclass(frozen=True)
class SequenceFile:
    subject: str
    sequence: str  # "Directions 1"
    camera: str

    @property
    def stem(self) -> str:
        return f"{self.sequence}.{self.camera}"

    @property
    def d3(self) -> str:
        return f"{self.subject}/MyPoseFeatures/D3_Positions_mono/{self.stem}.cdf"

    @property
    def d2(self) -> str:
        return f"{self.subject}/MyPoseFeatures/D2_Positions/{self.stem}.cdf"

    @property
    def video(self) -> str:
        return f"{self.subject}/Videos/{self.stem}.mp4"


def list_sequences(root: str | os.PathLike, subjects: tuple[str, ...], cameras: tuple[str, ...]
                   ) -> list[SequenceFile]:
    """Every D3_Positions_mono file of the subjects and cameras, name-sorted per subject, ``_ALL`` skipped."""
    out = []
    for s in subjects:
        folder = Path(root) / s / "MyPoseFeatures" / "D3_Positions_mono"
        for p in sorted(folder.glob("*.cdf")) if folder.is_dir() else []:
            m = _NAME.match(p.name)
            if m and m["camera"] in cameras and m["sequence"].split(" ")[0] != SKIPPED_SEQUENCE:
                out.append(SequenceFile(s, m["sequence"], m["camera"]))
    return out


def read_pose_cdf(path: str | os.PathLike, dims: int) -> np.ndarray:
    """``Pose`` of a D3 (dims 3) or D2 (dims 2) CDF as (N, 32, dims) float64; ``H36mFormatError`` otherwise."""
    import cdflib

    path = str(path)
    try:
        cdf = cdflib.CDF(path)
        pose = np.asarray(cdf.varget("Pose"))
    except (OSError, ValueError, KeyError, IndexError, EOFError) as e:
        raise H36mFormatError(f"{path}: not a readable CDF with a Pose variable ({e})") from None
    except Exception as e:  # cdflib raises bare exceptions on some corrupt headers
        raise H36mFormatError(f"{path}: not a readable CDF ({type(e).__name__}: {e})") from None
    if pose.ndim == 3 and pose.shape[0] == 1:
        pose = pose[0]
    if pose.ndim != 2 or pose.shape[1] != 32 * dims:
        raise H36mFormatError(f"{path}: Pose has shape {pose.shape}, expected (1, N, {32 * dims})")
    return pose.reshape(len(pose), 32, dims).astype(np.float64)


def reduce17(joints32: np.ndarray) -> np.ndarray:
    """(..., 32, D) -> (..., 17, D) in H36M17_NAMES order."""
    return np.asarray(joints32)[..., list(H36M17_FROM_32), :]


# ------------------------------------------------------------------------------------------------ SMPL fits
NEURALANNOT_SMPL = "Human36M_subject{k}_SMPL_NeuralAnnot.json"
NEURALANNOT_CAMERA = "Human36M_subject{k}_camera.json"
MOSH_FILE = "{subject}/{sequence}_cam{index}_aligned.pkl"
MOSH_STEP = 5  # MoSh new_poses rows are every 5th 50 Hz frame (mmhuman3d indexes frame // 5)


@dataclass(frozen=True)
class Fit:
    """World-frame (NeuralAnnot) or camera-frame root-flipped (MoSh) SMPL parameters of one frame."""

    pose: np.ndarray  # (72,)
    betas: np.ndarray  # (10,)
    trans: np.ndarray | None  # (3,) metres, world frame; None for MoSh (no translation)


def _fit(pose, shape, trans, where: str) -> Fit:
    pose, shape = np.asarray(pose, float).ravel(), np.asarray(shape, float).ravel()
    if pose.size != 72 or shape.size < 10:
        raise H36mFormatError(f"{where}: pose has {pose.size} values (72) and shape {shape.size} (10)")
    tr = None if trans is None else np.asarray(trans, float).ravel()
    if tr is not None and tr.size != 3:
        raise H36mFormatError(f"{where}: trans has {tr.size} values, expected 3")
    return Fit(pose, shape[:10], tr)


class NeuralAnnotFits:
    """``Human36M_subject<k>_SMPL_NeuralAnnot.json``: {action: {subaction: {frame: {pose, shape, trans}}}}, keys
    strings of metadata's action / subaction ids and the 0-based 50 Hz frame; world frame, metres, neutral SMPL
    (mks0601's loaders read it without a gender). The subject's ``_camera.json`` ({camera index 1-4: R, t (mm),
    f, c}, X_cam = R X_world + t) is read to check it against metadata.xml."""

    def __init__(self, folder: str | os.PathLike, subject: str) -> None:
        k = int(subject[1:])
        self.path = str(Path(folder) / NEURALANNOT_SMPL.format(k=k))
        self.camera_path = str(Path(folder) / NEURALANNOT_CAMERA.format(k=k))
        self.data = self._load(self.path)
        self.cameras = self._load(self.camera_path) if os.path.isfile(self.camera_path) else None

    @staticmethod
    def _load(path: str) -> dict:
        try:
            with open(path, encoding="utf-8") as f:
                data = json.load(f)
        except FileNotFoundError:
            raise H36mFormatError(f"{path}: NeuralAnnot file not found") from None
        except (OSError, ValueError) as e:
            raise H36mFormatError(f"{path}: not readable JSON ({e})") from None
        if not isinstance(data, dict):
            raise H36mFormatError(f"{path}: holds a {type(data).__name__}, expected a JSON object")
        return data

    def get(self, action: int, subaction: int, frame: int) -> Fit | None:
        entry = self.data.get(str(action), {}).get(str(subaction), {}).get(str(frame))
        if entry is None:
            return None
        try:
            return _fit(entry["pose"], entry["shape"], entry["trans"], f"{self.path} [{action}][{subaction}][{frame}]")
        except (KeyError, TypeError) as e:
            raise H36mFormatError(f"{self.path} [{action}][{subaction}][{frame}]: lacks {e}") from None

    def check_camera(self, camera_index: int, cam: Camera, tol_mm: float = 1.0) -> str | None:
        """Why the JSON's camera ``camera_index`` (1-4) disagrees with metadata.xml's (R, t = -R C), or None."""
        if self.cameras is None:
            return None
        entry = self.cameras.get(str(camera_index))
        if entry is None:
            return f"{self.camera_path} has no camera {camera_index}"
        R, t = np.asarray(entry["R"], float).reshape(3, 3), np.asarray(entry["t"], float).ravel()
        dR, dt = float(np.abs(R - cam.R).max()), float(np.abs(t - cam.t * 1000).max())
        if dR > 1e-4 or dt > tol_mm:
            return (f"{self.camera_path} camera {camera_index} differs from metadata.xml (|dR| {dR:.2e}, |dt| "
                    f"{dt:.1f} mm): NeuralAnnot's world frame would not be the release's")
        return None


class MoshFits:
    """``<S>/<sequence>_cam<index>_aligned.pkl`` (Python 2 pickle): ``new_poses`` (N/5, 72) camera-aligned roots
    that need R(go) Rx(pi) (mmhuman3d), ``betas`` (10,); no translation."""

    def __init__(self, folder: str | os.PathLike, seq: SequenceFile) -> None:
        from pmmd.body.safe_pickle import MOSH, load_file

        self.path = str(Path(folder) / MOSH_FILE.format(subject=seq.subject, sequence=seq.sequence,
                                                         index=CAMERAS.index(seq.camera)))
        try:
            data = load_file(self.path, MOSH)
        except FileNotFoundError:
            raise H36mFormatError(f"{self.path}: MoSh file not found") from None
        except (pickle.UnpicklingError, OSError, EOFError, ValueError) as e:
            raise H36mFormatError(f"{self.path}: not a readable MoSh pickle ({e})") from None
        if not isinstance(data, dict) or "new_poses" not in data or "betas" not in data:
            raise H36mFormatError(f"{self.path}: expected a dict with new_poses and betas")
        self.poses = np.asarray(data["new_poses"], float)
        self.betas = np.asarray(data["betas"], float).ravel()
        if self.poses.ndim != 2 or self.poses.shape[1] != 72 or self.betas.size < 10:
            raise H36mFormatError(f"{self.path}: new_poses {self.poses.shape} (N, 72), betas {self.betas.shape}")

    def get(self, frame: int) -> Fit | None:
        row = frame // MOSH_STEP
        if frame % MOSH_STEP or row >= len(self.poses):
            return None
        pose = self.poses[row].copy()
        from pmmd.geometry import axis_angle_to_matrix, matrix_to_axis_angle

        pose[:3] = matrix_to_axis_angle(axis_angle_to_matrix(pose[:3]) @ rot_x(180.0))
        return Fit(pose, self.betas[:10], None)
