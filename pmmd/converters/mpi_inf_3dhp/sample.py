"""A tiny MPI-INF-3DHP-format dataset in the real release layout, made with pmmd's stand-in body (NOT SMPL).

``write_sample(root)`` writes the training layout ``S1/Seq1/{annot.mat (MAT v5), camera.calibration (Skeletool
text), imageSequence/video_{0..13}.avi (MJPG AVI)}``, the test layout ``mpi_inf_3dhp_test_set/TS{1,5}/
{annot_data.mat (MAT v7.3: HDF5 with MATLAB's 512-byte header), imageSequence/img_%06d.jpg}`` and a SPIN-style fits
NPZ ``spin_fits/mpi_inf_3dhp_train.npz`` (imgname, pose, shape, has_smpl; rows in shuffled order, as SPIN's
unsorted glob leaves them). Labels come from the stand-in's world-frame forward, moved into each camera as
*points*; the converter moves nothing (3DHP's annotations are camera-frame already) but solves ``transl`` from the
joints, so a correct solve meets these points. Every frame carries its index as a 6-bit block code in its top rows
(:func:`frame_code`), so tests can tell which decoded frame was paired with which label.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from pmmd.body import standin_body_model
from pmmd.converters.mpi_inf_3dhp import reader
from pmmd.converters.pw3d.sample import _image, _look_at, _motion

# 3DHP joint (JOINTS28 order) -> stand-in (smplx) joints averaged; the SMPL_MAP joints are exact SMPL joints.
_FROM_SMPL = ((9,), (12, 9), (6,), (3,), (0,), (12,), (15,), (15, 15, -12), (13,), (16,), (18,), (20,), (22,),
              (14,), (17,), (19,), (21,), (23,), (1,), (4,), (7,), (10,), (29,), (2,), (5,), (8,), (11,), (32,))
CODE_BITS, CODE_BLOCK = 6, 8
FPS = 25
UNIV_SCALE = 1.04  # the stand-in "universal skeleton" is the subject scaled about the pelvis


@dataclass
class SampleSequence:
    subject: int
    seq: int
    frames: int = 32
    size: int = 192  # square frames (the release's are 2048 x 2048)
    short_video: tuple[int, ...] = (2,)  # cameras whose video has 4 frames fewer than the annotation
    long_video: tuple[int, ...] = (4,)  # cameras whose video has 3 frames more
    zoomed: tuple[int, ...] = (1,)  # cameras with a long focal: joints leave the image in some frames
    corrupt_video: tuple[int, ...] = ()
    corrupt_annot: bool = False


TRAIN = (SampleSequence(1, 1),)
BAD_TRAIN = (SampleSequence(2, 1, frames=11, size=128, short_video=(), long_video=(), zoomed=(), corrupt_video=(0,)),
             SampleSequence(2, 2, frames=11, size=128, short_video=(), long_video=(), zoomed=(), corrupt_annot=True))
TEST = (("TS1", 14, (192, 192), (3, 4, 9)), ("TS5", 10, (108, 192), (0,)))  # name, frames, (H, W), invalid frames
BAD_TEST = (("TS2", 6, (192, 192), ()),)  # its annot_data.mat is corrupt


@lru_cache(maxsize=1)
def _standin():
    return standin_body_model("neutral", kid=False)


def frame_code(image: np.ndarray, k: int) -> None:
    """Draw frame index ``k`` as CODE_BITS black / white blocks along the top-left of a BGR image (in place)."""
    b = CODE_BLOCK
    image[: b, : b * CODE_BITS] = 128
    for i in range(CODE_BITS):
        image[1: b - 1, i * b + 1: (i + 1) * b - 1] = 255 if (k >> i) & 1 else 0


def read_frame_code(image: np.ndarray) -> int:
    """The frame index drawn by :func:`frame_code` (any channel order; image at its written size)."""
    b = CODE_BLOCK
    return sum(1 << i for i in range(CODE_BITS) if image[2: b - 2, i * b + 2: (i + 1) * b - 2].mean() > 128)


def _joints28(joints45: np.ndarray) -> np.ndarray:
    """(..., 28, 3) 3DHP joints from stand-in joints (..., 45, 3); a negative index subtracts."""
    out = []
    for idx in _FROM_SMPL:
        pos = [joints45[..., i, :] for i in idx if i >= 0]
        neg = [joints45[..., -i, :] for i in idx if i < 0]
        out.append((sum(pos) - sum(neg)) / (len(pos) - len(neg)))
    return np.stack(out, -2)


def write_mat73(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """A MATLAB v7.3 MAT-file: HDF5 with a 512-byte user block holding MATLAB's 128-byte text header, every
    variable a dataset (h5py order = reversed MATLAB dims) with its ``MATLAB_class`` attribute."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        for name, a in arrays.items():
            d = f.create_dataset(name, data=np.asarray(a, np.float64))
            d.attrs.create("MATLAB_class", np.bytes_("double"))
    text = (f"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: "
            f"{time.strftime('%a %b %d %H:%M:%S %Y', time.gmtime(0))} HDF5 schema 1.00 .").encode()
    header = text.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM"
    with open(path, "r+b") as f:
        f.write(header)


