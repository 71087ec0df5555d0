"""A small 3DPW-format dataset in the real release layout, made with pmmd's stand-in bodies (NOT SMPL).

``write_sample(root)`` writes ``sequenceFiles/{train,validation,test}/*.pkl`` (protocol-2 pickles with the
release's keys, dtypes and shapes) and ``imageFiles/<sequence>/image_%05d.jpg``. Everything world-frame is made
by an independent path: the gendered stand-in's world-frame forward gives ``jointPositions``, and the cam
poses are applied to its *points* (never to its parameters) to render the images and project ``poses2d``.
The converter, in contrast, transforms the parameters, so the two meet only if the conversion is exact.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from pmmd.body import standin_body_model
from pmmd.io import atomic_open
from pmmd.render import render_bodies

from pmmd.converters.pw3d.reader import PIXEL_OFFSET, coco18_regressor, image_path

SHOT_NOISE_PX = 0.5  # pixel noise of the stand-in "OpenPose" detections
COLOURS = ((200, 80, 60), (60, 120, 210), (90, 170, 80))


@dataclass
class SampleSequence:
    split: str
    name: str
    size: tuple[int, int]  # (H, W)
    frames: int
    genders: tuple[str, ...]  # 'm' / 'f' per actor
    long_betas: tuple[int, ...] = ()  # actors whose betas are stored zero-padded to 300 values
    campose_invalid: tuple[tuple[int, int], ...] = ()  # (actor, frame) with campose_valid = 0
    no_poses2d: tuple[tuple[int, int], ...] = ()  # (actor, frame) with all-zero poses2d
    behind_camera: tuple[tuple[int, int], ...] = ()  # (actor, frame) placed behind the camera
    nan_poses: tuple[tuple[int, int], ...] = ()  # (actor, frame) with NaN in poses
    missing_images: tuple[int, ...] = ()
    unreadable_images: tuple[int, ...] = ()


SEQUENCES = (
    SampleSequence("train", "courtyard_sample_00", (960, 540), 6, ("m", "f"), long_betas=(1,),
                   campose_invalid=((1, 2),), no_poses2d=((0, 4),)),
    SampleSequence("train", "outdoors_sample_01", (540, 960), 4, ("f",), no_poses2d=((0, 1),),
                   campose_invalid=((0, 1), (0, 3))),
    SampleSequence("validation", "outdoors_sample_00", (540, 960), 3, ("f",)),
    SampleSequence("test", "downtown_sample_00", (960, 540), 4, ("f", "m"), campose_invalid=((0, 3),),
                   no_poses2d=((1, 1),)),
)
BAD_SEQUENCE = SampleSequence("train", "zz_bad_inputs_00", (960, 540), 6, ("m", "f"), missing_images=(1,),
                              unreadable_images=(2,), nan_poses=((0, 3),), behind_camera=((1, 4),))


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World -> camera (4, 4) of an OpenCV camera at ``centre`` looking at ``target``, world y up."""
    z = target - centre
    z /= np.linalg.norm(z)
    y = -(np.array([0.0, 1.0, 0.0]) - z[1] * z)
    y /= np.linalg.norm(y)
    R = np.stack([np.cross(y, z), y, z])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ centre
    return T


