"""Checkpoints: a torch file dict with at least ``model`` (state dict) and ``config`` (the full model config), and
``sha256``, the checksum of everything else it holds (:func:`content_sha256`), so a changed byte is refused.

A checkpoint is read with ``torch.load(weights_only=True)``: tensors and plain values only, nothing in the file is
imported or called. Its ``config`` is a mapping merged over the schema like any model config, so every key and
value is checked (:func:`pmmd.model.config.load_model_config`); it never names another file to read (``base:``),
and its ``backbone.weights`` is never read again (the checkpoint's own weights replace the ImageNet start).
"""

from __future__ import annotations

import copy
import hashlib
import os
import re
import warnings
from pathlib import Path
from typing import Any

import torch

from pmmd.io import torch_save

from .config import ModelConfigError

SHA256_KEY = "sha256"


class CheckpointError(ValueError):
    """A file that is not a readable pmmd model checkpoint (the message names it)."""


class CheckpointWarning(UserWarning):
    """A checkpoint that loads but whose content cannot be verified (it holds no ``sha256``)."""


def _feed(h, obj: Any) -> None:
    """Hash one value with its type and length, so that different structures never give the same bytes."""
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous().reshape(-1)
        h.update(f"T{t.dtype}{tuple(obj.shape)}:".encode())
        h.update(t.view(torch.uint8).numpy())
    elif isinstance(obj, dict):
        h.update(f"D{len(obj)}:".encode())
        for k, v in obj.items():
            _feed(h, k)
            _feed(h, v)
    elif isinstance(obj, (list, tuple)):
        h.update(f"{'L' if isinstance(obj, list) else 'U'}{len(obj)}:".encode())
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, (set, frozenset)):  # no iteration order to rely on
        h.update(f"S{len(obj)}:".encode())
        for v in sorted(obj, key=repr):
            _feed(h, v)
    elif isinstance(obj, (str, bytes)):
        b = obj.encode() if isinstance(obj, str) else obj
        h.update(f"{'s' if isinstance(obj, str) else 'b'}{len(b)}:".encode())
        h.update(b)
    elif obj is None or isinstance(obj, (bool, int, float, torch.dtype, torch.device)):
        r = repr(obj).encode()
        h.update(f"{type(obj).__name__}{len(r)}:".encode())
        h.update(r)
    else:
        raise TypeError(f"a checkpoint holds tensors and plain values only, not {type(obj).__name__}")


