"""The body models of a process: one :class:`pmmd.body.BodyModel` per SMPL folder, gender and kid template.

Everything in pmmd that poses bodies takes its models from here: the converters
(:func:`pmmd.converters.posing.cached_body_model`), the loaders' augmentation (:class:`pmmd.augment.BodyModels`),
the model's predictions and ground truth (:class:`pmmd.model.bodies.ModelBodies`) and the evaluator
(:class:`pmmd.evaluate.bodies.Bodies`). A process so holds each model file once, and the CPU forward
(:meth:`BodyModel.pose`, :mod:`pmmd.body.lbs`) and the torch forward (``model(...)``, on another device through
:meth:`BodyModel.on`) are two methods of that one object.

A model is keyed by its folder (resolved, the stand-in's included), gender and kid template file (resolved, or
none), and carries the sha256 of the file it was made from (``identity["sha256"]``). A later lookup compares the
model file's and the kid template's ``os.stat`` (inode, size, modification and change times) with those of the
load; where one differs the file is read and hashed again, and a file with other bytes gives a new model (the
old object stays as it is for whoever holds it). The registry's models are in eval mode and their parameters need
no gradient (every forward takes its parameters as arguments). A forked child keeps its parent's CPU models and
drops their copies on other devices.
"""

from __future__ import annotations

import hashlib
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from pmmd.record import GENDERS

from .files import find_kid_template, find_model_file, read_model_file, resolve_smpl_dir, smpl_dir_or_env
from .model import BodyModel, kid_template_path, model_identity, read_model_bytes

#: ``kid_template`` value of :func:`body_model`: the kid template beside the model files where there is one
#: (11 betas), else adults only (10 betas); a template that is there but broken is an error
IF_PRESENT = "if-present"

Stat = tuple[int, int, int, int]


@dataclass
class _Entry:
    model: BodyModel
    path: Path  # the model file
    kid_path: Path | None
    stats: tuple[Stat, Stat | None]  # of the model file and the kid template at the load (or the last check)
    kid_sha256: str | None


_MODELS: dict[tuple[str, str, str | None], _Entry] = {}  # (folder, gender, kid template) -> the model
_REQUESTS: dict[tuple, tuple[str, str, str | None]] = {}  # body_model's arguments -> the key they resolved to
_LOCK = threading.RLock()


def _after_fork() -> None:
    global _LOCK
    _LOCK = threading.RLock()  # a lock another thread of the parent held stays held in the child
    for e in _MODELS.values():
        e.model.forget_devices()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)


def _stat(path: Path | None) -> Stat | None:
    if path is None:
        return None
    st = os.stat(path)
    return st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


def _unchanged(e: _Entry) -> bool:
    try:
        return (_stat(e.path), _stat(e.kid_path)) == e.stats
    except OSError:
        return False


def body_model(smpl_dir: str | os.PathLike | None, gender: str = "neutral",
               kid_template: str | os.PathLike | bool | None = None, *, standin: bool = False) -> BodyModel:
    """The process's :class:`BodyModel` of ``gender`` from ``smpl_dir`` (None: ``PMMD_SMPL_DIR``), or from pmmd's
    stand-in with ``standin=True`` (``smpl_dir`` is then not used), loaded on the first call.

    ``kid_template``: a path, ``True`` (``smpl_kid_template.npy`` beside the model files, error if absent),
    :data:`IF_PRESENT`, or ``None``/``False`` (adults only, 10 betas). The same arguments give the same object
    while the files are unchanged (module docstring)."""
    kid_arg = str(kid_template) if kid_template not in (None, False, True) else bool(kid_template)
    folder = None if standin else str(smpl_dir if smpl_dir is not None else smpl_dir_or_env(None))
    request = (standin, folder, gender, kid_arg)
    with _LOCK:
        key = _REQUESTS.get(request)
        e = _MODELS.get(key) if key else None
        if e is not None and _unchanged(e):
            return e.model
        key, e = _load(smpl_dir, gender, kid_template, standin)
        _REQUESTS[request] = key
        return e.model


def _load(smpl_dir, gender, kid_template, standin) -> tuple[tuple[str, str, str | None], _Entry]:
    """Resolve the files of a request; reuse the model of its key where their bytes are those it was made from."""
    if standin:
        from .standin import standin_dir

        smpl_dir = standin_dir()
    root = resolve_smpl_dir(smpl_dir)
    found = find_model_file(root, gender)
    if kid_template == IF_PRESENT:
        kid_template = find_kid_template(root) is not None
    kid_found = kid_template_path(root, kid_template, found)
    path, kid_path = found.resolve(), kid_found.resolve() if kid_found else None  # what the key and reuse compare
    key = (str(root.resolve()), gender, str(kid_path) if kid_path else None)
    stats = (_stat(path), _stat(kid_path))  # before the reads: a file changed after them is read again next time
    e = _MODELS.get(key)
    same = e is not None and e.path == path and e.kid_path == kid_path
    if same and e.stats == stats:
        return key, e
    data = read_model_bytes(found)
    try:
        kid_sha = hashlib.sha256(kid_path.read_bytes()).hexdigest() if kid_path else None
    except OSError:  # BodyModel names the file in its error
        kid_sha = None
    if same and (e.model.identity["sha256"], e.kid_sha256) == (hashlib.sha256(data).hexdigest(), kid_sha):
        e.stats = stats
        return key, e
    arrays = read_model_file(found, data)
    model = BodyModel(arrays, gender, model_identity(found, arrays, data), kid_found).eval()
    model.requires_grad_(False)
    e = _MODELS[key] = _Entry(model, path, kid_path, stats, kid_sha)
    return key, e


def gendered_model(smpl_dir: str | os.PathLike | None, gender: str, *, standin: bool = False) -> BodyModel:
    """The model of the records' bodies of ``gender``: :func:`body_model` with the kid template where there is one
    (:data:`IF_PRESENT`; the stand-in has one)."""
    return body_model(smpl_dir, gender, IF_PRESENT, standin=standin)


def by_gender(genders: np.ndarray) -> Iterator[tuple[str, np.ndarray]]:
    """(gender name, row indices) of every gender in ``genders`` (N,), indices into :data:`GENDERS`, in that order:
    the one-forward-per-gender batching of every caller."""
    g = np.asarray(genders, np.int64)
    for gi in np.unique(g):
        yield GENDERS[int(gi)], np.flatnonzero(g == gi)


def clear() -> None:
    """Forget every model (the objects stay as they are for whoever holds them)."""
    with _LOCK:
        _MODELS.clear()
        _REQUESTS.clear()
