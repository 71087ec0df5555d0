"""MPI-INF-3DHP release files: ``annot.mat`` (MAT v5), ``camera.calibration`` (Skeletool text), the test set's
``annot_data.mat`` (MAT v7.3 = HDF5), SPIN's multi-view SMPL fits (NPZ), and the joint subsets (datasets/mpi-inf-3dhp.md).

Everything is indexed by frame number, never by a directory listing's order (SPIN's converter pairs an unsorted
``glob`` with annotation rows):
train frame k of camera c is annotation row k of cell c and the k-th decoded frame of ``video_c.avi``; test frame k
is row k of ``annot_data.mat`` and ``img_{k+1:06d}.jpg``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from pmmd.body.keypoints import MOCAP17_NAMES
from pmmd.converters.files import read_npz

TRAIN_CAMERAS = (0, 1, 2, 4, 5, 6, 7, 8)  # the field's training cameras (SPIN, mmhuman3d); 11-13 look down
NUM_CAMERAS = 14
JOINTS28 = ("spine_3", "spine_4", "spine_2", "spine", "pelvis", "neck", "head", "head_top", "left_clavicle",
            "left_shoulder", "left_elbow", "left_wrist", "left_hand", "right_clavicle", "right_shoulder",
            "right_elbow", "right_wrist", "right_hand", "left_hip", "left_knee", "left_ankle", "left_foot",
            "left_toe", "right_hip", "right_knee", "right_ankle", "right_foot", "right_toe")
# pmmd's 17 joints (joints2d / joints3d, format 'mpi_inf_3dhp17'): SPIN's 3DHP subset in its order. Not Human3.6M's
# 17-joint order, which lists the right leg first; the joints are 3DHP's skeleton, not H36M's.
JOINTS17 = MOCAP17_NAMES  # pmmd.body.keypoints (family mpi3dhp17)
TRAIN_TO_17 = tuple(JOINTS28.index(n) for n in JOINTS17)  # = SPIN's [4, 18, 19, 20, 23, 24, 25, 3, 5, ...]
# Test-set order (annot_data.mat): head_top, neck, r shoulder/elbow/wrist, l shoulder/elbow/wrist, r hip/knee/ankle,
# l hip/knee/ankle, pelvis, spine, head.
TEST_JOINTS17 = ("head_top", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow",
                 "left_wrist", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle",
                 "pelvis", "spine", "head")
TEST_TO_17 = tuple(TEST_JOINTS17.index(n) for n in JOINTS17)  # = SPIN's [14, 11, 12, 13, 8, 9, 10, 15, 1, 16, 0, ...]
PELVIS17 = 0
# SMPL joints (smplx output order) that stand for a 3DHP joint in the transl solve and its self-check: (index into
# JOINTS17, SMPL joint). Spine and head top have no SMPL counterpart and are left out.
SMPL_MAP = ((0, 0), (1, 1), (2, 4), (3, 7), (4, 2), (5, 5), (6, 8), (8, 12), (9, 15), (11, 16), (12, 18), (13, 20),
            (14, 17), (15, 19), (16, 21))
# annot2 / intrinsics put pixel centres at integers (like OpenPose / 3DPW; UNVERIFIED); pmmd puts them at c + 0.5.
PIXEL_OFFSET = 0.5
# Test-set intrinsics as ROMP uses them (focal px, principal point at the image centre); official values UNVERIFIED.
NOMINAL_TEST_FOCAL = {"TS1": 1499.2054687744, "TS2": 1499.2054687744, "TS3": 1499.2054687744,
                      "TS4": 1499.2054687744, "TS5": 1683.98345952, "TS6": 1683.98345952}
TEST_IMAGE_SIZE = {"TS1": (2048, 2048), "TS2": (2048, 2048), "TS3": (2048, 2048), "TS4": (2048, 2048),
                   "TS5": (1080, 1920), "TS6": (1080, 1920)}  # (H, W)
CALIBRATION_HEADER = "Skeletool Camera Calibration File V1.0"


class MpiFormatError(ValueError):
    """A file is not in the MPI-INF-3DHP release format; the message names the file and what is wrong."""


# ------------------------------------------------------------------------------------------------ layout
def numbered(folder: Path, prefix: str) -> list[tuple[int, Path]]:
    """(number, path) of the sub-folders ``<prefix><number>`` of ``folder``, in number order (never listing
    order)."""
    pat = re.compile(rf"{prefix}(\d+)")
    out = [(int(m.group(1)), p) for p in folder.iterdir() if p.is_dir() and (m := pat.fullmatch(p.name))]
    return sorted(out)


def train_sequences(root: str | os.PathLike) -> list[tuple[int, int]]:
    """(subject, sequence) of every ``S*/Seq*`` folder under ``root``, sorted."""
    root = Path(root)
    return [(s, q) for s, sp in numbered(root, "S") for q, _ in numbered(sp, "Seq")]


def seq_dir(subject: int, seq: int) -> str:
    return f"S{subject}/Seq{seq}"


def video_path(subject: int, seq: int, camera: int) -> str:
    return f"{seq_dir(subject, seq)}/imageSequence/video_{camera}.avi"


def test_root(root: str | os.PathLike) -> Path:
    """The folder holding ``TS1..TS6``: ``root/mpi_inf_3dhp_test_set`` (or the doubled
    ``mpi_inf_3dhp_test_set/mpi_inf_3dhp_test_set`` that get_testset.sh leaves) if present, else ``root``."""
    r = Path(root)
    for sub in ("mpi_inf_3dhp_test_set/mpi_inf_3dhp_test_set", "mpi_inf_3dhp_test_set"):
        if (r / sub).is_dir():
            return r / sub
    return r


def test_image(ts_rel: str, frame: int) -> str:
    """Image of 0-based test frame ``frame`` (files are 1-based)."""
    return f"{ts_rel}/imageSequence/img_{frame + 1:06d}.jpg"


# ------------------------------------------------------------------------------------------- calibration
@dataclass(frozen=True)
class Camera:
    K: np.ndarray  # (3, 3) as stored (pixel centres at integers)
    R: np.ndarray  # (3, 3) world -> camera
    T: np.ndarray  # (3,) metres (the file stores mm)
    size: tuple[int, int]  # (W, H) as stored
    sensor: tuple[float, float]  # mm


def read_calibration(path: str | os.PathLike) -> dict[int, Camera]:
    """Cameras of a ``camera.calibration``: a header line, then per camera ``name``, ``sensor``, ``size``,
    ``animated``, ``intrinsic`` (4x4, row-major), ``extrinsic`` (4x4 [R | T], T in mm), ``radial`` lines, each a
    label then numbers. MpiFormatError for anything else (animated cameras too: pmmd reads fixed ones only)."""
    try:
        lines = Path(path).read_text(encoding="latin1").splitlines()
    except OSError as e:
        raise MpiFormatError(f"{path}: cannot read ({e.strerror or e})") from None
    if not lines or lines[0].strip() != CALIBRATION_HEADER:
        raise MpiFormatError(f"{path}: first line is not {CALIBRATION_HEADER!r}")
    cams: dict[int, dict[str, list[float]]] = {}
    cur = None
    for n, line in enumerate(lines[1:], 2):
        parts = line.split()
        if not parts:
            continue
        try:
            values = [float(v) for v in parts[1:]]
        except ValueError:
            raise MpiFormatError(f"{path}: line {n} ({parts[0]}) holds a non-number") from None
        if parts[0] == "name":
            cur = int(values[0]) if len(values) == 1 else None
            if cur is None:
                raise MpiFormatError(f"{path}: line {n}: 'name' needs one camera number")
            cams[cur] = {}
        elif cur is None:
            raise MpiFormatError(f"{path}: line {n} comes before any 'name' line")
        else:
            cams[cur][parts[0]] = values
    out = {}
    for c, d in cams.items():
        missing = [k for k in ("size", "intrinsic", "extrinsic") if k not in d]
        if missing:
            raise MpiFormatError(f"{path}: camera {c} lacks {missing}")
        if d.get("animated", [0.0]) != [0.0]:
            raise MpiFormatError(f"{path}: camera {c} is animated (per-frame calibration); pmmd reads fixed cameras")
        if len(d["intrinsic"]) != 16 or len(d["extrinsic"]) != 16 or len(d["size"]) != 2:
            raise MpiFormatError(f"{path}: camera {c}: intrinsic / extrinsic need 16 numbers and size 2")
        K4, E = np.reshape(d["intrinsic"], (4, 4)), np.reshape(d["extrinsic"], (4, 4))
        R = E[:3, :3]
        if abs(np.linalg.det(R) - 1) > 1e-3 or not np.allclose(R @ R.T, np.eye(3), atol=1e-3):
            raise MpiFormatError(f"{path}: camera {c}: the extrinsic's 3x3 block is not a rotation")
        out[c] = Camera(K=K4[:3, :3].copy(), R=R.copy(), T=E[:3, 3] / 1000.0,
                        size=(int(d["size"][0]), int(d["size"][1])),
                        sensor=tuple(d.get("sensor", [float("nan")] * 2)[:2]))
    return out


# ------------------------------------------------------------------------------------------- annotations
@dataclass
class TrainAnnot:
    """``annot.mat`` of one S*/Seq*: per camera (N, 28, 2) pixels and (N, 28, 3) metres, camera frame."""

    annot2: list[np.ndarray]
    annot3: list[np.ndarray]
    univ_annot3: list[np.ndarray]
    frames: np.ndarray  # (N,) as stored
    cameras: np.ndarray  # (14,) as stored

    @property
    def num_frames(self) -> int:
        return int(self.annot2[0].shape[0])


def _cells(mat: dict, key: str, dims: int, path) -> list[np.ndarray]:
    v = mat.get(key)
    if v is None:
        raise MpiFormatError(f"{path}: annot.mat lacks {key!r}; keys present: {sorted(k for k in mat if not k.startswith('__'))}")
    if not (isinstance(v, np.ndarray) and v.dtype == object and v.size == NUM_CAMERAS):
        raise MpiFormatError(f"{path}: {key} is not a cell array of {NUM_CAMERAS} cameras "
                             f"(got {getattr(v, 'dtype', type(v))} {getattr(v, 'shape', '')})")
    out = []
    for c, a in enumerate(v.ravel()):
        a = np.asarray(a, np.float64)
        if a.ndim != 2 or a.shape[1] != 28 * dims:
            raise MpiFormatError(f"{path}: {key}{{{c + 1}}} has shape {a.shape}, expected (frames, {28 * dims})")
        out.append(a.reshape(len(a), 28, dims))
    return out


@lru_cache(maxsize=2)
def _load_annot(path: str, mtime: float) -> TrainAnnot:
    import scipy.io

    try:
        mat = scipy.io.loadmat(path)
    except NotImplementedError:
        raise MpiFormatError(f"{path}: a MAT v7.3 (HDF5) file; the training annot.mat is MAT v5") from None
    except Exception as e:  # scipy raises ValueError, TypeError, OSError, ... on corrupt files
        raise MpiFormatError(f"{path}: not a readable MATLAB v5 file ({type(e).__name__}: {str(e)[:120]})") from None
    a2, a3 = _cells(mat, "annot2", 2, path), _cells(mat, "annot3", 3, path)
    u3 = _cells(mat, "univ_annot3", 3, path) if "univ_annot3" in mat else a3
    n = {len(x) for x in a2 + a3 + u3}
    if len(n) != 1:
        raise MpiFormatError(f"{path}: cameras hold different frame counts {sorted(n)}")
    return TrainAnnot(a2, [x / 1000.0 for x in a3], [x / 1000.0 for x in u3],
                      np.asarray(mat.get("frames", np.arange(len(a2[0])))).ravel(),
                      np.asarray(mat.get("cameras", np.arange(NUM_CAMERAS))).ravel())


def load_annot(path: str | os.PathLike) -> TrainAnnot:
    """``annot.mat`` (cached per process: a unit per camera reads the same file)."""
    try:
        mtime = os.stat(path).st_mtime
    except OSError as e:
        raise MpiFormatError(f"{path}: cannot read ({e.strerror or e})") from None
    return _load_annot(str(path), mtime)


@dataclass
class TestAnnot:
    """``annot_data.mat`` of one TS*: (N, 17, 2) pixels, (N, 17, 3) metres, test joint order."""

    annot2: np.ndarray
    annot3: np.ndarray
    univ_annot3: np.ndarray
    valid: np.ndarray  # (N,) bool

    @property
    def num_frames(self) -> int:
        return int(len(self.valid))


def load_test_annot(path: str | os.PathLike) -> TestAnnot:
    """``annot_data.mat`` through h5py (MAT v7.3): ``annot2`` (N, 1, 17, 2), ``annot3`` / ``univ_annot3``
    (N, 1, 17, 3) mm, ``valid_frame`` (N, 1) in h5py's (reversed MATLAB) order."""
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise MpiFormatError(f"{path}: not a readable MATLAB v7.3 (HDF5) file ({str(e)[:120]})") from None
    with f:
        missing = [k for k in ("annot2", "annot3", "univ_annot3", "valid_frame") if k not in f]
        if missing:
            raise MpiFormatError(f"{path}: annot_data.mat lacks {missing}; keys present: {sorted(f)}")
        try:
            a2, a3, u3 = (np.asarray(f[k][()], np.float64) for k in ("annot2", "annot3", "univ_annot3"))
            valid = np.asarray(f["valid_frame"][()]).ravel()
        except (OSError, TypeError, ValueError) as e:
            raise MpiFormatError(f"{path}: a dataset does not read ({str(e)[:120]})") from None
    n = len(valid)
    for k, a, d in (("annot2", a2, 2), ("annot3", a3, 3), ("univ_annot3", u3, 3)):
        if a.shape != (n, 1, 17, d):
            raise MpiFormatError(f"{path}: {k} has shape {a.shape}, expected ({n}, 1, 17, {d}) (h5py order)")
    return TestAnnot(a2[:, 0], a3[:, 0] / 1000.0, u3[:, 0] / 1000.0, valid != 0)