def _calibration_text(cams: list[tuple[np.ndarray, np.ndarray, int]]) -> str:
    """Skeletool calibration text of (K, world->camera 4x4 with T in mm, size) per camera."""
    fmt = lambda m: " ".join(f"{v:.9g}" for v in np.ravel(m)) + " "  # noqa: E731  (the writer ends with a space)
    lines = [reader.CALIBRATION_HEADER]
    for c, (K, E, size) in enumerate(cams):
        K4 = np.eye(4)
        K4[:3, :3] = K
        lines += [f"name          {c}", "  sensor      10 10", f"  size        {size} {size}", "  animated    0",
                  f"  intrinsic   {fmt(K4)}", f"  extrinsic   {fmt(E)}", "  radial      0"]
    return "\n".join(lines) + "\n"


def _write_video(path: Path, frames: list[np.ndarray]) -> None:
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (w, h))
    if not vw.isOpened():
        raise RuntimeError(f"cv2.VideoWriter cannot write MJPG AVI {path}")
    for f in frames:
        vw.write(f)
    vw.release()


def _cameras(rng: np.random.Generator, spec: SampleSequence, centre: np.ndarray) -> list[tuple]:
    """(K_file, world->camera 4x4 in metres, 4x4 with T in mm) of the 14 cameras: 11 round the subject at chest
    height, 3 looking down from the ceiling (11-13)."""
    out = []
    for c in range(reader.NUM_CAMERAS):
        a = 2 * np.pi * c / 11 + rng.normal(0, 0.05)
        high = c >= 11
        pos = centre + np.array([3.6 * np.sin(a), 2.4 if high else 0.2 + 0.05 * c, -3.6 * np.cos(a)])
        if high:
            pos = centre + np.array([1.2 * np.sin(a), 3.0, -1.2 * np.cos(a)])
        T = _look_at(pos, centre + rng.normal(0, 0.05, 3))
        f = 0.73 * spec.size * (2.3 if c in spec.zoomed else 1.0)
        K = np.array([[f, 0, spec.size / 2 + rng.normal(0, 2)], [0, f * 1.0004, spec.size / 2 + rng.normal(0, 2)],
                      [0, 0, 1.0]])
        Tmm = T.copy()
        Tmm[:3, 3] *= 1000.0
        out.append((K, T, Tmm))
    return out


