"""Prediction files: what ``pmmd-predict`` writes and ``pmmd-eval --predictions`` reads (docs/predictions-format.md).

One JSON file per image, named after the image's ``source`` (the record's path relative to the dataset root, with
``/`` turned into ``__``; a video frame ``<video>#<frame>`` as if the video were a folder of frames: :func:`file_name`),
holding the image's camera and every predicted person in the true camera of that image:

    {"format": "pmmd-predictions", "version": 1,
     "source": "validation/ag_validationset_..._00000.png",  # matches the shard record's ``source``
     "dataset": "agora", "image_size": [H, W], "K": [[...], [...], [...]],
     "persons": [{"bbox": [x1, y1, x2, y2], "score": 0.97,
                  "global_orient": [3], "body_pose": [69], "betas": [10],   # smplx names, axis-angle
                  "transl": [3], "pelvis": [3]}, ...],                     # camera frame, metres
     "model": {...}}                                                       # free-form provenance

An optional per-person ``"gender"`` ("neutral", "male" or "female"; default neutral) names the body model of the
parameters (GT-derived predictions carry it; pmmd-eval honours it). ``betas`` has 10 entries for the neutral adult body a model predicts, or 11 (kid-template weight last, as in the
record) for GT-derived predictions; ``pelvis`` = J0(betas) + ``transl``. Pixels follow pmmd's pixel-corner
convention and ``K`` maps camera points to them, exactly as in the shards.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from pmmd.io import write_json
from pmmd.record import FRAME_DIGITS, split_frame_source

FORMAT = "pmmd-predictions"
VERSION = 1
PERSON_KEYS = {"bbox": (4,), "score": (), "global_orient": (3,), "body_pose": (69,), "transl": (3,), "pelvis": (3,)}


class PredictionFormatError(ValueError):
    """A prediction file that does not follow this format (the message names the file)."""


def file_name(source: str) -> str:
    """``a/b/c.png`` -> ``a__b__c.json``; a video frame ``a/v.mp4#000020`` (:func:`pmmd.record.frame_source`) ->
    ``a__v__000020.json`` (unique per source inside one dataset)."""
    path, frame = split_frame_source(source.replace("\\", "/").strip("/"))
    stem = os.path.splitext(path)[0].replace("/", "__")
    return stem + ("" if frame is None else f"__{frame:0{FRAME_DIGITS}d}") + ".json"


def _person_to_json(p: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in p.items():
        out[k] = np.asarray(v, np.float64).tolist() if isinstance(v, (np.ndarray, list, tuple)) or hasattr(
            v, "numpy") else (float(v) if isinstance(v, (float, np.floating)) else v)
    return out


def write_predictions(out_dir: str | os.PathLike, source: str, K: np.ndarray, image_size: Sequence[int],
                      persons: Sequence[dict[str, Any]], dataset: str = "", model: dict | None = None) -> Path:
    """Write one image's predictions atomically; returns the file's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "version": VERSION, "source": source, "dataset": dataset,
           "image_size": [int(v) for v in image_size], "K": np.asarray(K, np.float64).tolist(),
           "persons": [_person_to_json(p) for p in persons], "model": model or {}}
    return write_json(out / file_name(source), doc, end="")


def _check(doc: Any, path: Path) -> dict[str, Any]:
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise PredictionFormatError(f"{path}: not a pmmd prediction file (no \"format\": \"{FORMAT}\")")
    if doc.get("version") != VERSION:
        raise PredictionFormatError(f"{path}: prediction format version {doc.get('version')!r}, expected {VERSION}")
    for key in ("source", "image_size", "K", "persons"):
        if key not in doc:
            raise PredictionFormatError(f"{path}: missing key {key!r}")
    if np.asarray(doc["K"]).shape != (3, 3):
        raise PredictionFormatError(f"{path}: K must be 3 x 3")
    for i, p in enumerate(doc["persons"]):
        for key, shape in PERSON_KEYS.items():
            if key not in p:
                raise PredictionFormatError(f"{path}: person {i} has no {key!r}")
            if np.shape(p[key]) != shape:
                raise PredictionFormatError(f"{path}: person {i} {key!r} has shape {np.shape(p[key])}, expected {shape}")
        if np.shape(p.get("betas")) not in ((10,), (11,)):
            raise PredictionFormatError(f"{path}: person {i} 'betas' must have 10 or 11 entries")
    return doc


def read_prediction_file(path: str | os.PathLike) -> dict[str, Any]:
    """One prediction file, checked; person arrays as float64 numpy arrays."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PredictionFormatError(f"{path}: cannot read ({e})") from None
    doc = _check(doc, path)
    doc["K"] = np.asarray(doc["K"], np.float64)
    doc["persons"] = [{k: (np.asarray(v, np.float64) if isinstance(v, list) else v) for k, v in p.items()}
                      for p in doc["persons"]]
    return doc


def read_predictions(pred_dir: str | os.PathLike) -> Iterator[dict[str, Any]]:
    """Every prediction file of a folder, sorted by name."""
    d = Path(pred_dir)
    if not d.is_dir():
        raise PredictionFormatError(f"{d}: no such prediction folder")
    files = sorted(d.glob("*.json"))
    if not files:
        raise PredictionFormatError(f"{d}: no prediction files (*.json) in this folder")
    for f in files:
        yield read_prediction_file(f)
