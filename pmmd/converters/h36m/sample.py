"""A tiny Human3.6M-format dataset in the real release layout, made with pmmd's stand-in body (NOT SMPL).

``write_sample(root)`` writes ``metadata.xml`` (mapping, actionnames, dbcameras/index2id and the 300-number ``w0``:
per camera and subject three rotation angles and the camera centre in mm, per camera f, c, k, p), per subject
``Videos/<sequence>.<camera>.mp4`` (MPEG-4 part 2, 50 fps), ``MyPoseFeatures/D3_Positions_mono`` and
``D2_Positions`` CDF files (variable ``Pose``, float32, (1, N, 96) mm / (1, N, 64) px), an ``_ALL`` file the
converter must skip, and the two public fits: ``fits/neuralannot/Human36M_subject<k>_SMPL_NeuralAnnot.json`` +
``_camera.json`` and ``fits/mosh/<S>/<sequence>_cam<i>_aligned.pkl``.

Sizes: metadata.xml's intrinsics, D2_Positions and the NeuralAnnot cameras are in pixels of the release's frames
(``reader.RELEASE_SIZES``), as in the release; the videos hold those frames re-encoded at ``scale`` x their size
(:func:`frame_size`, tiny by default), which the converter must scale its labels for.

Independent path: the body is posed in the *world* (z up, mm) from world parameters; the cameras move its *points*
(X_cam = R (X_world - C)) to make the CDF joints, the D2 projection (with distortion) and the frames. The converter
moves the *parameters* instead, so the two meet only if its camera maths is right.
"""

from __future__ import annotations

import json
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from pmmd.body import standin_body_model
from pmmd.geometry import scale_K
from pmmd.render import render_bodies

from pmmd.converters.h36m.reader import (CAMERAS, MOSH_FILE, MOSH_STEP, NEURALANNOT_CAMERA, NEURALANNOT_SMPL,
                                         NUM_SUBJECTS, RELEASE_SIZES, Camera, project_distorted)

FPS = 50
SCALE = 0.16  # the sample's videos are 0.16 x the release's 1000 x 1000 / 1000 x 1002 frames (benchmarks use 1)
# Release intrinsics (Arthur151/ROMP romp/lib/dataset/camera_parameters.py), for RELEASE_SIZES frames; distortion
# smaller than the release's so the pinhole-rendered frames stay within a pixel of the distorted D2 projection.
INTRINSICS = {"54138969": (1145.05, 1143.78, 512.54, 515.45), "55011271": (1149.68, 1147.59, 508.85, 508.06),
              "58860488": (1149.14, 1148.80, 519.82, 501.40), "60457274": (1145.51, 1144.77, 514.97, 501.88)}
DISTORTION = (-0.05, 0.02, -0.001, -0.0005, 0.0008)  # k1 k2 k3 p(release order)
ACTIONS = ("Directions", "Discussion", "Eating", "Greeting", "Phoning", "Posing", "Purchases", "Sitting",
           "SittingDown", "Smoking", "TakingPhoto", "Waiting", "Walking", "WalkingDog", "WalkTogether")
SUBJECT_NAMES = tuple(f"S{k}" for k in range(1, NUM_SUBJECTS + 1))
# 32 CDF joints made from the stand-in's smplx joints (0-23 SMPL, 24 nose); repeated joints as in the release.
H36M32_FROM_SMPL = (0, 2, 5, 8, 11, 11, 1, 4, 7, 10, 10, 0, 6, 12, 24, 15, 12, 16, 18, 20, 22, 22, 22, 22, 12, 17,
                    19, 21, 23, 23, 23, 23)


@dataclass(frozen=True)
class SampleSequence:
    subject: str
    action: int  # metadata action id (2 = Directions ... 16 = WalkTogether; 1 = _ALL)
    subaction: int  # 1 or 2
    frames: int = 12  # pose frames
    video_frames: int | None = None  # frames written to the video (None = as many as poses)
    cameras: tuple[str, ...] = CAMERAS
    video_size: tuple[int, int] | None = None  # (H, W) of the video's frames (None = frame_size at the scale)
    corrupt_video: bool = False
    corrupt_cdf: bool = False