def content_sha256(ckpt: dict[str, Any]) -> str:
    """Hex sha256 of every entry of a checkpoint dict but ``sha256``, in order: tensors by dtype, shape and bytes,
    containers by kind and length, plain values by type and ``repr`` (one walk; no copy of the tensors on the CPU)."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in ckpt.items() if k != SHA256_KEY})
    return h.hexdigest()


def with_sha256(ckpt: dict[str, Any]) -> dict[str, Any]:
    """``ckpt`` with its :func:`content_sha256` as the last entry ``sha256``."""
    out = {k: v for k, v in ckpt.items() if k != SHA256_KEY}
    out[SHA256_KEY] = content_sha256(out)
    return out


def checkpoint_dict(model, config: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    """What a checkpoint file holds: ``{"model": state dict, "config": the model config (default
    ``model.config``), "format": "pmmd-model", **extra, "sha256": content_sha256}`` (``extra``: the training
    loop's resume state)."""
    return with_sha256({"model": model.state_dict(), "config": model.config if config is None else config,
                        "format": "pmmd-model", **extra})


def save_checkpoint(path: str | os.PathLike, model, **extra: Any) -> Path:
    """Write :func:`checkpoint_dict` atomically (:func:`pmmd.io.torch_save`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return torch_save(checkpoint_dict(model, **extra), path)


def export_weights(path: str | os.PathLike, out: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """Write the weights and the model config of a checkpoint (:func:`read_checkpoint`) alone to ``out``, without
    a training run's optimiser, RNG and recipe, with their own ``sha256``; (the file written, the source
    checkpoint)."""
    ckpt = read_checkpoint(path)
    sd = _unwrapped(ckpt["model"])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return torch_save(with_sha256({"model": sd, "config": ckpt["config"], "format": "pmmd-model"}), out), ckpt


def _unwrapped(sd: dict[str, Any]) -> dict[str, Any]:
    """A state dict without the ``module.`` prefix of a DistributedDataParallel wrapper."""
    if sd and all(k.startswith("module.") for k in sd):
        return {k[len("module."):]: v for k, v in sd.items()}
    return sd


def _load_error(path: Path, e: Exception) -> CheckpointError:
    """One line for what ``torch.load`` raised: a refused pickle names the global it asked for (torch's own text
    suggests loading the file with ``weights_only=False``, which would run it)."""
    text = str(e)
    refused = re.search(r"GLOBAL ([\w.]+)", text)
    if refused or "Weights only load failed" in text:
        what = f"names {refused.group(1)}" if refused else "holds something"
        return CheckpointError(f"{path}: refused: its pickle {what}, which is not a tensor or a plain value (pmmd "
                               f"loads checkpoints without running anything from them)")
    first = re.sub(r"\x1b\[[0-9;]*m", "", text).strip().splitlines()
    return CheckpointError(f"{path}: cannot read checkpoint ({type(e).__name__}: {first[0] if first else ''})")


def read_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict[str, Any]:
    """A checkpoint's dict, checked: a mapping with a ``model`` state dict (names to tensors) and a ``config``
    mapping that names no ``base:``, whose ``sha256`` matches its content (:func:`content_sha256`). A file without
    ``sha256`` loads with a :class:`CheckpointWarning`; anything else is a :class:`CheckpointError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises many kinds for a corrupt, foreign or hostile file
        raise _load_error(path, e) from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise CheckpointError(f"{path}: not a pmmd model checkpoint (needs 'model' and 'config')")
    sd = ckpt["model"]
    if not isinstance(sd, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in sd.items()):
        raise CheckpointError(f"{path}: 'model' is not a state dict (a mapping of names to tensors)")
    config = ckpt["config"]
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: 'config' is {type(config).__name__}, not a mapping: a checkpoint holds its "
                              f"whole model config")
    if "base" in config:
        raise CheckpointError(f"{path}: 'config' names base {str(config['base'])[:60]!r}: a checkpoint holds its "
                              f"whole model config and names no other file")
    given = ckpt.get(SHA256_KEY)
    if given is None:
        warnings.warn(f"{path}: no 'sha256' of its content, so a damaged byte would go unnoticed (write it again "
                      f"with pmmd-train export to add one)", CheckpointWarning, stacklevel=2)
    elif given != content_sha256(ckpt):
        raise CheckpointError(f"{path}: its content does not match the 'sha256' written with it: the file is "
                              f"damaged, or was changed without pmmd.model.checkpoint.with_sha256")
    return ckpt


def load_checkpoint(path: str | os.PathLike, map_location="cpu", smpl_dir: str | os.PathLike | None = None):
    """The :class:`pmmd.model.PMMD` of a checkpoint (:func:`read_checkpoint`), in eval mode (a GPU-made checkpoint
    loads on CPU); ``smpl_dir``: the SMPL folder where the checkpoint's config names none that exists here."""
    from .pmmd import build_model

    ckpt = read_checkpoint(path, map_location)
    config = copy.deepcopy(ckpt["config"])
    if isinstance(config.get("backbone"), dict):
        config["backbone"]["weights"] = None  # the checkpoint's own weights replace the ImageNet start
    try:
        model = build_model(config, smpl_dir=smpl_dir)
    except ModelConfigError as e:  # a config this code's schema does not have, or a value out of its range
        raise CheckpointError(f"{path}: {e}") from None
    except (ValueError, TypeError) as e:  # a value the schema allows that a module refuses
        raise CheckpointError(f"{path}: its config builds no model ({str(e).splitlines()[0]})") from None
    try:
        model.load_state_dict(_unwrapped(ckpt["model"]))
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit its config ({str(e).splitlines()[0]})") from None
    return model.to(map_location if isinstance(map_location, (str, torch.device)) else "cpu").eval()
