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

Limits (docs/predictions-format.md, "Limits"): a file of more than :data:`MAX_FILE_BYTES` bytes is refused before
it is parsed, one of more than :data:`MAX_PERSONS` persons before anything is made of them.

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
from pmmd.record import FRAME_DIGITS, GENDERS, split_frame_source

FORMAT = "pmmd-predictions"
VERSION = 1
PERSON_KEYS = {"bbox": (4,), "score": (), "global_orient": (3,), "body_pose": (69,), "transl": (3,), "pelvis": (3,)}
# Limits (the one place they are set): what one file may hold before it is refused, so that reading and scoring a
# file needs a bounded amount of memory (scoring poses every person's mesh: about 1 MB each). MAX_PERSONS is ten
# times the model's default box_head.detections_per_img, which pmmd.model.config bounds by it too.
# MAX_VALUE bounds every number (pixels, metres, radians), so that float32 body posing stays finite.
MAX_FILE_BYTES = 64 * 2 ** 20
MAX_PERSONS = 1000
MAX_VALUE = 1e6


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


def _is_number(v: Any) -> bool:
    """A JSON number (not a bool) of magnitude at most :data:`MAX_VALUE` (so not NaN or infinite)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= MAX_VALUE


def _numbers(v: Any, shape: tuple[int, ...]) -> bool:
    """Whether ``v`` is a number (``shape`` ()) or a list of ``shape[0]`` numbers (:func:`_is_number`)."""
    if shape == ():
        return _is_number(v)
    return isinstance(v, list) and len(v) == shape[0] and all(_is_number(x) for x in v)


def _shown(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _check(doc: Any, path: Path) -> dict[str, Any]:
    """``doc`` if it follows the format, else a :class:`PredictionFormatError` naming the file and the key."""
    def bad(what: str) -> PredictionFormatError:
        return PredictionFormatError(f"{path}: {what}")

    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise bad(f"not a pmmd prediction file (no \"format\": \"{FORMAT}\")")
    if doc.get("version") != VERSION or isinstance(doc.get("version"), bool):
        raise bad(f"prediction format version {doc.get('version')!r}, expected {VERSION}")
    for key in ("source", "image_size", "K", "persons"):
        if key not in doc:
            raise bad(f"missing key {key!r}")
    if not isinstance(doc["source"], str) or not doc["source"]:
        raise bad(f"'source' must be the image's path (a non-empty string), got {_shown(doc['source'])}")
    if not isinstance(doc.get("dataset", ""), str):
        raise bad(f"'dataset' must be a string, got {_shown(doc['dataset'])}")
    if not isinstance(doc.get("model", {}), dict):
        raise bad(f"'model' must be an object, got {_shown(doc['model'])}")
    size = doc["image_size"]
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                               and v >= 1 for v in size)):
        raise bad(f"'image_size' must be [H, W], two integers >= 1, got {_shown(size)}")
    K = doc["K"]
    if not (isinstance(K, list) and len(K) == 3 and all(_numbers(row, (3,)) for row in K)):
        raise bad(f"'K' must be 3 x 3 numbers of magnitude <= {MAX_VALUE:g}, got {_shown(K)}")
    if K[2] != [0, 0, 1] or not (K[0][0] > 0 and K[1][1] > 0) or K[1][0] != 0:
        raise bad(f"'K' must be intrinsics [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {_shown(K)}")
    persons = doc["persons"]
    if not isinstance(persons, list):
        raise bad(f"'persons' must be a list of persons, got {_shown(persons)}")
    if len(persons) > MAX_PERSONS:
        raise bad(f"'persons' holds {len(persons)} persons, more than the {MAX_PERSONS} a file may hold "
                  f"(pmmd.predictions.MAX_PERSONS)")
    for i, p in enumerate(persons):
        if not isinstance(p, dict):
            raise bad(f"person {i} must be an object, got {_shown(p)}")
        for key, shape in (*PERSON_KEYS.items(), ("betas", None)):
            if key not in p:
                raise bad(f"person {i} has no {key!r}")
            v = p[key]
            if shape is None:
                ok = _numbers(v, (10,)) or _numbers(v, (11,))
                want = "10 or 11 numbers"
            else:
                ok = _numbers(v, shape)
                want = "a number" if shape == () else f"{shape[0]} numbers"
            if not ok and shape not in (None, ()) and isinstance(v, list) and all(_is_number(x) for x in v):
                raise bad(f"person {i} {key!r} has shape ({len(v)},), expected {shape}")
            if not ok:
                raise bad(f"person {i} {key!r} must be {want} of magnitude <= {MAX_VALUE:g}, got {_shown(v)}")
        if "gender" in p and p["gender"] not in GENDERS:
            raise bad(f"person {i} 'gender' must be one of {', '.join(GENDERS)}, got {_shown(p['gender'])}")
    return doc


def read_prediction_file(path: str | os.PathLike) -> dict[str, Any]:
    """One prediction file, checked; person arrays as float64 numpy arrays."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise PredictionFormatError(f"{path}: {size} bytes, more than the {MAX_FILE_BYTES} a prediction file "
                                        f"may hold (pmmd.predictions.MAX_FILE_BYTES)")
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise PredictionFormatError(f"{path}: cannot read ({type(e).__name__}: {e})") from None
    doc = _check(doc, path)
    doc["K"] = np.asarray(doc["K"], np.float64)
    doc["persons"] = [{k: _array(v, path, i, k) for k, v in p.items()} for i, p in enumerate(doc["persons"])]
    return doc


def _array(v: Any, path: Path, i: int, key: str) -> Any:
    """A person's list value as a float64 array (the keys of the format are checked already; another key that
    holds no numbers is an error naming it)."""
    if not isinstance(v, list):
        return v
    try:
        return np.asarray(v, np.float64)
    except (TypeError, ValueError):
        raise PredictionFormatError(f"{path}: person {i} {key!r} is a list but not an array of numbers") from None


def read_predictions(pred_dir: str | os.PathLike) -> Iterator[dict[str, Any]]:
    """Every prediction file of a folder, sorted by name; two files of one ``source`` are an error naming both."""
    d = Path(pred_dir)
    if not d.is_dir():
        raise PredictionFormatError(f"{d}: no such prediction folder")
    files = sorted(d.glob("*.json"))
    if not files:
        raise PredictionFormatError(f"{d}: no prediction files (*.json) in this folder")
    seen: dict[str, str] = {}
    for f in files:
        doc = read_prediction_file(f)
        first = seen.setdefault(doc["source"], f.name)
        if first != f.name:
            raise PredictionFormatError(f"{d}: {first} and {f.name} both hold predictions for source "
                                        f"{doc['source']!r} (one file per image)")
        yield doc