SEQUENCES = (
    SampleSequence("S1", 2, 2), SampleSequence("S1", 14, 1), SampleSequence("S9", 2, 1),
)
BAD_SEQUENCES = (
    SampleSequence("S5", 4, 1, cameras=("54138969",), corrupt_video=True),
    SampleSequence("S5", 5, 1, cameras=("54138969",), video_frames=6),  # video shorter than the poses
    SampleSequence("S5", 6, 1, cameras=("54138969",), video_frames=16),  # video longer than the poses
    SampleSequence("S5", 7, 1, cameras=("54138969",), corrupt_cdf=True),
)


def sequence_name(action: int, subaction: int) -> str:
    """The sample's mapping: subaction 1 is the bare action name, 2 the name with ' 1' (per subject in the real
    metadata.xml; converters read it from there, never from this rule)."""
    base = "_ALL" if action == 1 else ACTIONS[action - 2]
    return base if subaction == 1 else f"{base} 1"


def _rig(subject: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(angles, centre mm, R world -> camera) of the four cameras for ``subject``: around the capture area, 1.6 m
    high, looking at the middle; small per-subject differences as in the release. The angles are found with
    scipy (intrinsic XYZ: R = Rx(a0) Ry(a1) Rz(a2)), not with the reader's rotation_from_angles."""
    rng = np.random.default_rng(int(subject[1:]))
    out = []
    for c in range(4):
        phi = np.deg2rad(45 + 90 * c) + rng.normal(0, 0.02)
        centre = np.array([4200 * np.cos(phi), 4200 * np.sin(phi), 1600.0]) + rng.normal(0, 20, 3)
        z = np.array([0.0, 0.0, 950.0]) - centre
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])  # OpenCV camera: x right, y down (world z up), z forward
        angles = Rotation.from_matrix(R).as_euler("XYZ")
        assert np.allclose(Rotation.from_euler("XYZ", angles).as_matrix(), R, atol=1e-12)
        out.append((angles, centre, R))
    return out


def frame_size(camera: str, scale: float = SCALE) -> tuple[int, int]:
    """(H, W) of the sample's frames of ``camera``: the release's size times ``scale``, rounded up to even (as an
    encoder does)."""
    return tuple(2 * int(np.ceil(v * scale / 2)) for v in RELEASE_SIZES[camera])


def frame_K(cam: Camera, camera: str, size: tuple[int, int]) -> np.ndarray:
    """(3, 3) pinhole intrinsics of ``camera``'s release frame resized whole to ``size`` (H, W)."""
    h0, w0 = RELEASE_SIZES[camera]
    return scale_K(cam.K, size[1] / w0, size[0] / h0)


def _cameras(subject: str) -> dict[str, Camera]:
    """The four cameras of ``subject`` as metadata.xml holds them (intrinsics in release-frame pixels)."""
    out = {}
    for c, (_, centre, R) in enumerate(_rig(subject)):
        fx, fy, cx, cy = INTRINSICS[CAMERAS[c]]
        out[CAMERAS[c]] = Camera(R, centre, np.array([fx, fy]), np.array([cx, cy]),
                                 np.array(DISTORTION[:3]), np.array(DISTORTION[3:]))
    return out


def write_metadata(path: Path) -> None:
    """metadata.xml: mapping (header row, then action id, subaction id, one name per subject), actionnames,
    dbcameras/index2id and w0 = [6 x 4 x 11 extrinsics, 9 x 4 intrinsics]."""
    rows = ["<tr><td></td><td></td>" + "".join(f"<td>{s}</td>" for s in SUBJECT_NAMES) + "</tr>"]
    for a in range(1, 17):
        for sa in (1, 2):
            rows.append(f"<tr><td>{a}</td><td>{sa}</td>" + f"<td>{sequence_name(a, sa)}</td>" * NUM_SUBJECTS + "</tr>")
    ext = np.zeros((4, NUM_SUBJECTS, 6))
    for s in range(NUM_SUBJECTS):
        for c, (angles, centre, _) in enumerate(_rig(f"S{s + 1}")):
            ext[c, s] = np.concatenate([angles, centre])
    intr = [np.concatenate([np.array(INTRINSICS[cam]), DISTORTION]) for cam in CAMERAS]
    w0 = np.concatenate([ext.ravel(), np.concatenate(intr)])
    text = "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>', "<metadata>", "<mapping>", *rows, "</mapping>",
        "<actionnames>" + "".join(f"<item>{n}</item>" for n in ("_ALL",) + ACTIONS) + "</actionnames>",
        "<dbcameras><index2id>" + "".join(f"<item>{c}</item>" for c in CAMERAS) + "</index2id></dbcameras>",
        "<w0>[" + " ".join(repr(float(v)) for v in w0) + "]</w0>", "</metadata>", ""])
    path.write_text(text, encoding="utf-8")


