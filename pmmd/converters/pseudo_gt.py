"""EFT and CLIFF pseudo-GT fits in their release formats, their cameras, and matching them to a dataset's persons.

* CLIFF NPZ (``cliffGT_v1/{coco2014part,mpii}_cliffGT.npz``), one row per person: ``imgname``, ``center``, ``scale``,
  ``part``, ``annot_id`` (COCO only), ``pose`` (72 axis-angle), ``shape`` (10), ``has_smpl``, ``global_t``,
  ``focal_l``, ``S``. ``global_t`` is smplx ``transl``, rendered with focal ``focal_l`` and principal point
  (W // 2, H // 2) [huawei-noah/noah-research: CLIFF/viz_cliffGT_perImg.py, common/renderer_pyrd.py].
* EFT JSON = ``{"ver": ..., "data": [...]}``, per person ``parm_pose`` (24, 3, 3) rotation matrices, ``parm_shape``
  (10), ``parm_cam`` (s, tx, ty) weak perspective on the 224 crop, ``bbox_scale``, ``bbox_center``, ``annotId``
  (COCO only), ``imageName`` (basename), ``joint_validity_openpose18``, ``smpltype``
  [facebookresearch/eft: docs/README_dataformat.md].

Matching (:func:`match_fits`): by annotation id where the fit names one, else the nearest-centre rule: a fit goes to
the non-crowd person of its image whose centre is nearest to the fit's ``center``, if closer than
``CENTRE_MAX_BOX`` x the fit's box side; one-to-one, the nearer fit wins (ROMP's association for EFT
[Arthur151/ROMP: romp/lib/dataset/coco14.py, mpii.py], bounded). Every fit not used is counted by reason:
``no_such_annotation``, ``no_such_image``, ``image_mismatch``, ``crowd_annotation``, ``duplicate``,
``no_annotation_near``, ``nan_params``.
"""

from __future__ import annotations

import os
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Hashable

import numpy as np

from pmmd.converters.files import read_json, read_npz

CLIFF_KEYS = ("imgname", "center", "scale", "part", "annot_id", "pose", "shape", "has_smpl", "global_t", "focal_l",
              "S")
CLIFF_SHAPES = {"center": (2,), "scale": (), "part": (24, 3), "pose": (72,), "shape": (10,), "has_smpl": (),
                "global_t": (3,), "focal_l": (), "S": (24, 4)}
EFT_KEYS = ("parm_pose", "parm_shape", "parm_cam", "bbox_scale", "bbox_center", "imageName")
EFT_CROP = 224  # EFT's weak-perspective camera is for a 224 x 224 crop of side 200 * bbox_scale
CENTRE_MAX_BOX = 0.5
EXAMPLES = 5  # fits named per reason in the manifest


class PseudoGtFormatError(ValueError):
    """An input file that is not in its release format; the message names the file and what is wrong."""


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
@dataclass
class Fits:
    """N pseudo-GT fits in one layout: camera-frame SMPL where the source gives it (CLIFF) or the weak-perspective
    crop camera (EFT), each with the annotation id (or -1) and the image key it names."""

    source: str  # 'cliff' / 'eft'
    file: str
    annot_id: np.ndarray  # (N,) int64, -1 = none given
    image_key: list  # (N,) the dataset's image key each fit names (None: its name names none)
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


INT64 = np.iinfo(np.int64)


