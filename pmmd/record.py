"""The one record type that flows through pmmd: converter -> shard -> reader -> augmentation -> loader.

A record is a plain ``dict`` describing one image and every person in it. Image-level fields are
scalars or arrays; person-level fields carry a leading person axis ``P`` (``P`` may be 0).
Converters build records, :class:`pmmd.shards.ShardWriter` stores them, :class:`pmmd.shards.ShardDataset`
returns them, and augmentations transform them. :func:`validate_record` checks one.

Conventions (docs/conventions.md):
- camera frame is OpenCV's: x right, y down, z forward, metres;
- pixel coordinates are continuous with pixel ``(row r, col c)`` covering ``[c, c+1) x [r, r+1)``,
  so its centre is at ``(c + 0.5, r + 0.5)``; ``K`` maps camera points to these coordinates;
- SMPL parameters use smplx's names and are camera-frame; ``transl`` is smplx's ``transl`` and
  ``pelvis`` = J0(betas) + transl is the camera-frame pelvis (the paper's t_gt);
- ``betas`` always has 11 entries: adults use the first 10 and ``betas[10] = 0``; kids
  (``is_kid``) use all 11, the 11th weighting the mean-centred SMIL kid template exactly as
  smplx's ``age='kid'`` (0 = adult template, 1 = kid template).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

NUM_BETAS = 11
INSTANCE_UNLABELLED = 255  # instance-map id of a body that is in the image but not among the written persons
GENDERS = ("neutral", "male", "female")  # stored as int8 index into this tuple
#: target key of a step's GT bodies, posed earlier in that step (``maps: deferred``, :mod:`pmmd.augment.deferred`):
#: :meth:`pmmd.model.bodies.ModelBodies.ground_truth` reuses them instead of posing again
GT_KEY = "gt_body"
# Where a person's bbox_body comes from (int8 index): the projected mesh; the 2D joints grown by the converter's
# documented margin (no mesh); the dataset's own annotated box (no mesh, no usable joints).
BOX_SOURCES = ("mesh", "joints2d", "annotation")
# Provenance of a person's SMPL parameters (int8 index): "none" = the dataset's own ground truth or no SMPL at all
# (see has_smpl); the others name the public pseudo-GT fit the parameters come from.
PSEUDO_GT = ("none", "cliff", "eft", "neuralannot", "mosh", "spin")

AGORA_SUFFIX_720 = "_1280x720.png"  # an AGORA 1280 x 720 image's name (and source): the 3840 x 2160 stem + this
FRAME_DIGITS = 6  # a video frame's source: <video path>#<0-based frame index, zero-padded to 6 digits>
_FRAME_SOURCE = re.compile(r"(?P<video>.+)#(?P<frame>\d{%d,})" % FRAME_DIGITS)


def frame_source(video: str, frame: int) -> str:
    """The ``source`` of 0-based frame ``frame`` of ``video`` (its path relative to the dataset root), e.g.
    ``S1/Videos/Walking.54138969.mp4#000020``: zero-padded, so that a video's sources sort in frame order. Every
    converter that reads frames from a video names them so (docs/shard-format.md)."""
    return f"{video}#{int(frame):0{FRAME_DIGITS}d}"


def split_frame_source(source: str) -> tuple[str, int | None]:
    """(video, frame) of a :func:`frame_source`; (source, None) for any other source (an image file)."""
    m = _FRAME_SOURCE.fullmatch(source)
    return (m["video"], int(m["frame"])) if m else (source, None)


@dataclass(frozen=True)
class Field:
    name: str
    shape: tuple  # per-item shape; "J" / "J3" / "H" / "W" are symbolic
    dtype: str
    doc: str


IMAGE_FIELDS: tuple[Field, ...] = (
    Field("image", ("H", "W", 3), "uint8", "RGB image at the stored resolution"),
    Field("K", (3, 3), "float64", "intrinsics for the stored resolution (pixel-corner convention)"),
    Field("image_size", (2,), "int32", "(H, W) of the stored image"),
    Field("dataset", (), "str", "dataset name, e.g. 'agora'"),
    Field("split", (), "str", "split name, e.g. 'train'"),
    Field("source", (), "str", "source image path relative to the dataset root; a video frame: frame_source()"),
    Field("depth", ("H", "W"), "float32", "body-surface z-depth in metres, 0 = background"),
    Field("instance", ("H", "W"), "uint8",
          "0 = background, k + 1 = person k of this image, 255 = a body present but not written (rejected)"),
)

PERSON_FIELDS: tuple[Field, ...] = (
    Field("global_orient", (3,), "float32", "camera-frame root orientation, axis-angle"),
    Field("body_pose", (69,), "float32", "23 body joints, axis-angle"),
    Field("betas", (NUM_BETAS,), "float32", "shape; 11th = kid-template weight (0 for adults)"),
    Field("is_kid", (), "bool", "evaluate with the kid template (11 betas)"),
    Field("transl", (3,), "float32", "camera-frame smplx transl"),
    Field("pelvis", (3,), "float32", "camera-frame pelvis J0(betas) + transl, metres"),
    Field("gender", (), "int8", "index into GENDERS of the body model these parameters are for"),
    Field("person_id", (), "int32", "index of the person in the source annotation"),
    Field("joints2d", ("J", 3), "float32", "dataset's own 2D keypoints (x, y, confidence), stored pixels"),
    Field("joints3d", ("J3", 3), "float32", "dataset's own 3D joints, camera frame, metres"),
    Field("bbox_body", (4,), "float32", "whole-body box xyxy, NOT clipped (from the projected mesh: see box_source)"),
    Field("bbox_body_flipped", (4,), "float32",
          "whole-body box xyxy of the mirrored body (HorizontalFlip's parameters) in the horizontally flipped image, "
          "from its mesh; NaN without a mesh"),
    Field("box_source", (), "int8", "index into BOX_SOURCES: what bbox_body was made from"),
    Field("bbox_visible", (4,), "float32", "box of the visible pixels xyxy (NaN if none visible)"),
    Field("truncation", (), "float32", "share of the projected body outside the image"),
    Field("occlusion", (), "float32", "1 - visible pixels / pixels of the body rendered alone in-image"),
    Field("visible_pixels", (), "int32", "pixels of the instance map belonging to this person"),
    Field("occlusion_source", (), "float32", "the dataset's own occlusion figure in [0, 1] (NaN if none)"),
    Field("is_valid", (), "bool", "the dataset's own validity flag (True where it has none)"),
    Field("has_smpl", (), "bool", "SMPL parameters are ground truth (or the pseudo-GT fit pseudo_gt names)"),
    Field("pseudo_gt", (), "int8", "index into PSEUDO_GT: the fit the SMPL parameters come from (0 = none)"),
    Field("has_transl", (), "bool", "transl / pelvis are metric camera-frame ground truth"),
    Field("has_joints2d", (), "bool", "joints2d present"),
    Field("has_joints3d", (), "bool", "joints3d present"),
    Field("reproj_error", (), "float32", "converter self-check residual in pixels (NaN if not checked)"),
    Field("reproj_error_box", (), "float32",
          "the same residual in units of the long side of the dataset's annotated box (NaN if not checked / no box)"),
    Field("joints3d_error", (), "float32",
          "converter self-check: mean over the compared joints of the distance (m) between the joints of the stored "
          "(float32) parameters and joints3d (NaN if not checked)"),
)

# Image-level ignore regions: boxes the detector must treat as neither positive nor background (crowds, persons
# without a usable label). Variable count per image; optional in a record (absent = none).
IGNORE_BOXES = Field("ignore_boxes", ("N", 4), "float32",
                     "ignore regions xyxy, stored pixels, NOT clipped (crowds, persons without a mesh or keypoints)")

IMAGE_FIELD_NAMES = tuple(f.name for f in IMAGE_FIELDS)
PERSON_FIELD_NAMES = tuple(f.name for f in PERSON_FIELDS)
PERSON_FIELD = {f.name: f for f in PERSON_FIELDS}


def _shape(f: Field, sizes: dict[str, int]) -> tuple[int, ...]:
    """``f.shape`` with its symbolic sizes ("J", "J3", "H", "W") replaced from ``sizes``."""
    return tuple(sizes.get(s, s) for s in f.shape)


def person_shape(name: str, num_joints2d: int, num_joints3d: int) -> tuple[int, ...]:
    """Per-person shape of person field ``name`` for the given joint counts."""
    return _shape(PERSON_FIELD[name], {"J": num_joints2d, "J3": num_joints3d})


def max_instance_id(instance: np.ndarray) -> int:
    """Largest person id (k + 1) in an instance map, ignoring background and INSTANCE_UNLABELLED; 0 if none."""
    ids = np.asarray(instance)
    if ids.dtype == np.uint8 and INSTANCE_UNLABELLED == 255:  # ids + 1 wraps 255 to 0: two cheap passes, no where
        return max(int(np.max(ids + np.uint8(1), initial=0)) - 1, 0)
    return int(np.max(np.where(ids == INSTANCE_UNLABELLED, 0, ids), initial=0))


def empty_persons(num_joints2d: int, num_joints3d: int, n: int = 0) -> dict[str, np.ndarray]:
    """Person arrays for ``n`` persons filled with neutral defaults (NaN for floats where unknown)."""
    out: dict[str, np.ndarray] = {}
    for f in PERSON_FIELDS:
        shape = (n,) + person_shape(f.name, num_joints2d, num_joints3d)
        if f.dtype.startswith("float"):
            fill = 0.0 if f.name in ("global_orient", "body_pose", "betas", "transl", "pelvis") else np.nan
            out[f.name] = np.full(shape, fill, dtype=f.dtype)
        elif f.name == "is_valid":
            out[f.name] = np.ones(shape, dtype=bool)
        else:
            out[f.name] = np.zeros(shape, dtype=f.dtype)
    return out


def ignore_boxes(record: dict[str, Any]) -> np.ndarray:
    """A record's ignore regions as (N, 4) float32 xyxy (zero rows where the record has none)."""
    return np.asarray(record.get("ignore_boxes", np.zeros((0, 4), np.float32)), np.float32).reshape(-1, 4)


