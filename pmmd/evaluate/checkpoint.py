"""Predictions from a model checkpoint (``--checkpoint``), through ``pmmd.model`` imported only here."""

from __future__ import annotations

import os
from typing import Any, Callable, Sequence

import numpy as np

from pmmd.predictions import PERSON_KEYS


class EvalError(ValueError):
    """A user-facing evaluation error (one line)."""


def checkpoint_warning() -> type[Warning]:
    """The category of a checkpoint that loads unverified (``pmmd.model.checkpoint.CheckpointWarning``;
    ``UserWarning`` where pmmd.model cannot be imported, which :func:`load_predictor` then reports)."""
    try:
        from pmmd.model.checkpoint import CheckpointWarning
    except ImportError:
        return UserWarning
    return CheckpointWarning


def load_predictor(path: str | os.PathLike, device: str = "cpu", score_thresh: float | None = None,
                   smpl_dir: str | os.PathLike | None = None
                   ) -> Callable[[Sequence[dict[str, Any]]], list[list[dict[str, Any]]]]:
    """``records -> per-record person dicts`` from ``pmmd.model.load_checkpoint(path, smpl_dir=smpl_dir).predict``
    on ``device`` (``score_thresh``: the detection threshold; None keeps the model config's)."""
    try:
        from pmmd.model import load_checkpoint
    except ImportError as e:
        raise EvalError(f"--checkpoint needs pmmd.model (load_checkpoint), which this installation lacks ({e})") from None
    if not os.path.isfile(path):
        raise EvalError(f"checkpoint {path} not found")
    try:
        model = load_checkpoint(path, map_location="cpu", smpl_dir=smpl_dir)
    except (OSError, RuntimeError, ValueError, KeyError) as e:  # unreadable or foreign file: one line
        named = str(path) in str(e)  # a CheckpointError names the file itself
        raise EvalError(str(e) if named else f"cannot load checkpoint {path}: {e}") from None

    if device != "cpu":
        import torch

        try:
            model = model.to(torch.device(device))
        except (RuntimeError, AssertionError) as e:  # e.g. cuda without a GPU
            raise EvalError(f"--device {device}: {str(e).splitlines()[0]}") from None
    kw = {} if score_thresh is None else {"score_thresh": float(score_thresh)}

    def predict(records: Sequence[dict[str, Any]]) -> list[list[dict[str, Any]]]:
        per_image = model.predict([r["image"] for r in records], [np.asarray(r["K"], np.float64) for r in records],
                                  **kw)
        if len(per_image) != len(records):
            raise EvalError(f"model.predict returned {len(per_image)} results for {len(records)} images")
        return [[_person(p, r["source"]) for p in persons] for persons, r in zip(per_image, records)]

    return predict


def _person(p: dict[str, Any], source: str) -> dict[str, Any]:
    out = {}
    for key, shape in {**PERSON_KEYS, "betas": None}.items():
        if key not in p:
            raise EvalError(f"model.predict person for {source} has no {key!r}")
        v = p[key]
        v = np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v, np.float64)
        if shape is not None and v.shape != shape or shape is None and v.shape not in ((10,), (11,)):
            raise EvalError(f"model.predict person for {source}: {key!r} has shape {v.shape}")
        if not np.isfinite(v).all():
            raise EvalError(f"model.predict person for {source}: {key!r} is not finite ({v.ravel()[:4].tolist()})")
        out[key] = v if v.ndim else float(v)
    return out
