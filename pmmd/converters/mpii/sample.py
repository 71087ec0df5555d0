"""A tiny MPII-format dataset with EFT and CLIFF pseudo-GT in their release formats, made with pmmd's stand-in
bodies (NOT SMPL).

``write_sample(root)`` writes ``images/%09d.jpg``, ``annot/train.h5`` (pose-hg-train's keys and dtypes: float64
arrays, ``imgname`` ``|S13``, MATLAB **1-based** integer joint coordinates, (0, 0) where a joint is not annotated),
``eft/MPII_ver01.json`` (no ``annotId``, as EFT's MPII file) and ``cliffGT_v1/mpii_cliffGT.npz`` (no ``annot_id``,
COCO-only). Joints are the stand-in's projected with CLIFF's camera, stored 1-based and rounded like MPII's.

Image 1 (360 x 270): rows 0 (CLIFF fit), 1 (EFT fit), 2 (no fit: 2D only); image 2 (270 x 360): rows 3 (CLIFF and
EFT), 4 (4 joints annotated, no fit: an ignore region).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from pmmd.body import standin_body_model
from pmmd.converters import pseudo_gt
from pmmd.converters.coco.sample import _body, pose
from pmmd.converters.mpii import reader
from pmmd.converters.pw3d.sample import _image as shaded_image

# model joints standing in for MPII's pelvis, thorax, upper neck (SMPL pelvis, spine3, neck); head top below
_EXTRA = {6: 0, 7: 9, 8: 12}
IMAGES = ((15601864, (270, 360), (("cliff", (-0.9, 4.4)), ("eft", (0.3, 5.2)), ("2d", (1.3, 6.0)))),
          (60111501, (360, 270), (("both", (-0.1, 3.8)), ("few", (0.6, 6.5)))))


def _mpii_joints(joints: np.ndarray, verts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(16, 2) pmmd pixels of the stand-in's MPII joints (head top: the topmost vertex above the head joint)."""
    pts = np.zeros((16, 3))
    for m, s in enumerate(reader.SMPL45_TO_MPII16):
        if s >= 0:
            pts[m] = joints[s]
    for m, s in _EXTRA.items():
        pts[m] = joints[s]
    head = verts[np.linalg.norm(verts[:, [0, 2]] - joints[15, [0, 2]], axis=1) < 0.05]
    pts[9] = head[np.argmin(head[:, 1])]  # camera y points down: the smallest y is the top
    return (pts @ K.T)[:, :2] / pts[:, 2:]


def write_sample(root: str | os.PathLike, seed: int = 0) -> dict[str, Path]:
    """Write the sample under ``root``; returns the paths of root, the h5, the EFT JSON and the CLIFF NPZ."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    model = standin_body_model("neutral", kid=False)
    rows: dict[str, list] = {k: [] for k in ("center", "imgname", "index", "normalize", "part", "person", "scale",
                                             "torsoangle", "visible")}
    eft, cliff = [], []
    for idx, (iid, (h, w), persons) in enumerate(IMAGES):
        name = f"{iid:09d}.jpg"
        K = pseudo_gt.intrinsics(w, h, pseudo_gt.cliff_focal(w, h))
        verts = []
        for person, (kind, (x, z)) in enumerate(persons):
            b = _body(rng, x, z)
            v, j = pose(model, b)
            verts.append(v)
            uv = _mpii_joints(j, v, K) + rng.normal(0, 0.7, (16, 2))
            part = np.round(uv - reader.MATLAB_TO_PMMD)  # MATLAB 1-based integers
            keep = (part[:, 0] >= 1) & (part[:, 0] <= w) & (part[:, 1] >= 1) & (part[:, 1] <= h)
            if kind == "few":
                keep &= np.arange(16) < 4
            part[~keep] = 0
            vis = keep & (rng.random(16) > 0.15)
            lo, hi = uv[keep].min(0), uv[keep].max(0)
            # objpos, 1-based, not the exact centre
            centre = (lo + hi) / 2 - reader.MATLAB_TO_PMMD + rng.normal(0, 2, 2)
            scale = float((hi - lo).max()) / 200
            for k, val in (("center", centre), ("imgname", name.encode()), ("index", float(idx)),
                           ("normalize", 0.6 * 200 * scale), ("part", part), ("person", float(person)),
                           ("scale", scale), ("torsoangle", 0.0), ("visible", vis.astype(float))):
                rows[k].append(val)
            if kind in ("cliff", "both"):
                cliff.append({"imgname": f"images/{name}", "center": centre, "scale": 1.2 * scale,
                              "part": _spin24(part, keep), "pose": np.concatenate([b["global_orient"],
                                                                                   b["body_pose"]]),
                              "shape": b["betas"], "has_smpl": 1.0, "global_t": b["transl"],
                              "focal_l": pseudo_gt.cliff_focal(w, h), "S": np.zeros((24, 4))})
            if kind in ("eft", "both"):
                eft.append(_eft_row(name, centre, 1.2 * scale, b, K, part, keep))
        img = shaded_image(rng, (h, w), verts, model.faces, K)
        (root / "images").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "images" / name), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    paths = {"root": root, "annot": reader.annotation_file(root, "train"), "eft": root / "eft" / "MPII_ver01.json",
             "cliff": root / "cliffGT_v1" / "mpii_cliffGT.npz"}
    for k in ("annot", "eft", "cliff"):
        paths[k].parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(paths["annot"], "w") as f:
        f.attrs["name"] = "mpii"
        for k, v in rows.items():
            f[k] = np.array(v, dtype="S13" if k == "imgname" else np.float64)
    paths["eft"].write_text(json.dumps({"ver": 0.1, "data": eft}), encoding="utf-8")
    np.savez(paths["cliff"], **{k: np.array([r[k] for r in cliff]) for k in pseudo_gt.CLIFF_KEYS if k != "annot_id"})
    (root / "README.txt").write_text(
        "pmmd's MPII-format sample (pose-hg-train train.h5, EFT, CLIFF): bodies from pmmd's stand-in body model "
        "(NOT SMPL).\nConvert it with the stand-in folder as --smpl-dir (pmmd-prepare mpii --sample does this).\n")
    return paths


def _spin24(part: np.ndarray, keep: np.ndarray) -> np.ndarray:
    out = np.zeros((24, 3))
    out[reader.MPII16_TO_SPIN24, :2] = part
    out[reader.MPII16_TO_SPIN24, 2] = keep.astype(float)
    return out


def _eft_row(name: str, centre: np.ndarray, scale: float, b: dict, K: np.ndarray, part, keep) -> dict:
    bs = 200 * scale
    c = centre + reader.MATLAB_TO_PMMD  # the crop centre in pmmd pixels, as the converter reads it
    s = 2 * K[0, 0] / (bs * b["transl"][2])  # inverse of pseudo_gt.crop_to_full
    t = b["transl"][:2] - 2 * (c - K[:2, 2]) / (bs * s)
    rot = Rotation.from_rotvec(np.concatenate([b["global_orient"], b["body_pose"]]).reshape(24, 3)).as_matrix()
    gt49 = np.zeros((49, 3))
    gt49[25:] = _spin24(part, keep)
    return {"parm_pose": rot.tolist(), "parm_shape": b["betas"].tolist(), "parm_cam": [s, t[0], t[1]],
            "bbox_scale": scale, "bbox_center": centre.tolist(), "joint_validity_openpose18": [0] * 18,
            "smpltype": "smpl", "imageName": name, "gt_keypoint_2d": gt49.tolist()}
