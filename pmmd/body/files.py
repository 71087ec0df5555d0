"""Finding and reading SMPL model files the way researchers have them on disk."""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from pmmd.io import atomic_open, sha256_file
from pmmd.record import GENDERS

from .safe_pickle import KID_TEMPLATE, load_model_pickle, restricted_load

ENV_VAR = "PMMD_SMPL_DIR"
_OFFICIAL = {  # official release names (v1.0.0 and v1.1.0); matched case-insensitively
    "neutral": ["basicModel_neutral_lbs_10_207_0_v1.0.0", "basicmodel_neutral_lbs_10_207_0_v1.1.0"],
    "female": ["basicModel_f_lbs_10_207_0_v1.0.0", "basicmodel_f_lbs_10_207_0_v1.1.0"],
    "male": ["basicmodel_m_lbs_10_207_0_v1.0.0", "basicmodel_m_lbs_10_207_0_v1.1.0"],
}
_SUBDIRS = ("", "smpl", "models", "smpl/models")
REQUIRED_KEYS = {
    "v_template": (6890, 3), "shapedirs": (6890, 3, None), "posedirs": (6890, 3, 207),
    "J_regressor": (24, 6890), "weights": (6890, 24), "kintree_table": (2, 24), "f": (13776, 3),
}
HOW_TO_GET = (
    "pmmd never ships or downloads SMPL. Register at https://smpl.is.tue.mpg.de, download 'SMPL for Python', "
    f"and pass its folder with --smpl-dir or the {ENV_VAR} environment variable. Tests and the built-in sample "
    "use pmmd's stand-in body model instead (pmmd.body.standin_body_model)."
)


class BodyModelError(RuntimeError):
    """A body model file is missing or broken."""


def candidate_names(gender: str) -> list[str]:
    stem = f"SMPL_{gender.upper()}"
    return [stem + ".npz", stem + ".pkl"] + [n + ext for n in _OFFICIAL[gender] for ext in (".npz", ".pkl")]


def smpl_dir_or_env(smpl_dir: str | os.PathLike | None) -> str | os.PathLike | None:
    """``smpl_dir`` where given, else the ``PMMD_SMPL_DIR`` environment variable, else None: the SMPL folder a
    command line resolves once (``--smpl-dir``, documented default ``PMMD_SMPL_DIR``) and passes on."""
    return smpl_dir if smpl_dir else (os.environ.get(ENV_VAR) or None)


def resolve_smpl_dir(smpl_dir: str | os.PathLike | None) -> Path:
    """The SMPL folder ``smpl_dir`` (None: ``PMMD_SMPL_DIR``), which must exist; BodyModelError (one line naming
    ``--smpl-dir``, the variable and how to get SMPL) otherwise."""
    if smpl_dir is None:
        smpl_dir = smpl_dir_or_env(None)
    if not smpl_dir:
        raise BodyModelError(f"no SMPL model folder given (--smpl-dir or {ENV_VAR}). {HOW_TO_GET}")
    root = Path(smpl_dir).expanduser()
    if not root.is_dir():
        what = "is not a folder" if root.exists() else "does not exist"
        raise BodyModelError(f"the SMPL model folder {root} {what} (--smpl-dir / {ENV_VAR}). {HOW_TO_GET}")
    return root


def find_model_file(smpl_dir: str | os.PathLike | None, gender: str = "neutral") -> Path:
    """The model file of ``gender`` under ``smpl_dir`` (smplx layout, ``smpl/`` subfolder, or official names)."""
    if gender not in GENDERS:
        raise ValueError(f"gender must be one of {GENDERS}, got {gender!r}")
    root = resolve_smpl_dir(smpl_dir)
    names = candidate_names(gender)
    looked = []
    for sub in _SUBDIRS:
        folder = root / sub
        looked.append(str(folder))
        if not folder.is_dir():
            continue
        present = {p.name.lower(): p for p in folder.iterdir() if p.is_file()}
        for name in names:
            if name.lower() in present:
                return present[name.lower()]
    raise BodyModelError(
        f"no SMPL {gender} model found. Looked for {', '.join(names)} in {', '.join(looked)}. {HOW_TO_GET}"
    )


def find_kid_template(smpl_dir: str | os.PathLike | None) -> Path | None:
    """``smpl_kid_template.npy`` beside the model files, if present."""
    root = resolve_smpl_dir(smpl_dir)
    for sub in _SUBDIRS:
        p = root / sub / "smpl_kid_template.npy"
        if p.is_file():
            return p
    return None