def write_train_sequence(root: Path, spec: SampleSequence, seed: int, fits: list | None = None) -> None:
    rng = np.random.default_rng(seed)
    model = _standin()
    n = spec.frames
    poses, trans = _motion(rng, n, 0, 1)
    betas = rng.normal(0, 0.7, 10)
    with torch.no_grad():
        out = model(np.repeat(betas[None], n, 0), poses[:, :3], poses[:, 3:], trans)
    joints_w, verts_w = out["joints"].double().numpy(), out["vertices"].double().numpy()
    j28_w = _joints28(joints_w)
    cams = _cameras(rng, spec, trans.mean(0))
    d = root / reader.seq_dir(spec.subject, spec.seq)
    (d / "imageSequence").mkdir(parents=True, exist_ok=True)
    annot2, annot3 = np.empty((reader.NUM_CAMERAS, 1), object), np.empty((reader.NUM_CAMERAS, 1), object)
    univ = np.empty((reader.NUM_CAMERAS, 1), object)
    for c, (K, T, _) in enumerate(cams):
        R, t = T[:3, :3], T[:3, 3]
        j3 = j28_w @ R.T + t  # (n, 28, 3) camera frame, metres
        uv = j3[..., :2] / j3[..., 2:] * np.diag(K)[:2] + K[:2, 2]  # release convention (pixel centres at integers)
        annot3[c, 0] = (j3 * 1000).reshape(n, 84)
        annot2[c, 0] = uv.reshape(n, 56)
        univ[c, 0] = ((j3[:, 4:5] + UNIV_SCALE * (j3 - j3[:, 4:5])) * 1000).reshape(n, 84)
        nv = n - 4 if c in spec.short_video else n + 3 if c in spec.long_video else n
        K_pmmd = K.copy()
        K_pmmd[:2, 2] += reader.PIXEL_OFFSET
        frames = []
        for k in range(nv):
            kk = min(k, n - 1)
            img = _image(rng, (spec.size, spec.size), [verts_w[kk] @ R.T + t], model.faces, K_pmmd)
            frame_code(img, k)
            frames.append(img)
        path = root / reader.video_path(spec.subject, spec.seq, c)
        if c in spec.corrupt_video:
            path.write_bytes(b"RIFF\x10\x00\x00\x00AVI LIST not a complete AVI file" + bytes(200))
        else:
            _write_video(path, frames)
        if fits is not None and c in reader.TRAIN_CAMERAS:
            go_c = (Rotation.from_matrix(R) * Rotation.from_rotvec(poses[:, :3])).as_rotvec()
            for k in range(0, n, 5):
                fits.append((f"S{spec.subject}/Seq{spec.seq}/imageFrames/video_{c}/frame_{k + 1:06d}.jpg",
                             np.concatenate([go_c[k], poses[k, 3:]]), betas.copy(), 1.0))
    import scipy.io

    annot = {"annot2": annot2, "annot3": annot3, "univ_annot3": univ,
             "frames": np.arange(n, dtype=np.uint16)[:, None], "cameras": np.arange(reader.NUM_CAMERAS, dtype=np.uint8)[None]}
    if spec.corrupt_annot:
        (d / "annot.mat").write_bytes(b"MATLAB 5.0 MAT-file, truncated" + bytes(60))
    else:
        scipy.io.savemat(d / "annot.mat", annot, format="5")
    (d / "camera.calibration").write_text(_calibration_text([(K, Tmm, spec.size) for K, _, Tmm in cams]))