def _motion(rng: np.random.Generator, n: int, a: int, num_actors: int) -> tuple[np.ndarray, np.ndarray]:
    """World-frame poses (n, 72) and trans (n, 3) of actor ``a``: walking across, facing the camera."""
    k = np.arange(n)[:, None]
    start = np.array([(a - (num_actors - 1) / 2) * 1.1, 1.0, 4.0 + 1.5 * a])
    trans = start + k * np.array([0.025 * (1 - 2 * (a % 2)), 0.0, -0.01]) + rng.normal(0, 0.004, (n, 3))
    heading = np.pi + rng.uniform(-0.5, 0.5) + 0.02 * k[:, 0]
    go = Rotation.from_euler("y", heading[:, None]).as_rotvec()
    body = rng.normal(0, 0.06, (1, 69)) + rng.normal(0, 0.02, (n, 69))
    swing = 0.35 * np.sin(0.6 * k[:, 0] + a)
    for j, s in ((1, 1), (2, -1), (16, 0.5), (17, -0.5)):  # hips and shoulders swing opposite
        body[:, 3 * (j - 1)] += s * swing
    body[:, 3 * (4 - 1)] += np.clip(swing, 0, None) * 0.8  # knees bend forward only
    body[:, 3 * (5 - 1)] += np.clip(-swing, 0, None) * 0.8
    body[:, 3 * (16 - 1) + 2] -= 1.1  # arms down from the T-pose
    body[:, 3 * (17 - 1) + 2] += 1.1
    return np.concatenate([go, body], 1), trans