def read_kid_template(path: str | os.PathLike, num_verts: int | None = None) -> np.ndarray:
    """The kid template (V, 3) of ``smpl_kid_template.npy`` (``allow_pickle=False``), or of a pickle holding one
    numpy array (read with the kid-template allow-list). BodyModelError, one line naming the file, otherwise."""
    p = Path(path)
    try:
        data = p.read_bytes()
        if data.startswith(b"\x93NUMPY"):
            arr = np.load(io.BytesIO(data), allow_pickle=False)
        elif data[:1] == b"\x80":
            arr = restricted_load(data, KID_TEMPLATE)
        else:
            raise ValueError("neither a .npy file nor a pickle")
    except Exception as e:  # refused global, object array, truncation, garbage
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise BodyModelError(f"cannot read kid template {p}: {type(e).__name__}: {msg}") from None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind != "f" or arr.ndim != 2 or arr.shape[1] != 3 \
            or (num_verts is not None and arr.shape[0] != num_verts):
        got = f"{arr.dtype} array of shape {arr.shape}" if isinstance(arr, np.ndarray) else type(arr).__name__
        raise BodyModelError(f"{p} is not a kid template: holds a {got}, expected float "
                             f"({num_verts or 'V'}, 3) vertices")
    if not np.isfinite(arr).all():
        raise BodyModelError(f"{p} is not a kid template: it holds NaN or inf")
    return arr


def _dense(value: Any) -> np.ndarray:
    import scipy.sparse  # here: a command's --help imports this module (BodyModelError)

    if scipy.sparse.issparse(value):
        return np.asarray(value.toarray())
    return np.asarray(value)


def read_model_file(path: str | os.PathLike, data: bytes | None = None) -> dict[str, Any]:
    """Arrays of an SMPL model file (.pkl with or without chumpy, or .npz), checked for SMPL's shapes; ``data``:
    the file's bytes when the caller has read them already."""
    path = Path(path)
    try:
        if data is None:
            data = path.read_bytes()
        if path.suffix.lower() == ".npz":
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays: dict[str, Any] = {k: z[k] for k in z.files}
            if "pmmd_meta" in arrays:
                arrays["pmmd_meta"] = json.loads(str(arrays["pmmd_meta"]))
        else:
            arrays = load_model_pickle(data)
    except BodyModelError:
        raise
    except Exception as e:  # the message names the file and the cause
        raise BodyModelError(f"cannot read SMPL model file {path}: {type(e).__name__}: {e}") from e
    problems = []
    for key, shape in REQUIRED_KEYS.items():
        if key not in arrays:
            problems.append(f"missing key {key!r}")
            continue
        got = _dense(arrays[key]).shape
        if len(got) != len(shape) or any(s is not None and s != g for s, g in zip(shape, got)):
            problems.append(f"{key!r} has shape {got}, expected {tuple(s or 'N' for s in shape)}")
    if problems:
        raise BodyModelError(f"{path} is not a valid SMPL model file: {'; '.join(problems)}")
    return arrays


def model_identity(path: str | os.PathLike, arrays: dict[str, Any], data: bytes | None = None) -> dict[str, Any]:
    """What manifests record about a body model: file name, sha256 (of ``data``, the file's bytes, if given), and
    whether it is pmmd's stand-in."""
    meta = arrays.get("pmmd_standin") or (arrays.get("pmmd_meta") or {}).get("pmmd_standin")
    return {
        "file": Path(path).name,
        "sha256": sha256_file(path) if data is None else hashlib.sha256(data).hexdigest(),
        "standin": bool(meta),
        "name": meta["name"] if meta else "SMPL",
    }


def convert_to_npz(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Write a clean ``.npz`` (plain numpy arrays, dense float32 ``J_regressor``) of an SMPL model file."""
    arrays = read_model_file(src)
    out: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        if isinstance(value, dict):
            continue
        if isinstance(value, str):
            out[key] = np.asarray(value)
            continue
        arr = _dense(value)
        if arr.dtype == object:
            continue
        out[key] = arr
    meta = {k: arrays[k] for k in ("pmmd_standin",) if k in arrays}
    meta["converted_from"] = Path(src).name
    out["pmmd_meta"] = np.asarray(json.dumps(meta))
    dst = Path(dst)
    with atomic_open(dst, "wb") as f:
        np.savez(f, **out)
    return dst