def write_test_sequence(root: Path, name: str, n: int, size: tuple[int, int], invalid: tuple[int, ...], seed: int,
                        corrupt: bool = False) -> None:
    rng = np.random.default_rng(seed)
    model = _standin()
    h, w = size
    poses, trans = _motion(rng, n, 0, 1)
    trans = trans - trans.mean(0) + np.array([0.0, 0.0, 4.2])  # camera frame: subject 4.2 m ahead
    poses[:, :3] = (Rotation.from_euler("x", np.pi) * Rotation.from_rotvec(poses[:, :3])).as_rotvec()  # y down
    betas = rng.normal(0, 0.7, 10)
    with torch.no_grad():
        out = model(np.repeat(betas[None], n, 0), poses[:, :3], poses[:, 3:], trans)
    j28 = _joints28(out["joints"].double().numpy())
    f = reader.NOMINAL_TEST_FOCAL[name] * w / TEST_SIZE_REF[name]
    K = np.array([[f, 0, w / 2 - 3.0], [0, f, h / 2 + 2.0], [0, 0, 1.0]])  # off-centre principal point
    j3 = j28[:, reader.TRAIN_TO_17][:, np.argsort(reader.TEST_TO_17)]  # pmmd's 17 -> the test order
    uv = j3[..., :2] / j3[..., 2:] * np.diag(K)[:2] + K[:2, 2]
    d = root / "mpi_inf_3dhp_test_set" / name
    (d / "imageSequence").mkdir(parents=True, exist_ok=True)
    K_pmmd = K.copy()
    K_pmmd[:2, 2] += reader.PIXEL_OFFSET
    for k in range(n):
        img = _image(rng, size, [out["vertices"][k].double().numpy()], model.faces, K_pmmd)
        frame_code(img, k)
        cv2.imwrite(str(root / reader.test_image(f"mpi_inf_3dhp_test_set/{name}", k)), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    valid = np.ones((n, 1))
    valid[list(invalid)] = 0
    pelvis = j3[:, 14:15]
    if corrupt:
        (d / "annot_data.mat").write_bytes(b"MATLAB 7.3 MAT-file" + bytes(600))
        return
    write_mat73(d / "annot_data.mat", {
        "annot2": uv[:, None], "annot3": j3[:, None] * 1000, "univ_annot3": (pelvis + UNIV_SCALE * (j3 - pelvis))[:, None] * 1000,
        "valid_frame": valid, "activity_annotation": rng.integers(1, 8, (n, 1)).astype(np.float64)})


TEST_SIZE_REF = {k: v[1] for k, v in reader.TEST_IMAGE_SIZE.items()}  # the release's width per test sequence


def write_fits(root: Path, rows: list, rng: np.random.Generator, flaws: bool = True) -> Path:
    """SPIN-style ``mpi_inf_3dhp_train.npz``: rows shuffled; with ``flaws``, S1/Seq1 camera 0 frame 10 gets frame
    25's pose (a mismatched fit: centimetres of transl residual) and camera 5 frame 15 has has_smpl 0."""
    order = rng.permutation(len(rows))
    rows = [rows[i] for i in order]
    names = [r[0] for r in rows]
    pose = np.stack([r[1] for r in rows])
    shape = np.stack([r[2] for r in rows])
    has = np.array([r[3] for r in rows])
    if flaws:
        pose[names.index("S1/Seq1/imageFrames/video_0/frame_000011.jpg")] = pose[
            names.index("S1/Seq1/imageFrames/video_0/frame_000026.jpg")]
        has[names.index("S1/Seq1/imageFrames/video_5/frame_000016.jpg")] = 0.0
    p = root / "spin_fits" / "mpi_inf_3dhp_train.npz"
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez(p, imgname=np.array(names), pose=pose, shape=shape, has_smpl=has)
    return p


def write_sample(root: str | os.PathLike, *, bad_inputs: bool = False, seed: int = 0,
                 train: tuple[SampleSequence, ...] = TRAIN, test: tuple = TEST, fit_flaws: bool = True) -> Path:
    """Write the sample under ``root`` (``bad_inputs`` adds a corrupt video, a corrupt annot.mat and a corrupt
    annot_data.mat; ``fit_flaws`` a mismatched and a flagged fit, see :func:`write_fits`); returns root."""
    root = Path(root)
    rows: list = []
    specs = tuple(train) + (BAD_TRAIN if bad_inputs else ())
    for i, spec in enumerate(specs):
        write_train_sequence(root, spec, seed + 100 * i, rows if not spec.corrupt_annot else None)
    for i, (name, n, size, invalid) in enumerate(tuple(test) + (BAD_TEST if bad_inputs else ())):
        write_test_sequence(root, name, n, size, invalid, seed + 1000 + i,
                            corrupt=bad_inputs and name in {t[0] for t in BAD_TEST})
    if rows:
        write_fits(root, rows, np.random.default_rng(seed), fit_flaws)
    (root / "README.txt").write_text(
        "pmmd's MPI-INF-3DHP-format sample: release layout and file kinds, bodies from pmmd's stand-in body model "
        "(NOT SMPL).\nConvert it with the stand-in folder as --smpl-dir (pmmd-prepare mpi-inf-3dhp --sample does).\n")
    return root
