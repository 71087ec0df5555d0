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
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from pmmd.converters.files import read_json
from pmmd.converters.pseudo_gt import Fits, Persons, PseudoGtFormatError, integer_id, load_cliff, load_eft

SPLITS = ("train2014", "val2014", "train2017", "val2017")
KEYPOINT_PIXEL_OFFSET = 0.5  # COCO keypoints are pixel indices; pmmd puts pixel centres at c + 0.5
NUM_KEYPOINTS = 17
# smplx SMPL output joints (24 kinematic + 21 landmarks) that stand for COCO's 17 keypoints: nose, l/r eye, l/r ear
# (landmarks 24-28), shoulders, elbows, wrists, hips, knees, ankles (kinematic joints).
SMPL45_TO_COCO17 = np.array([24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8])
# COCO keypoint i -> slot of the SPIN 24-joint order CLIFF's ``part`` uses [nkolot/SPIN datasets/preprocess/coco.py].
COCO17_TO_SPIN24 = np.array([19, 20, 21, 22, 23, 9, 8, 10, 7, 11, 6, 3, 2, 4, 1, 5, 0])


CocoFormatError = PseudoGtFormatError  # an input file not in its release format; the message names file and entry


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


def _quiet(fn, *a):
    """Call a pycocotools function without its progress prints."""
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*a)


def _numbers(value: Any) -> np.ndarray | None:
    """A JSON list of numbers (not bools) as float64, else None."""
    if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        return None
    return np.asarray(value, dtype=float)


def load_coco(path: str | os.PathLike):
    """The keypoint annotation file as a ``pycocotools.coco.COCO``, checked for the fields the converter reads."""
    from pycocotools.coco import COCO

    p = Path(path)
    data = read_json(p, "COCO annotation file", CocoFormatError)
    if not isinstance(data, dict) or not isinstance(data.get("images"), list) \
            or not isinstance(data.get("annotations"), list):
        raise CocoFormatError(f"{p}: not a COCO annotation file (needs lists 'images' and 'annotations')")
    for i, im in enumerate(data["images"]):
        if not isinstance(im, dict) or not {"id", "file_name", "height", "width"} <= set(im):
            raise CocoFormatError(f"{p}: images[{i}] lacks id / file_name / height / width")
        integer_id(im["id"], f"{p}: images[{i}]['id']")
        if not isinstance(im["file_name"], str):
            raise CocoFormatError(f"{p}: images[{i}]['file_name'] is {str(im['file_name'])[:40]!r}, not a file name")
    ids = {im["id"] for im in data["images"]}
    for i, a in enumerate(data["annotations"]):
        if not isinstance(a, dict) or not {"id", "image_id", "bbox", "iscrowd"} <= set(a):
            raise CocoFormatError(f"{p}: annotations[{i}] lacks id / image_id / bbox / iscrowd")
        aid = integer_id(a["id"], f"{p}: annotations[{i}]['id']")
        if integer_id(a["image_id"], f"{p}: annotations[{i}]['image_id']") not in ids:
            raise CocoFormatError(f"{p}: annotations[{i}] (id {aid}) names image {a['image_id']}, not in images")
        b = _numbers(a["bbox"])
        if b is None or b.shape != (4,) or not np.isfinite(b).all() or (b[2:] < 0).any():
            raise CocoFormatError(f"{p}: annotations[{i}] (id {aid}): bbox {str(a['bbox'])[:60]} is not "
                                  "[x, y, w, h] with w, h >= 0")
        kp = a.get("keypoints", [0] * 3 * NUM_KEYPOINTS)
        if not a["iscrowd"]:
            k = _numbers(kp)
            if k is None or k.shape != (3 * NUM_KEYPOINTS,) or not np.isfinite(k).all():
                raise CocoFormatError(f"{p}: annotations[{i}] (id {aid}): keypoints is not 17 x (x, y, v) of "
                                      "finite numbers")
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


def keypoint_centre(ann: dict[str, Any]) -> np.ndarray:
    """Mean of the labelled keypoints (the box centre where none is labelled): where the matcher looks."""
    kp = keypoints(ann)
    lab = kp[:, 2] > 0
    if lab.any():
        return kp[lab, :2].mean(0)
    b = bbox_xyxy(ann)
    return (b[:2] + b[2:]) / 2


def persons(coco) -> Persons:
    """The annotations as the pseudo-GT matcher sees them (image key = COCO image id)."""
    return Persons.build([(int(a["id"]), int(a["image_id"]), keypoint_centre(a), bool(a["iscrowd"]))
                          for a in coco.dataset["annotations"]])


def load_fits(cliff: str | None, eft: tuple[str, ...]) -> dict[str, list[Fits]]:
    """CLIFF and EFT files keyed by COCO image id (the 12-digit number of their 2014 names)."""
    return {"cliff": [load_cliff(cliff, image_id_from_name)] if cliff else [],
            "eft": [load_eft(p, image_id_from_name) for p in eft]}


