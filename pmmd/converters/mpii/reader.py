"""MPII Human Pose in the layout SPIN / mmhuman3d / CRMH read: ``images/<9 digits>.jpg`` and pose-hg-train's
``annot/{train,valid}.h5`` (datasets/mpii.md).

``train.h5`` (one row per annotated person; keys and dtypes as in pose-hg-train's ``valid.h5``): ``center`` (N, 2)
float64, ``imgname`` (N,) ``|S13``, ``part`` (N, 16, 2) float64, ``scale`` (N,) float64 (person height / 200),
``visible`` (N, 16) float64, ``index``, ``person``, ``normalize``, ``torsoangle`` (N,) float64. ``part`` and
``center`` are the official ``.mat``'s MATLAB coordinates, copied unchanged [princeton-vl/pose-hg-train:
src/misc/mpii.py ``partinfo`` / ``location``, src/misc/convert_annot.py]: **1-based**, pixel (1, 1) is the centre of
the top-left pixel, so pmmd's pixel (centres at c + 0.5) is x - 1 + 0.5. An unannotated joint is (0, 0).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pmmd.converters.pseudo_gt import Fits, PseudoGtFormatError, load_cliff, load_eft

SPLITS = ("train", "valid")
NUM_JOINTS = 16
MATLAB_TO_PMMD = -0.5  # 1-based pixel coordinates -> pmmd pixels: x - 1 + 0.5
H5_KEYS = {"center": (2,), "imgname": (), "part": (16, 2), "scale": ()}
# smplx SMPL joints standing for MPII's: ankles 8 / 7, knees 5 / 4, hips 2 / 1, wrists 21 / 20, elbows 19 / 18,
# shoulders 17 / 16; MPII's pelvis, thorax, upper neck and head top have no model joint (-1: not compared).
SMPL45_TO_MPII16 = np.array([8, 5, 2, 1, 4, 7, -1, -1, -1, -1, 21, 19, 17, 16, 18, 20])
MPII16_TO_SPIN24 = np.array([0, 1, 2, 3, 4, 5, 14, 15, 12, 13, 6, 7, 8, 9, 10, 11])  # [nkolot/SPIN mpii.py]


def annotation_file(root: str | os.PathLike, split: str) -> Path:
    return Path(root) / "annot" / f"{split}.h5"


def image_path(name: str) -> str:
    return f"images/{name}"


def load_annotations(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The h5's ``center``, ``imgname`` (str), ``part``, ``scale`` (and ``visible`` where present), checked."""
    import h5py

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"MPII annotation file not found: {p}")
    try:
        with h5py.File(p, "r") as f:
            missing = [k for k in H5_KEYS if k not in f]
            if missing:
                raise PseudoGtFormatError(f"{p}: lacks the keys {missing} of pose-hg-train's train.h5 (has "
                                          f"{sorted(f)})")
            data = {k: f[k][()] for k in list(H5_KEYS) + (["visible"] if "visible" in f else [])}
    except OSError as e:
        raise PseudoGtFormatError(f"{p}: not a readable HDF5 file ({str(e).splitlines()[0][:120]})") from None
    n = len(data["imgname"])
    for k, shape in H5_KEYS.items():
        if data[k].shape != (n,) + shape:
            raise PseudoGtFormatError(f"{p}: '{k}' has shape {data[k].shape}, expected {(n,) + shape}")
    data["imgname"] = np.array([v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in data["imgname"]])
    return data


def joints2d(part: np.ndarray) -> np.ndarray:
    """(16, 3) pmmd pixels + confidence (1 where annotated, 0 where the file has (0, 0)) from 1-based ``part``."""
    out = np.zeros((NUM_JOINTS, 3))
    lab = np.any(part != 0, -1)
    out[lab, :2] = part[lab] + MATLAB_TO_PMMD
    out[lab, 2] = 1.0
    return out


def load_fits(cliff: str | None, eft: tuple[str, ...]) -> dict[str, list[Fits]]:
    """CLIFF (``images/015601864.jpg``) and EFT (``015601864.jpg``) fits keyed by image basename."""
    key = lambda name: Path(str(name)).name  # noqa: E731
    return {"cliff": [load_cliff(cliff, key)] if cliff else [], "eft": [load_eft(p, key) for p in eft]}
