"""Training checkpoints: atomic files (:func:`pmmd.io.torch_save`), every N steps and at each epoch end, the last K
kept plus ``best.pt``; ``final.pt`` at the end of a run.

A file holds what ``pmmd.model.load_checkpoint`` needs ("model" state_dict, "config" model config) and the
training state for an exact resume: optimiser, AMP scaler, RNG states of every rank, epoch, step within the
epoch (the sampler position), global step, best metric and the recipe.
"""

from __future__ import annotations

import os
import random
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pmmd.io import torch_save

STEP_RE = re.compile(r"^step-(\d{8})\.pt$")


def rng_state() -> dict[str, Any]:
    """This process's Python, NumPy, torch CPU and CUDA generator states (plain types and tensors only, so a
    checkpoint loads with ``torch.load(weights_only=True)``)."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    return {"python": random.getstate(), "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss,
                                                    gauss],
            "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None}


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    torch.set_rng_state(state["torch"])
    if state.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def step_checkpoints(folder: str | os.PathLike) -> list[Path]:
    """``step-XXXXXXXX.pt`` files of ``folder``, oldest first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if STEP_RE.match(p.name))


class CheckpointManager:
    """Writes ``step-<global step>.pt`` (keeping the last ``keep_last``), ``best.pt`` and ``final.pt``."""

    def __init__(self, folder: str | os.PathLike, keep_last: int = 3) -> None:
        self.folder = Path(folder)
        self.keep_last = max(1, int(keep_last))

    def save(self, state: dict[str, Any], step: int) -> Path:
        self.folder.mkdir(parents=True, exist_ok=True)
        path = torch_save(state, self.folder / f"step-{step:08d}.pt")
        for old in step_checkpoints(self.folder)[:-self.keep_last]:
            old.unlink()
        return path

    def save_named(self, state: dict[str, Any], name: str) -> Path:
        self.folder.mkdir(parents=True, exist_ok=True)
        return torch_save(state, self.folder / f"{name}.pt")

    def latest(self) -> Path | None:
        found = step_checkpoints(self.folder)
        return found[-1] if found else None


def run_checkpoint(path: str | os.PathLike) -> tuple[Path, str | None]:
    """The checkpoint a ``--checkpoint`` argument names: a file as it is, or for a pmmd-train run folder its
    ``checkpoints/best.pt`` (the best validation), else ``checkpoints/final.pt``; with the sentence saying which
    (None for a file)."""
    p = Path(path)
    if p.is_dir():
        for folder in (p / "checkpoints", p):
            for name, why in (("best.pt", "the best validation checkpoint"), ("final.pt", "the run's last one")):
                if (folder / name).is_file():
                    return folder / name, f"{path}: using {folder / name} ({why})"
        raise FileNotFoundError(f"{path}: a folder without checkpoints/best.pt or checkpoints/final.pt (a pmmd-train "
                                f"run that has not finished an epoch: give one of its checkpoints/step-*.pt)")
    return p, None


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """A checkpoint file, or the one a run folder ends with (``final.pt``, else its latest ``step-*.pt``)."""
    p = Path(path)
    if p.is_file():
        return p
    for folder in (p / "checkpoints", p):
        if (folder / "final.pt").is_file():
            return folder / "final.pt"
        found = step_checkpoints(folder)
        if found:
            return found[-1]
    raise FileNotFoundError(f"no checkpoint at {path} (neither a file nor a run folder with checkpoints)")