# ------------------------------------------------------------------------------------------- intrinsics
def fit_intrinsics(points3d: np.ndarray, points2d: np.ndarray) -> tuple[np.ndarray, float]:
    """K (3, 3) (no skew) fitted by linear least squares to u = fx X/Z + cx, v = fy Y/Z + cy, and the RMS pixel
    residual; points (M, 3) camera frame and (M, 2) pixels."""
    x, y = points3d[:, 0] / points3d[:, 2], points3d[:, 1] / points3d[:, 2]
    K = np.eye(3)
    res = []
    for i, (r, u) in enumerate(((x, points2d[:, 0]), (y, points2d[:, 1]))):
        A = np.stack([r, np.ones_like(r)], 1)
        (f, c), *_ = np.linalg.lstsq(A, u, rcond=None)
        K[i, i], K[i, 2] = f, c
        res.append(u - A @ np.array([f, c]))
    return K, float(np.sqrt(np.mean(np.concatenate(res) ** 2)))


def nominal_test_K(ts: str, size_hw: tuple[int, int]) -> np.ndarray:
    """ROMP's test intrinsics: its focal for TS1-4 / TS5-6, principal point at the image centre."""
    f = NOMINAL_TEST_FOCAL[ts]
    h, w = size_hw
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------------------------------- SPIN fits
_NAME = re.compile(r"S(\d+)/Seq(\d+)/(?:.*/)?video_(\d+)/(?:frame_)?(\d+)\.jpg$")