def integer_id(value: Any, where: str) -> int:
    """``value`` as an annotation / image id: a JSON integer (not a bool) in the int64 range, else
    PseudoGtFormatError naming ``where`` (the file and the entry's key)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not INT64.min <= int(value) <= INT64.max:
        raise PseudoGtFormatError(f"{where} is {str(value)[:40]!r}, not an integer id")
    return int(value)


def _names(arr: np.ndarray) -> list[str]:
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in np.asarray(arr).tolist()]


def load_cliff(path: str | os.PathLike, image_key: Callable[[str], Hashable]) -> Fits:
    """A CLIFF pseudo-GT NPZ; PseudoGtFormatError naming the key for a missing key or a wrong shape."""
    p = Path(path)
    data = read_npz(p, "CLIFF file", PseudoGtFormatError)
    need = [k for k in CLIFF_KEYS if k not in data and k != "annot_id"]
    if need:
        raise PseudoGtFormatError(f"{p}: lacks the CLIFF keys {need} (has {sorted(data)})")
    if data["imgname"].ndim != 1 or data["imgname"].dtype.kind not in "US":
        raise PseudoGtFormatError(f"{p}: 'imgname' is {data['imgname'].dtype} of shape {data['imgname'].shape}, "
                                  "expected a 1-D array of image names")
    n = len(data["imgname"])
    if "annot_id" in data and (data["annot_id"].dtype.kind not in "iu" or data["annot_id"].size != n):
        raise PseudoGtFormatError(f"{p}: 'annot_id' is {data['annot_id'].dtype} of shape {data['annot_id'].shape}, "
                                  f"expected {n} integer ids")
    for k, shape in CLIFF_SHAPES.items():
        if data[k].shape != (n,) + shape:
            raise PseudoGtFormatError(f"{p}: '{k}' has shape {data[k].shape}, expected {(n,) + shape}")
        if not np.issubdtype(data[k].dtype, np.number) and data[k].dtype != bool:
            raise PseudoGtFormatError(f"{p}: '{k}' is {data[k].dtype}, not numeric")
    names = _names(data["imgname"])
    aid = np.asarray(data["annot_id"], np.int64).reshape(n) if "annot_id" in data else np.full(n, -1, np.int64)
    pose = data["pose"].astype(np.float64)
    return Fits("cliff", str(p), aid, [image_key(s) for s in names], names,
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
        raise PseudoGtFormatError(f"{p}: data[{i}]['{key}'] is not numeric") from None
    if v.size != int(np.prod(shape)):
        raise PseudoGtFormatError(f"{p}: data[{i}]['{key}'] has {v.size} values, expected shape {shape}")
    return v.reshape(shape)


def load_eft(path: str | os.PathLike, image_key: Callable[[str], Hashable]) -> Fits:
    """An EFT fitting JSON; PseudoGtFormatError naming the entry and key that is not in the release format."""
    p = Path(path)
    doc = read_json(p, "EFT file", PseudoGtFormatError)
    if not isinstance(doc, dict) or not isinstance(doc.get("data"), list):
        raise PseudoGtFormatError(f"{p}: not an EFT file (needs {{'ver': ..., 'data': [...]}})")
    rows = doc["data"]
    n = len(rows)
    rot, shape, cam = np.zeros((n, 24, 3, 3)), np.zeros((n, 10)), np.zeros((n, 3))
    center, scale, aid, names = np.zeros((n, 2)), np.zeros(n), np.full(n, -1, np.int64), []
    for i, e in enumerate(rows):
        if not isinstance(e, dict) or any(k not in e for k in EFT_KEYS):
            raise PseudoGtFormatError(f"{p}: data[{i}] lacks {[k for k in EFT_KEYS if not isinstance(e, dict) or k not in e]}")
        if str(e.get("smpltype", "smpl")) != "smpl":
            raise PseudoGtFormatError(f"{p}: data[{i}] smpltype {e['smpltype']!r}; pmmd reads SMPL fits only")
        rot[i] = _eft_array(p, i, e, "parm_pose", (24, 3, 3))
        shape[i] = _eft_array(p, i, e, "parm_shape", (10,))
        cam[i] = _eft_array(p, i, e, "parm_cam", (3,))
        center[i] = _eft_array(p, i, e, "bbox_center", (2,))
        scale[i] = _eft_array(p, i, e, "bbox_scale", (1,))[0]
        if e.get("annotId") is not None:
            aid[i] = integer_id(e["annotId"], f"{p}: data[{i}]['annotId']")
        if not isinstance(e["imageName"], str):
            raise PseudoGtFormatError(f"{p}: data[{i}]['imageName'] is {str(e['imageName'])[:40]!r}, not a file name")
        names.append(e["imageName"])
    aa = rotmat_to_axis_angle(rot)
    return Fits("eft", str(p), aid, [image_key(s) for s in names], names, center,
                200.0 * scale, aa[:, 0], aa[:, 1:].reshape(n, 69), shape, None, None, cam)


@dataclass
class Persons:
    """A dataset's persons as the matcher sees them, by person (annotation) id."""

    image: dict[int, Hashable]  # the image key of each person
    centre: dict[int, np.ndarray]  # (2,) its centre, in the fits' pixels
    crowd: dict[int, bool]
    by_image: dict[Hashable, list[int]]

    @classmethod
    def build(cls, rows: list[tuple[int, Hashable, np.ndarray, bool]]) -> "Persons":
        by_image: dict[Hashable, list[int]] = defaultdict(list)
        for pid, key, _, _ in rows:
            by_image[key].append(pid)
        return cls({r[0]: r[1] for r in rows}, {r[0]: np.asarray(r[2], float) for r in rows},
                   {r[0]: bool(r[3]) for r in rows}, dict(by_image))


