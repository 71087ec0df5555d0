"""MS-COCO person keypoints with EFT and CLIFF pseudo-GT, in their release formats (datasets/coco.md).

* COCO: ``annotations/person_keypoints_<split>.json`` (read with pycocotools), images ``<split>/<file_name>``.
* CLIFF: ``cliffGT_v1/coco2014part_cliffGT.npz``, one row per person: ``imgname``, ``center``, ``scale``, ``part``,
  ``annot_id``, ``pose`` (72 axis-angle), ``shape`` (10), ``has_smpl``, ``global_t``, ``focal_l``, ``S``.
* EFT: ``COCO2014-*.json`` = ``{"ver": ..., "data": [...]}``, per person ``parm_pose`` (24, 3, 3) rotation matrices,
  ``parm_shape`` (10), ``parm_cam`` (s, tx, ty) weak perspective on the 224 crop, ``bbox_scale``, ``bbox_center``,
  ``annotId``, ``imageName`` (basename), ``joint_validity_openpose18``, ``smpltype``.

Pixel conventions (pmmd: pixel centres at c + 0.5): COCO keypoints are pixel indices (detectron2's reading), so
they get +0.5; COCO boxes are continuous and are used as they are. CLIFF renders ``global_t`` as smplx ``transl``
with focal ``focal_l`` and principal point (W // 2, H // 2) (integer division) in pyrender, whose image plane is
continuous (corner convention), so K = [[focal_l, 0, W // 2], [0, focal_l, H // 2], [0, 0, 1]] reproduces it.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

SPLITS = ("train2014", "val2014", "train2017", "val2017")
KEYPOINT_PIXEL_OFFSET = 0.5  # COCO keypoints are pixel indices; pmmd puts pixel centres at c + 0.5
NUM_KEYPOINTS = 17
# smplx SMPL output joints (24 kinematic + 21 landmarks) that stand for COCO's 17 keypoints: nose, l/r eye, l/r ear
# (landmarks 24-28), shoulders, elbows, wrists, hips, knees, ankles (kinematic joints).
SMPL45_TO_COCO17 = np.array([24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8])
# COCO keypoint i -> slot of the SPIN 24-joint order CLIFF's ``part`` uses [nkolot/SPIN datasets/preprocess/coco.py].
COCO17_TO_SPIN24 = np.array([19, 20, 21, 22, 23, 9, 8, 10, 7, 11, 6, 3, 2, 4, 1, 5, 0])
CLIFF_KEYS = ("imgname", "center", "scale", "part", "annot_id", "pose", "shape", "has_smpl", "global_t", "focal_l",
              "S")
CLIFF_SHAPES = {"center": (2,), "scale": (), "part": (24, 3), "pose": (72,), "shape": (10,), "has_smpl": (),
                "global_t": (3,), "focal_l": (), "S": (24, 4)}
EFT_KEYS = ("parm_pose", "parm_shape", "parm_cam", "bbox_scale", "bbox_center", "imageName")
EFT_CROP = 224  # EFT's weak-perspective camera is for a 224 x 224 crop of side 200 * bbox_scale


class CocoFormatError(ValueError):
    """An input file that is not in its release format; the message names the file and what is wrong."""


def annotation_file(root: str | os.PathLike, split: str) -> Path:
    return Path(root) / "annotations" / f"person_keypoints_{split}.json"


def image_path(split: str, file_name: str) -> str:
    """Image path relative to the COCO root: ``<split>/<file_name>``."""
    return f"{split}/{file_name}"


def image_id_from_name(name: str) -> int | None:
    """COCO image id from a 2014 or 2017 file name (its 12-digit number), e.g. EFT's ``imageName`` or CLIFF's
    ``imgname``; None if the name holds none."""
    m = re.search(r"(\d{12})\.jpg$", str(name))
    return int(m.group(1)) if m else None


def principal_point(width: int, height: int) -> tuple[int, int]:
    """CLIFF's principal point: (W // 2, H // 2), integer division [CLIFF/common/renderer_pyrd.py]."""
    return width // 2, height // 2


def cliff_focal(width: int, height: int) -> float:
    """CLIFF's focal length for an image: sqrt(W^2 + H^2) [CLIFF/README.MD, common/utils.py]."""
    return float(np.hypot(width, height))


def intrinsics(width: int, height: int, focal: float) -> np.ndarray:
    cx, cy = principal_point(width, height)
    return np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])