@dataclass
class Fits:
    """SPIN's multi-view SMPL fits keyed by (subject, seq, camera, 0-based frame)."""

    pose: dict[tuple[int, int, int, int], np.ndarray]  # (72,) camera-frame axis-angle
    shape: dict[tuple[int, int, int, int], np.ndarray]  # (10,)
    has_smpl: dict[tuple[int, int, int, int], bool]
    rows: int
    duplicates: int


def parse_image_name(name: str) -> tuple[int, int, int, int] | None:
    """(subject, seq, camera, 0-based frame) of SPIN's ``S1/Seq1/imageFrames/video_0/frame_000001.jpg`` or
    mmhuman3d's ``S1/Seq1/video_0/000001.jpg`` (both number frames from 1 in decode order); None otherwise."""
    m = _NAME.search(str(name).replace("\\", "/"))
    if not m or int(m.group(4)) < 1:
        return None
    s, q, c, k = (int(g) for g in m.groups())
    return s, q, c, k - 1


def _npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    return read_npz(path, "SMPL fits file", MpiFormatError)


def load_fits(path: str | os.PathLike, names_path: str | os.PathLike | None = None) -> Fits:
    """SPIN's fits: ``pose`` (N, 72), ``shape`` (N, 10), optional ``has_smpl`` (N,), matched to frames by the
    ``imgname`` of row i (in the file, or in ``names_path``: SPIN's ``mpi_inf_3dhp_train.npz``, whose rows the
    ``static_fits/mpi-inf-3dhp_mview_fits.npz`` rows follow). Never by position in a listing."""
    z = _npz(path)
    for k in ("pose", "shape"):
        if k not in z:
            raise MpiFormatError(f"{path}: fits NPZ lacks {k!r}; keys present: {sorted(z)}")
    names = z.get("imgname")
    if names is None:
        if names_path is None:
            raise MpiFormatError(f"{path}: has no 'imgname'; give --smpl-fits-names with SPIN's "
                                 "mpi_inf_3dhp_train.npz (its imgname rows are the fits' rows)")
        zn = _npz(names_path)
        if "imgname" not in zn:
            raise MpiFormatError(f"{names_path}: has no 'imgname'; keys present: {sorted(zn)}")
        names = zn["imgname"]
    pose, shape = np.asarray(z["pose"], np.float64), np.asarray(z["shape"], np.float64)
    n = len(pose)
    has = np.asarray(z.get("has_smpl", np.ones(n)), np.float64).ravel()
    if pose.shape != (n, 72) or shape.shape != (n, 10) or len(names) != n or len(has) != n:
        raise MpiFormatError(f"{path}: pose {pose.shape}, shape {shape.shape}, has_smpl {has.shape} and "
                             f"{len(names)} imgname rows do not line up (expected (N, 72), (N, 10), N, N)")
    out = Fits({}, {}, {}, n, 0)
    for i, name in enumerate(names):
        key = parse_image_name(name)
        if key is None:
            raise MpiFormatError(f"{path}: imgname row {i} ({str(name)[:80]!r}) is not S*/Seq*/…/video_*/frame_*.jpg")
        if key in out.pose:
            out.duplicates += 1
        out.pose[key], out.shape[key], out.has_smpl[key] = pose[i], shape[i], bool(has[i])
    return out