def num_persons(record: dict[str, Any]) -> int:
    return int(np.asarray(record["global_orient"]).shape[0])


def validate_record(record: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the first field that is missing or of the wrong shape or dtype."""
    for f in IMAGE_FIELDS + PERSON_FIELDS:
        if f.name not in record:
            raise ValueError(f"record lacks field {f.name!r}")
    h, w = (int(v) for v in record["image_size"])
    p = num_persons(record)
    sizes = {"H": h, "W": w}
    for f in IMAGE_FIELDS:
        v = record[f.name]
        if f.dtype == "str":
            if not isinstance(v, str):
                raise ValueError(f"{f.name!r} must be str, got {type(v).__name__}")
            continue
        v = np.asarray(v)
        want = _shape(f, sizes)
        if v.shape != want or v.dtype != np.dtype(f.dtype):
            raise ValueError(f"{f.name!r}: expected {want} {f.dtype}, got {v.shape} {v.dtype}")
    for f in PERSON_FIELDS:
        v = np.asarray(record[f.name])
        if v.shape[:1] != (p,) or v.dtype != np.dtype(f.dtype):
            raise ValueError(f"{f.name!r}: expected leading axis {p} and {f.dtype}, got {v.shape} {v.dtype}")
        fixed = tuple(s for s in f.shape if isinstance(s, int))
        if len(v.shape) != 1 + len(f.shape) or (fixed and v.shape[1 + len(f.shape) - len(fixed):] != fixed):
            raise ValueError(f"{f.name!r}: expected per-person shape {f.shape}, got {v.shape[1:]}")
    if "ignore_boxes" in record:
        b = np.asarray(record["ignore_boxes"])
        if b.ndim != 2 or b.shape[1] != 4 or b.dtype != np.float32 or not np.isfinite(b).all():
            raise ValueError(f"'ignore_boxes': expected finite (N, 4) float32, got {b.shape} {b.dtype}")
    for name, names in (("gender", GENDERS), ("box_source", BOX_SOURCES), ("pseudo_gt", PSEUDO_GT)):
        v = np.asarray(record[name])
        if v.size and (int(v.min()) < 0 or int(v.max()) >= len(names)):
            raise ValueError(f"{name!r} holds an index outside 0..{len(names) - 1} ({', '.join(names)})")
    if max_instance_id(record["instance"]) > p:
        raise ValueError("instance map holds an id larger than the number of persons")
