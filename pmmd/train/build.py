"""The recipe's model: its config (named, file or dict) with the recipe's loss weights, the builder, init weights."""

from __future__ import annotations

import copy
import importlib
import os
from pathlib import Path
from typing import Any, Callable, Mapping

import torch

from pmmd.model.backbone import BackboneWeightsError
from pmmd.model.bodies import ModelBodies
from pmmd.model.checkpoint import CheckpointError, read_checkpoint
from pmmd.model.config import ModelConfigError, load_model_config
from pmmd.model.pmmd import build_model

from .checkpoint import resolve_checkpoint
from .config import ConfigError


def model_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The model config dict of a recipe, with ``losses:`` weights applied (only terms the model has). PMMD's
    config (``model_builder`` :func:`pmmd.model.build_model`) is complete and checked key by key
    (:func:`pmmd.model.load_model_config`); another builder's is its mapping as given, over its ``base:``."""
    spec = cfg["model"]
    try:
        mcfg = load_model_config(spec, strict=model_builder(cfg) is build_model)
    except FileNotFoundError as e:  # names the shipped configs
        raise ConfigError(f"model config {spec!r}: {e}") from None
    except ModelConfigError as e:
        raise ConfigError(str(e)) from None
    if cfg["losses"]:
        terms = mcfg.get("losses")
        if not isinstance(terms, dict):
            raise ConfigError(f"model config {spec!r} has no losses: table to set weights in")
        for k, w in cfg["losses"].items():
            # the model config names a term without its "loss_" prefix (depth -> loss_depth)
            name = k if k in terms else k.removeprefix("loss_")
            if name not in terms:
                known = ", ".join(f"loss_{t}" for t in terms)
                raise ConfigError(f"losses.{k}: the model has no such loss term (its terms: {known})")
            terms[name] = float(w)
    return mcfg


def model_builder(cfg: Mapping[str, Any]) -> Callable[[dict], torch.nn.Module]:
    """The callable named by ``model_builder`` ("package.module:function")."""
    name = str(cfg["model_builder"])
    mod, sep, fn = name.partition(":")
    if not sep:
        raise ConfigError(f"model_builder {name!r} is not 'module:function'")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"model_builder {name!r} cannot be imported ({e})") from None


def build(cfg: Mapping[str, Any], smpl_dir: str | os.PathLike | None = None
          ) -> tuple[torch.nn.Module, dict[str, Any]]:
    """(model, model config) of a recipe; weights from ``init`` when it names a checkpoint or run folder. A model
    with body models (:class:`pmmd.model.bodies.ModelBodies`) gets ``smpl_dir``, the SMPL folder where its config
    names none that exists here."""
    mcfg = model_config(cfg)
    init = read_init(cfg["init"]) if cfg["init"] else None
    if init is not None and model_builder(cfg) is build_model:
        inherit_backbone(mcfg, init[1]["config"])
    torch.manual_seed(int(cfg["seed"]))  # the same initial weights on every rank and every run
    try:
        model = model_builder(cfg)(copy.deepcopy(mcfg))
    except BackboneWeightsError as e:
        raise ConfigError(str(e)) from None
    if smpl_dir is not None and isinstance(getattr(model, "bodies", None), ModelBodies):
        model.bodies = ModelBodies(model.bodies.spec, smpl_dir)
    if init is not None:
        init_weights(model, *init)
    return model, mcfg


def inherit_backbone(mcfg: dict[str, Any], init_config: Any) -> None:
    """A model config's automatic backbone keys (``norm: auto``, ``trainable_layers: null``) take the ``--init``
    checkpoint's resolved ones: a run started from an ImageNet-initialised step keeps its frozen BatchNorm and
    frozen stages (and its checkpoint's keys fit)."""
    theirs = init_config.get("backbone") if isinstance(init_config, dict) else None
    if not isinstance(theirs, dict):
        return
    ours = mcfg["backbone"]
    for key, auto in (("norm", "auto"), ("trainable_layers", None)):
        if ours.get(key) == auto and theirs.get(key, auto) != auto:
            ours[key] = theirs[key]


def read_init(source: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """(path, contents) of the checkpoint ``init`` names (a file, or a run folder's final one)."""
    try:
        path = resolve_checkpoint(source)
    except FileNotFoundError as e:
        raise ConfigError(f"init: {e}") from None
    try:
        return path, read_checkpoint(path)
    except CheckpointError as e:
        raise ConfigError(f"init: {e}") from None


def init_weights(model: torch.nn.Module, path: Path, state: dict[str, Any]) -> Path:
    """Load the "model" weights of an init checkpoint (:func:`read_init`) into ``model``, all keys matching."""
    try:
        result = model.load_state_dict(state["model"], strict=False)
    except RuntimeError as e:
        raise ConfigError(f"init: {path} does not fit this model ({str(e).splitlines()[-1].strip()})") from None
    if result.missing_keys or result.unexpected_keys:
        bad = (result.missing_keys or result.unexpected_keys)[0]
        raise ConfigError(f"init: {path} does not fit this model ({len(result.missing_keys)} missing, "
                          f"{len(result.unexpected_keys)} unexpected keys, e.g. {bad})")
    return path
