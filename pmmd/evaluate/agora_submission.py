"""AGORA's official submission format for SMPL (pixelite1201/agora_evaluation ``docs/prediction_format.md``,
read by ``load_predictions.py`` ``load`` and ``get_joints_verts_from_dataframe.py`` ``get_pred_joints``):

one pickle per predicted person, ``<image stem>_personId_<k>.pkl`` (the loader rebuilds the image name by joining
all but the last two ``_`` tokens and appending ``.png``; the stem is the 3840 x 2160 image's, so a stored
``..._1280x720.png`` loses that suffix), holding ``joints`` (24, 2) pixels at 3840 x 2160, ``params`` with
``transl`` (1, 3), ``betas`` (1, num_betas), ``global_orient`` (1, 1, 3), ``body_pose`` (1, 23, 3) (axis-angle,
``pose2rot`` True), ``num_betas``, ``gender`` "neutral", and the kid flag under both names: ``kid_flag`` (what
the code reads; kids then take 11 betas) and ``age`` "kid" / "adult" (what the docs name).
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from pmmd.geometry import project
from pmmd.io import atomic_open, atomic_path
from pmmd.predictions import read_predictions
from pmmd.record import AGORA_SUFFIX_720

from .bodies import Bodies
from .engine import gender_indices, stack_params

AGORA_SIZE = (2160, 3840)


def image_stem(source: str) -> str:
    """File stem of the 3840 x 2160 image a pmmd ``source`` comes from."""
    name = os.path.basename(source.replace("\\", "/"))
    if name.endswith(AGORA_SUFFIX_720):
        return name[: -len(AGORA_SUFFIX_720)]
    return os.path.splitext(name)[0]


def submission_entries(doc: dict[str, Any], bodies: Bodies) -> list[dict[str, Any]]:
    """The AGORA dicts of one prediction file's persons."""
    persons = doc["persons"]
    if not persons:
        return []
    out = bodies.forward(stack_params(persons), gender_indices(persons))
    h, w = (int(v) for v in doc["image_size"])
    joints = project(out["joints"][:, :24], doc["K"]) * np.array([AGORA_SIZE[1] / w, AGORA_SIZE[0] / h])
    entries = []
    for k, p in enumerate(persons):
        betas = np.asarray(p["betas"], np.float64)
        kid = bool(len(betas) == 11 and betas[10] != 0)
        nb = 11 if kid else 10
        entries.append({
            "joints": joints[k].astype(np.float32),
            "params": {"transl": np.asarray(p["transl"], np.float32).reshape(1, 3),
                       "betas": betas[:nb].astype(np.float32).reshape(1, nb),
                       "global_orient": np.asarray(p["global_orient"], np.float32).reshape(1, 1, 3),
                       "body_pose": np.asarray(p["body_pose"], np.float32).reshape(1, 23, 3)},
            "pose2rot": True, "num_betas": nb, "gender": "neutral", "kid_flag": kid, "age": "kid" if kid else "adult",
        })
    return entries


def write_submission(pred_dir: str | os.PathLike, out: str | os.PathLike, bodies: Bodies) -> tuple[int, Path]:
    """Write ``out/predictions/*.pkl`` and ``out/predictions.zip``; returns (persons written, zip path)."""
    folder = Path(out) / "predictions"
    if folder.is_dir() and any(folder.iterdir()):
        raise ValueError(f"{folder} is not empty: give a new --out folder (old person files would mix in)")
    folder.mkdir(parents=True, exist_ok=True)
    names: list[Path] = []
    for doc in read_predictions(pred_dir):
        stem = image_stem(doc["source"])
        for k, entry in enumerate(submission_entries(doc, bodies)):
            path = folder / f"{stem}_personId_{k}.pkl"
            with atomic_open(path, "wb") as f:
                pickle.dump(entry, f, protocol=4)
            names.append(path)
    if not names:
        raise ValueError(f"{pred_dir}: no predicted person in any file, nothing to submit")
    zpath = Path(out) / "predictions.zip"
    with atomic_path(zpath) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for p in names:
            z.write(p, f"predictions/{p.name}")
    return len(names), zpath