def write_pose_cdf(path: Path, pose: np.ndarray) -> None:
    """A release-style pose CDF: one zVariable ``Pose``, CDF_FLOAT, one record of (N, 32 x D)."""
    from cdflib.cdfwrite import CDF

    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.asarray(pose, np.float32).reshape(1, len(pose), -1)
    if path.exists():
        path.unlink()
    cdf = CDF(str(path), cdf_spec={"Majority": "Row_major", "Encoding": 6}, delete=True)
    cdf.write_var({"Variable": "Pose", "Data_Type": CDF.CDF_FLOAT, "Num_Elements": 1, "Rec_Vary": True,
                   "Dim_Sizes": list(data.shape[1:])}, var_attrs={}, var_data=data)
    cdf.close()


def write_video(path: Path, frames: list[np.ndarray]) -> None:
    """MPEG-4 part 2 MP4 (fourcc mp4v) at 50 fps from RGB frames."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
    if not out.isOpened():
        raise RuntimeError(f"OpenCV cannot write MP4 (mp4v) video: {path}")
    for f in frames:
        out.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    out.release()


def _motion(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame (z up, metres) global_orient, body_pose, transl of a body walking slowly across the room."""
    k = np.arange(n)[:, None]
    yaw = rng.uniform(-np.pi, np.pi) + 0.03 * k[:, 0]
    go = (Rotation.from_euler("z", yaw[:, None]) * Rotation.from_euler("x", 90, degrees=True)).as_rotvec()
    body = rng.normal(0, 0.05, (1, 69)) + rng.normal(0, 0.02, (n, 69))
    swing = 0.35 * np.sin(0.5 * k[:, 0])
    for j, s in ((1, 1), (2, -1), (16, 0.5), (17, -0.5)):
        body[:, 3 * (j - 1)] += s * swing
    body[:, 3 * (16 - 1) + 2] -= 1.1
    body[:, 3 * (17 - 1) + 2] += 1.1
    trans = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), 0.95]) + k * np.array([0.01, -0.008, 0.0])
    return go, body, trans


def _frame(rng: np.random.Generator, size: tuple[int, int], verts_c: np.ndarray, faces: np.ndarray,
           K: np.ndarray) -> np.ndarray:
    h, w = size
    small = rng.uniform(70, 190, (4, 4, 3)).astype(np.float32)
    img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    r = render_bodies([verts_c], faces, K, size, alone=False)
    m = r.instance == 1
    if m.any():
        d = r.depth[m]
        shade = 1 - 0.5 * (d - d.min()) / max(float(np.ptp(d)), 1e-6)
        img[m] = np.array([200.0, 90.0, 60.0], np.float32) * shade[:, None]
    return np.clip(img, 0, 255).astype(np.uint8)