def crop_to_full(cam: np.ndarray, center: np.ndarray, box: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Full-image smplx ``transl`` (N, 3) of weak-perspective crop cameras (N, 3) = (s, tx, ty) for square crops of
    side ``box`` (N,) px centred at ``center`` (N, 2, stored pixels), under intrinsics K: CLIFF's ``cam_crop2full``
    (tz = 2f / (b s), t_xy = t + 2 (c - p) / (b s)) with the principal point p of K (CLIFF's formula has W / 2)."""
    cam, center, box = np.asarray(cam, float), np.asarray(center, float), np.asarray(box, float)
    bs = box * cam[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        tz = 2.0 * K[0, 0] / bs
        tx = cam[:, 1] + 2.0 * (center[:, 0] - K[0, 2]) / bs
        ty = cam[:, 2] + 2.0 * (center[:, 1] - K[1, 2]) / bs
    return np.stack([tx, ty, tz], 1)


def _quiet(fn, *a):
    """Call a pycocotools function without its progress prints."""
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*a)


def load_coco(path: str | os.PathLike):
    """The keypoint annotation file as a ``pycocotools.coco.COCO``, checked for the fields the converter reads."""
    from pycocotools.coco import COCO

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"COCO annotation file not found: {p}")
    try:
        data = json.loads(p.read_bytes())
    except (ValueError, UnicodeDecodeError) as e:
        raise CocoFormatError(f"{p}: not valid JSON ({str(e)[:120]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("images"), list) \
            or not isinstance(data.get("annotations"), list):
        raise CocoFormatError(f"{p}: not a COCO annotation file (needs lists 'images' and 'annotations')")
    for i, im in enumerate(data["images"]):
        if not isinstance(im, dict) or not {"id", "file_name", "height", "width"} <= set(im):
            raise CocoFormatError(f"{p}: images[{i}] lacks id / file_name / height / width")
    ids = {im["id"] for im in data["images"]}
    for i, a in enumerate(data["annotations"]):
        if not isinstance(a, dict) or not {"id", "image_id", "bbox", "iscrowd"} <= set(a):
            raise CocoFormatError(f"{p}: annotations[{i}] lacks id / image_id / bbox / iscrowd")
        if a["image_id"] not in ids:
            raise CocoFormatError(f"{p}: annotations[{i}] (id {a['id']}) names image {a['image_id']}, not in images")
        b = np.asarray(a["bbox"], dtype=float) if isinstance(a["bbox"], list) else np.zeros(0)
        if b.shape != (4,) or not np.isfinite(b).all():
            raise CocoFormatError(f"{p}: annotations[{i}] (id {a['id']}): bbox is not [x, y, w, h]")
        kp = a.get("keypoints", [0] * 3 * NUM_KEYPOINTS)
        if not a["iscrowd"] and (not isinstance(kp, list) or len(kp) != 3 * NUM_KEYPOINTS):
            raise CocoFormatError(f"{p}: annotations[{i}] (id {a['id']}): keypoints is not 17 x (x, y, v)")
    coco = COCO()
    coco.dataset = data
    _quiet(coco.createIndex)
    return coco


def keypoints(ann: dict[str, Any]) -> np.ndarray:
    """(17, 3) float64 keypoints of an annotation in pmmd pixels (x + 0.5, y + 0.5) with confidence 1 where labelled
    (v = 1 occluded or 2 visible, as SPIN) and 0 (and x = y = 0) where not (v = 0)."""
    kp = np.asarray(ann.get("keypoints") or np.zeros(3 * NUM_KEYPOINTS), float).reshape(NUM_KEYPOINTS, 3)
    lab = kp[:, 2] > 0
    out = np.zeros((NUM_KEYPOINTS, 3))
    out[lab, :2] = kp[lab, :2] + KEYPOINT_PIXEL_OFFSET
    out[lab, 2] = 1.0
    return out


def bbox_xyxy(ann: dict[str, Any]) -> np.ndarray:
    x, y, w, h = (float(v) for v in ann["bbox"])
    return np.array([x, y, x + w, y + h])


# ---------------------------------------------------------------------------------------------- pseudo-GT
@dataclass
class Fits:
    """N pseudo-GT fits in one layout: camera-frame SMPL where the source gives it (CLIFF) or the weak-perspective
    crop camera (EFT), each with the annotation id (or -1) and image id (or -1) it names."""

    source: str  # 'cliff' / 'eft'
    file: str
    annot_id: np.ndarray  # (N,) int64, -1 = none given
    image_id: np.ndarray  # (N,) int64, -1 = not a COCO name
    imgname: list[str]
    center: np.ndarray  # (N, 2) bbox centre, the source's pixels
    box: np.ndarray  # (N,) square box side px (200 * scale)
    global_orient: np.ndarray  # (N, 3)
    body_pose: np.ndarray  # (N, 69)
    betas: np.ndarray  # (N, 10)
    transl: np.ndarray | None  # (N, 3) CLIFF global_t
    focal: np.ndarray | None  # (N,) CLIFF focal_l
    cam: np.ndarray | None  # (N, 3) EFT parm_cam

    def __len__(self) -> int:
        return len(self.annot_id)

    def finite(self) -> np.ndarray:
        """(N,) every parameter (and camera) finite."""
        parts = [self.global_orient, self.body_pose, self.betas, self.center, self.box[:, None]]
        parts += [x if x.ndim == 2 else x[:, None] for x in (self.transl, self.focal, self.cam) if x is not None]
        return np.isfinite(np.concatenate(parts, 1)).all(1)


def _names(arr: np.ndarray) -> list[str]:
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in np.asarray(arr).tolist()]


def load_cliff(path: str | os.PathLike) -> Fits:
    """A CLIFF pseudo-GT NPZ; CocoFormatError naming the key for a missing key or a wrong shape."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"CLIFF file not found: {p}")
    try:
        z = np.load(p, allow_pickle=False)
        data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise CocoFormatError(f"{p}: not a readable NPZ ({str(e)[:120]})") from None
    need = [k for k in CLIFF_KEYS if k not in data and k != "annot_id"]
    if need:
        raise CocoFormatError(f"{p}: lacks the CLIFF keys {need} (has {sorted(data)})")
    n = len(data["imgname"])
    for k, shape in CLIFF_SHAPES.items():
        if data[k].shape != (n,) + shape:
            raise CocoFormatError(f"{p}: '{k}' has shape {data[k].shape}, expected {(n,) + shape}")
        if not np.issubdtype(data[k].dtype, np.number) and data[k].dtype != bool:
            raise CocoFormatError(f"{p}: '{k}' is {data[k].dtype}, not numeric")
    names = _names(data["imgname"])
    aid = np.asarray(data["annot_id"], np.int64).reshape(n) if "annot_id" in data else np.full(n, -1, np.int64)
    pose = data["pose"].astype(np.float64)
    return Fits("cliff", str(p), aid, np.array([image_id_from_name(s) or -1 for s in names], np.int64), names,
                data["center"].astype(np.float64), 200.0 * data["scale"].astype(np.float64), pose[:, :3], pose[:, 3:],
                data["shape"].astype(np.float64), data["global_t"].astype(np.float64),
                data["focal_l"].astype(np.float64), None)


def rotmat_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle (NaN where not finite)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    out = np.full(R.shape[:-2] + (3,), np.nan)
    ok = np.isfinite(R).all((-1, -2))
    if ok.any():
        out[ok] = Rotation.from_matrix(R[ok]).as_rotvec()
    return out


def _eft_array(p: Path, i: int, e: dict, key: str, shape: tuple) -> np.ndarray:
    try:
        v = np.asarray(e[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise CocoFormatError(f"{p}: data[{i}]['{key}'] is not numeric") from None
    if v.size != int(np.prod(shape)):
        raise CocoFormatError(f"{p}: data[{i}]['{key}'] has {v.size} values, expected shape {shape}")
    return v.reshape(shape)


def load_eft(path: str | os.PathLike) -> Fits:
    """An EFT fitting JSON; CocoFormatError naming the entry and key that is not in the release format."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"EFT file not found: {p}")
    try:
        doc = json.loads(p.read_bytes())
    except (ValueError, UnicodeDecodeError) as e:
        raise CocoFormatError(f"{p}: not valid JSON ({str(e)[:120]})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("data"), list):
        raise CocoFormatError(f"{p}: not an EFT file (needs {{'ver': ..., 'data': [...]}})")
    rows = doc["data"]
    n = len(rows)
    rot, shape, cam = np.zeros((n, 24, 3, 3)), np.zeros((n, 10)), np.zeros((n, 3))
    center, scale, aid, names = np.zeros((n, 2)), np.zeros(n), np.full(n, -1, np.int64), []
    for i, e in enumerate(rows):
        if not isinstance(e, dict) or any(k not in e for k in EFT_KEYS):
            raise CocoFormatError(f"{p}: data[{i}] lacks {[k for k in EFT_KEYS if not isinstance(e, dict) or k not in e]}")
        if str(e.get("smpltype", "smpl")) != "smpl":
            raise CocoFormatError(f"{p}: data[{i}] smpltype {e['smpltype']!r}; pmmd reads SMPL fits only")
        rot[i] = _eft_array(p, i, e, "parm_pose", (24, 3, 3))
        shape[i] = _eft_array(p, i, e, "parm_shape", (10,))
        cam[i] = _eft_array(p, i, e, "parm_cam", (3,))
        center[i] = _eft_array(p, i, e, "bbox_center", (2,))
        scale[i] = _eft_array(p, i, e, "bbox_scale", (1,))[0]
        if e.get("annotId") is not None:
            aid[i] = int(e["annotId"])
        names.append(str(e["imageName"]))
    aa = rotmat_to_axis_angle(rot)
    return Fits("eft", str(p), aid, np.array([image_id_from_name(s) or -1 for s in names], np.int64), names, center,
                200.0 * scale, aa[:, 0], aa[:, 1:].reshape(n, 69), shape, None, None, cam)