def _detections(rng: np.random.Generator, joints_c: np.ndarray, K_file: np.ndarray, size: tuple[int, int]
                ) -> np.ndarray:
    """OpenPose-like (3, 18) of camera-frame smplx joints (45, 3): projected, noisy, some joints missed."""
    h, w = size
    coco = coco18_regressor(joints_c.shape[0]) @ joints_c
    K = K_file.copy()
    K[:2, 2] += PIXEL_OFFSET  # project in pmmd's convention, store in 3DPW's (pixel centres at integers)
    uv = (coco @ K.T)[:, :2] / coco[:, 2:3] - PIXEL_OFFSET + rng.normal(0, SHOT_NOISE_PX, (18, 2))
    conf = rng.uniform(0.45, 0.95, 18)
    keep = (coco[:, 2] > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    keep &= rng.random(18) > 0.1
    out = np.zeros((18, 3))
    if keep.sum() >= 6:  # the release stores zeros when fewer than 6 joints were detected
        out[keep] = np.column_stack([uv, conf])[keep]
    return out.T


def _image(rng: np.random.Generator, size: tuple[int, int], verts: list[np.ndarray], faces: np.ndarray,
           K: np.ndarray) -> np.ndarray:
    """BGR image: a smooth textured background with the bodies shaded by depth."""
    h, w = size
    small = rng.uniform(60, 200, (max(2, h // 48), max(2, w // 48), 3)).astype(np.float32)
    img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) + rng.normal(0, 5, (h, w, 3)).astype(np.float32)
    if verts:
        r = render_bodies(verts, faces, K, size, alone=False)
        for k in range(len(verts)):
            m = r.instance == k + 1
            if m.any():
                d = r.depth[m]
                shade = 1.0 - 0.5 * (d - d.min()) / max(float(np.ptp(d)), 1e-6)
                img[m] = np.asarray(COLOURS[k % len(COLOURS)], np.float32)[None] * shade[:, None]
    return np.clip(img, 0, 255).astype(np.uint8)


def _write_pickle(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as f:
        pickle.dump(data, f, protocol=2)  # readable by Python 2, as the release's files


def write_sequence(root: Path, spec: SampleSequence, seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = spec.size
    n, a_n = spec.frames, len(spec.genders)
    fx = 1.8165 * min(h, w)  # 3DPW's focal relative to the short side (1961.85 px for 1080 px)
    K_file = np.array([[fx, 0.0, w / 2.0], [0.0, fx * 1.0038, h / 2.0], [0.0, 0.0, 1.0]])
    models = {g: standin_body_model({"m": "male", "f": "female"}[g], kid=False) for g in set(spec.genders)}
    faces = next(iter(models.values())).faces

    betas = [rng.normal(0, 0.7, 10) for _ in range(a_n)]
    motion = [_motion(rng, n, a, a_n) for a in range(a_n)]
    poses = [m[0] for m in motion]
    trans = [m[1] for m in motion]
    target = np.mean(trans, 0) + np.array([0.0, -0.3, 0.0])
    cams = np.stack([_look_at(np.array([0.1 * np.sin(0.3 * k), 1.45, -0.02 * k]) + rng.normal(0, 0.01, 3),
                              target[k] + rng.normal(0, 0.05, 3)) for k in range(n)])
    for a, k in spec.behind_camera:
        R, c = cams[k][:3, :3], -cams[k][:3, :3].T @ cams[k][:3, 3]
        trans[a][k] = c - 2.5 * R[2] + np.array([0.0, -0.4, 0.0])  # 2.5 m behind the lens

    joints, verts = [], []
    for a, g in enumerate(spec.genders):
        with torch.no_grad():
            out = models[g](np.repeat(betas[a][None], n, 0), poses[a][:, :3], poses[a][:, 3:], trans[a])
        joints.append(out["joints"].double().numpy())  # world frame (n, 45, 3)
        verts.append(out["vertices"].double().numpy())

    poses2d, images = [np.zeros((n, 3, 18)) for _ in range(a_n)], []
    K_pmmd = K_file.copy()
    K_pmmd[:2, 2] += PIXEL_OFFSET
    for k in range(n):
        R, t = cams[k][:3, :3], cams[k][:3, 3]
        vc = [verts[a][k] @ R.T + t for a in range(a_n)]
        for a in range(a_n):
            if (a, k) not in spec.no_poses2d:
                poses2d[a][k] = _detections(rng, joints[a][k] @ R.T + t, K_file, spec.size)
        images.append(_image(rng, spec.size, [v for v in vc if v[:, 2].min() > 0], faces, K_pmmd))

    campose_valid = [np.ones(n, np.uint8) for _ in range(a_n)]
    for a, k in spec.campose_invalid:
        campose_valid[a][k] = 0
    for a, k in spec.nan_poses:
        poses[a][k, 5] = np.nan
    data = {
        "sequence": spec.name,
        "genders": list(spec.genders),
        "betas": [np.concatenate([b, np.zeros(290)]) if a in spec.long_betas else b for a, b in enumerate(betas)],
        "poses": poses,
        "trans": trans,
        "poses_60Hz": [np.repeat(p, 2, 0) for p in poses],  # placeholders with the release's shapes
        "trans_60Hz": [np.repeat(t, 2, 0) for t in trans],
        "betas_clothed": [b.copy() for b in betas],
        "v_template_clothed": [models[g].smpl.v_template.double().numpy().copy() for g in spec.genders],
        "texture_maps": [],
        "poses2d": poses2d,
        "jointPositions": [j[:, :24].reshape(n, 72) for j in joints],
        "cam_poses": cams,
        "campose_valid": campose_valid,
        "cam_intrinsics": K_file,
        "img_frame_ids": (2 * np.arange(n)).astype(np.uint16),
    }
    _write_pickle(root / "sequenceFiles" / spec.split / f"{spec.name}.pkl", data)
    for k, img in enumerate(images):
        p = root / image_path(spec.name, k)
        p.parent.mkdir(parents=True, exist_ok=True)
        if k in spec.missing_images:
            continue
        if k in spec.unreadable_images:
            p.write_bytes(b"\xff\xd8\xff\xe0 not a complete JPEG")
            continue
        cv2.imwrite(str(p), img, [cv2.IMWRITE_JPEG_QUALITY, 90])


def write_sample(root: str | os.PathLike, *, bad_inputs: bool = False, seed: int = 0,
                 sequences: tuple[SampleSequence, ...] = SEQUENCES) -> Path:
    """Write the sample under ``root`` (``bad_inputs`` adds a train sequence of broken frames); returns root."""
    root = Path(root)
    specs = tuple(sequences) + ((BAD_SEQUENCE,) if bad_inputs else ())
    for i, spec in enumerate(specs):
        write_sequence(root, spec, seed + 1000 * i)
    (root / "README.txt").write_text(
        "pmmd's 3DPW-format sample: release layout and keys, bodies from pmmd's stand-in body model (NOT SMPL).\n"
        "Convert it with the stand-in folder as --smpl-dir (pmmd-prepare 3dpw --sample does this).\n")
    return root