def write_sequence(root: Path, spec: SampleSequence, seed: int, fits: dict, scale: float = SCALE) -> None:
    rng = np.random.default_rng(seed)
    model = standin_body_model("neutral", kid=False)
    n = spec.frames
    betas = rng.normal(0, 0.6, 10)
    go, body, trans = _motion(rng, n)
    with torch.no_grad():
        out = model(np.repeat(betas[None], n, 0), go, body, trans)
    joints_w, verts_w = out["joints"].double().numpy() * 1000, out["vertices"].double().numpy() * 1000  # mm
    name = sequence_name(spec.action, spec.subaction)
    cams = _cameras(spec.subject)
    neural = fits.setdefault(spec.subject, {})
    seq_fits = neural.setdefault(str(spec.action), {}).setdefault(str(spec.subaction), {})
    for k in range(n):
        seq_fits[str(k)] = {"pose": np.concatenate([go[k], body[k]]).tolist(), "shape": betas.tolist(),
                            "trans": trans[k].tolist()}
    s = root / spec.subject
    for cam_id in spec.cameras:
        cam = cams[cam_id]
        j32 = (joints_w[:, list(H36M32_FROM_SMPL)] - cam.C) @ cam.R.T  # camera frame, mm
        v_c = (verts_w - cam.C) @ cam.R.T / 1000
        d3 = s / "MyPoseFeatures" / "D3_Positions_mono" / f"{name}.{cam_id}.cdf"
        if spec.corrupt_cdf:
            d3.parent.mkdir(parents=True, exist_ok=True)
            d3.write_bytes(b"\xcd\xf3\x00\x01 truncated CDF")
        else:
            write_pose_cdf(d3, j32.reshape(n, 96))
        write_pose_cdf(s / "MyPoseFeatures" / "D2_Positions" / f"{name}.{cam_id}.cdf",
                       project_distorted(j32, cam).reshape(n, 64))
        nv = spec.video_frames or n
        size = spec.video_size or frame_size(cam_id, scale)
        K = frame_K(cam, cam_id, size)
        frames = [_frame(rng, size, v_c[min(k, n - 1)], model.faces, K) for k in range(nv)]
        video = s / "Videos" / f"{name}.{cam_id}.mp4"
        if spec.corrupt_video:
            video.parent.mkdir(parents=True, exist_ok=True)
            video.write_bytes(b"\x00\x00\x00\x18ftypmp42 not a whole video")
        else:
            write_video(video, frames)
        # MoSh: camera-aligned roots stored as R(go_cam) Rx(pi) (undone by the reader), every 5th frame, no transl
        go_c = Rotation.from_matrix(cam.R) * Rotation.from_rotvec(go)
        stored = (go_c * Rotation.from_euler("x", np.pi)).as_rotvec()
        mosh = root / "fits" / "mosh" / MOSH_FILE.format(subject=spec.subject, sequence=name,
                                                          index=CAMERAS.index(cam_id))
        mosh.parent.mkdir(parents=True, exist_ok=True)
        rows = np.arange(0, n, MOSH_STEP)
        with open(mosh, "wb") as f:
            pickle.dump({"new_poses": np.concatenate([stored[rows], body[rows]], 1), "betas": betas.copy()}, f,
                        protocol=2)


def write_sample(root: str | os.PathLike, *, bad_inputs: bool = False, seed: int = 0,
                 sequences: tuple[SampleSequence, ...] = SEQUENCES, scale: float = SCALE) -> Path:
    """Write the sample under ``root`` (``bad_inputs`` adds S5's broken sequences; ``scale`` sizes the videos'
    frames relative to the release's); returns root."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    write_metadata(root / "metadata.xml")
    fits: dict = {}
    specs = tuple(sequences) + (BAD_SEQUENCES if bad_inputs else ())
    for i, spec in enumerate(specs):
        write_sequence(root, spec, seed + 1000 * i, fits, scale)
    for s in sorted({spec.subject for spec in specs}):  # an _ALL file the converter must skip
        p = root / s / "MyPoseFeatures" / "D3_Positions_mono" / f"_ALL.{CAMERAS[0]}.cdf"
        p.write_bytes(b"_ALL sequences are skipped")
    folder = root / "fits" / "neuralannot"
    folder.mkdir(parents=True, exist_ok=True)
    for subject, data in fits.items():
        k = int(subject[1:])
        (folder / NEURALANNOT_SMPL.format(k=k)).write_text(json.dumps(data), encoding="utf-8")
        cams = {str(i + 1): {"R": c.R.tolist(), "t": (c.t * 1000).tolist(), "f": c.f.tolist(), "c": c.c.tolist()}
                for i, c in enumerate(_cameras(subject).values())}
        (folder / NEURALANNOT_CAMERA.format(k=k)).write_text(json.dumps(cams), encoding="utf-8")
    (root / "README.txt").write_text(
        "pmmd's Human3.6M-format sample: release layout and file kinds (MP4, CDF, XML), bodies from pmmd's stand-in "
        "body model (NOT SMPL).\nConvert it with the stand-in folder as --smpl-dir (pmmd-prepare h36m --sample does "
        "this).\n")
    return root