def match_fits(persons: Persons, fits: Fits) -> tuple[dict[int, int], dict[str, Any]]:
    """({person id: fit row}, summary with the counts by reason) for one pseudo-GT file (see the module doc)."""
    why: dict[int, str] = {}
    claims: dict[int, list[tuple[float, int]]] = defaultdict(list)
    ok = fits.finite()
    for i in range(len(fits)):
        key = fits.image_key[i]
        aid = int(fits.annot_id[i])
        if not ok[i]:
            why[i] = "nan_params"
        elif aid >= 0:
            if aid not in persons.image:
                why[i] = "no_such_annotation"
            elif key is not None and key != persons.image[aid]:
                why[i] = "image_mismatch"
            elif persons.crowd[aid]:
                why[i] = "crowd_annotation"
            else:
                claims[aid].append((0.0, i))
        elif key not in persons.by_image:
            why[i] = "no_such_image"
        else:
            cands = [p for p in persons.by_image[key] if not persons.crowd[p]]
            d = [float(np.linalg.norm(persons.centre[p] - fits.center[i])) for p in cands]
            if not d or min(d) > CENTRE_MAX_BOX * fits.box[i]:
                why[i] = "no_annotation_near"
            else:
                claims[cands[int(np.argmin(d))]].append((min(d), i))
    matched: dict[int, int] = {}
    for pid, cs in claims.items():
        cs.sort()
        matched[pid] = cs[0][1]
        for _, i in cs[1:]:
            why[i] = "duplicate"
    used = set(matched.values())
    return matched, {
        "file": fits.file, "entries": len(fits), "matched": len(matched),
        "matched_by_annot_id": sum(1 for i in used if fits.annot_id[i] >= 0),
        "matched_by_centre": sum(1 for i in used if fits.annot_id[i] < 0),
        "unmatched": dict(sorted(Counter(why.values()).items())),
        "unmatched_examples": {r: [_name(fits, i) for i in sorted(k for k, v in why.items() if v == r)[:EXAMPLES]]
                               for r in sorted(set(why.values()))},
    }


def _name(fits: Fits, i: int) -> str:
    aid = f" annot {int(fits.annot_id[i])}" if fits.annot_id[i] >= 0 else ""
    return f"row {i}: {fits.imgname[i]}{aid}"


def choose_fits(persons: Persons, fits: dict[str, list[Fits]]) -> tuple[dict[int, tuple[str, int, int]], list]:
    """The fit used per person: CLIFF over EFT, earlier files over later ones -> ({person id: (source, file index,
    row)}, per-file summaries with ``superseded`` (matched a person an earlier fit covers) and ``used``)."""
    chosen: dict[int, tuple[str, int, int]] = {}
    summaries = []
    for source in ("cliff", "eft"):
        for j, f in enumerate(fits.get(source, [])):
            matched, s = match_fits(persons, f)
            superseded = 0
            for pid, row in sorted(matched.items()):
                if pid in chosen:
                    superseded += 1
                else:
                    chosen[pid] = (source, j, row)
            s.update(source=source, superseded=superseded, used=s["matched"] - superseded)
            summaries.append(s)
    return chosen, summaries
