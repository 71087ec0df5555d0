"""Checkpoints: a torch file dict with at least ``model`` (state dict) and ``config`` (the full model config)."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

import torch

from pmmd.io import torch_save

from .config import ModelConfigError


class CheckpointError(ValueError):
    """A file that is not a readable pmmd model checkpoint (the message names it)."""


def checkpoint_dict(model, config: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    """What a checkpoint file holds: ``{"model": state dict, "config": the model config (default
    ``model.config``), "format": "pmmd-model", **extra}`` (the training loop's ``extra``: its resume state)."""
    return {"model": model.state_dict(), "config": model.config if config is None else config,
            "format": "pmmd-model", **extra}


def save_checkpoint(path: str | os.PathLike, model, **extra: Any) -> Path:
    """Write :func:`checkpoint_dict` atomically (:func:`pmmd.io.torch_save`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return torch_save(checkpoint_dict(model, **extra), path)


def export_weights(path: str | os.PathLike, out: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """Write the weights and the model config of a checkpoint (:func:`read_checkpoint`) alone to ``out``, without
    a training run's optimiser, RNG and recipe; (the file written, the source checkpoint)."""
    ckpt = read_checkpoint(path)
    sd = ckpt["model"]
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module."):]: v for k, v in sd.items()}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return torch_save({"model": sd, "config": ckpt["config"], "format": "pmmd-model"}, out), ckpt


def read_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises many kinds for a corrupt or foreign file
        raise CheckpointError(f"{path}: cannot read checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise CheckpointError(f"{path}: not a pmmd model checkpoint (needs 'model' and 'config')")
    return ckpt


def load_checkpoint(path: str | os.PathLike, map_location="cpu", smpl_dir: str | os.PathLike | None = None):
    """The :class:`pmmd.model.PMMD` of a checkpoint, in eval mode (a GPU-made checkpoint loads on CPU);
    ``smpl_dir``: the SMPL folder where the checkpoint's config names none that exists here."""
    from .pmmd import build_model

    ckpt = read_checkpoint(path, map_location)
    config = copy.deepcopy(ckpt["config"])
    if isinstance(config, dict) and isinstance(config.get("backbone"), dict):
        config["backbone"]["weights"] = None  # the checkpoint's own weights replace the ImageNet start
    try:
        model = build_model(config, smpl_dir=smpl_dir)
    except ModelConfigError as e:  # a config this code's schema does not have
        raise CheckpointError(f"{path}: {e}") from None
    sd = ckpt["model"]
    if sd and all(k.startswith("module.") for k in sd):  # saved from a DistributedDataParallel wrapper
        sd = {k[len("module."):]: v for k, v in sd.items()}
    try:
        model.load_state_dict(sd)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit its config ({str(e).splitlines()[0]})") from None
    return model.to(map_location if isinstance(map_location, (str, torch.device)) else "cpu").eval()
