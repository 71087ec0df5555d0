"""The recipe's model: its config (named, file or dict) with the recipe's loss weights, the builder, init weights."""

from __future__ import annotations

import copy
import importlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from pmmd.model.config import ModelConfigError, load_model_config

from .config import ConfigError, augment_config, recipe_canvas

if TYPE_CHECKING:
    import torch


def model_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The model config dict of a recipe, with ``losses:`` weights applied (only terms the model has). PMMD's
    config (``model_builder`` :func:`pmmd.model.build_model`) is complete and checked key by key
    (:func:`pmmd.model.load_model_config`); another builder's is its mapping as given, over its ``base:``."""
    spec = cfg["model"]
    check_builder_name(cfg)
    try:
        mcfg = load_model_config(spec, strict=builder_name(cfg) == "pmmd")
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
    apply_canvas(cfg, mcfg)
    return mcfg


def apply_canvas(cfg: Mapping[str, Any], mcfg: dict[str, Any]) -> None:
    """Give the model config the recipe's canvas (:func:`pmmd.train.config.recipe_canvas`): ``predict.canvas`` and
    ``canonical_focal`` (:func:`pmmd.geometry.canonical_focal_for`), so the checkpoint predicts at the canvas it was
    trained on with the f0 of its targets. A model config that names another canvas or f0 is refused: the recipe's
    ``canvas`` sets training, validation and inference alike. Step 1: the model's f0 must be its targets'."""
    from pmmd.geometry.canonical import CANONICAL_FOCAL, CANVAS_SIZE

    if "canonical_focal" not in mcfg:  # another builder's config, without PMMD's canonical camera
        return
    f0 = float(mcfg["canonical_focal"])
    aug = augment_config(dict(cfg))  # refuses an augment config whose f0 disagrees with its canvas
    want = float(aug.get("canonical_focal", CANONICAL_FOCAL))  # the targets' f0: canonical_focal_for(canvas)
    size = recipe_canvas(dict(cfg), aug)
    if size is None:
        if f0 != want:
            raise ConfigError(f"the model's canonical_focal ({f0:g}) is not its targets' ({want:g}, the augment "
                              f"config's): the translation targets would be read at the wrong focal")
        return
    have = tuple(int(v) for v in mcfg.get("predict", {}).get("canvas", CANVAS_SIZE))
    if have not in (tuple(CANVAS_SIZE), size):
        raise ConfigError(f"the model's predict.canvas is {have[0]} x {have[1]} but the recipe trains at "
                          f"{size[0]} x {size[1]}: set the recipe's canvas (it sets training, validation and "
                          f"prediction alike)")
    if f0 not in (CANONICAL_FOCAL, want):
        raise ConfigError(f"the model's canonical_focal is {f0:g}: on a Step-2 canvas it follows the canvas "
                          f"({want:g} on {size[0]} x {size[1]}); set the recipe's canvas instead")
    mcfg.setdefault("predict", {})["canvas"] = list(size)
    mcfg["canonical_focal"] = want


#: model builders by name: a recipe's ``model_builder`` names one; nothing a recipe says is ever imported or called.
#: pmmd's own entries are ``module:function`` of pmmd, imported when first used (so the recipe checks import no torch).
BUILDERS: dict[str, Callable[[dict], "torch.nn.Module"] | str] = {"pmmd": "pmmd.model.pmmd:build_model"}
#: other spellings of a registered name (run folders written with the module path of PMMD's builder)
ALIASES = {"pmmd.model:build_model": "pmmd"}
#: entry-point group through which an installed package registers builders of its own
ENTRY_POINTS = "pmmd.model_builders"


def builder_name(cfg: Mapping[str, Any]) -> str:
    """The registered name the recipe's ``model_builder`` stands for (an alias resolved)."""
    name = str(cfg["model_builder"])
    return ALIASES.get(name, name)


def register_builder(name: str, builder: Callable[[dict], "torch.nn.Module"]) -> None:
    """Make ``builder`` (model config dict -> ``nn.Module`` with PMMD's training contract, docs/training.md) the
    model that ``model_builder: NAME`` builds. Called by code, never by a recipe; an installed package can do the same
    through an entry point of group ``pmmd.model_builders`` (``NAME = "package.module:function"``)."""
    if name in BUILDERS and _resolve(BUILDERS[name]) is not builder:
        raise ValueError(f"model builder {name!r} is already registered")
    BUILDERS[name] = builder


def _resolve(entry: Callable[[dict], "torch.nn.Module"] | str) -> Callable[[dict], "torch.nn.Module"]:
    if isinstance(entry, str):  # one of pmmd's own entries, never a recipe's value
        module, _, fn = entry.partition(":")
        return getattr(importlib.import_module(module), fn)
    return entry


def _entry_points() -> dict[str, Any]:
    """The installed plug-ins' builders by name (entry points of group :data:`ENTRY_POINTS`), not yet loaded."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINTS)}


def check_builder_name(cfg: Mapping[str, Any]) -> None:
    """ConfigError unless the recipe's ``model_builder`` is a registered name (nothing is imported to check it)."""
    name, plugins = builder_name(cfg), _entry_points()
    if name not in BUILDERS and name not in plugins:
        raise ConfigError(f"model_builder {name!r} is not a registered model builder (known: "
                          f"{', '.join(sorted(set(BUILDERS) | set(plugins)))}); builders are registered by code or by "
                          f"an installed package's {ENTRY_POINTS!r} entry point, never imported from a recipe")


def model_builder(cfg: Mapping[str, Any]) -> Callable[[dict], "torch.nn.Module"]:
    """The builder that the recipe's ``model_builder`` names (:data:`BUILDERS`, or an installed entry point of group
    :data:`ENTRY_POINTS`); ConfigError for any other value, which is never imported."""
    check_builder_name(cfg)
    name = builder_name(cfg)
    if name in BUILDERS:
        return _resolve(BUILDERS[name])
    ep = _entry_points()[name]
    try:
        return ep.load()
    except Exception as e:  # an installed plug-in that is broken
        raise ConfigError(f"model_builder {name!r}: its entry point {ep.value} fails to load ({e})") from None


def build(cfg: Mapping[str, Any], smpl_dir: str | os.PathLike | None = None
          ) -> tuple["torch.nn.Module", dict[str, Any]]:
    """(model, model config) of a recipe; weights from ``init`` when it names a checkpoint or run folder. A model
    with body models (:class:`pmmd.model.bodies.ModelBodies`) gets ``smpl_dir``, the SMPL folder where its config
    names none that exists here."""
    import torch

    from pmmd.model.backbone import BackboneWeightsError
    from pmmd.model.bodies import ModelBodies

    mcfg = model_config(cfg)
    init = read_init(cfg["init"]) if cfg["init"] else None
    if init is not None and builder_name(cfg) == "pmmd":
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
    from pmmd.model.checkpoint import CheckpointError, read_checkpoint

    from .checkpoint import resolve_checkpoint

    try:
        path = resolve_checkpoint(source)
    except FileNotFoundError as e:
        raise ConfigError(f"init: {e}") from None
    try:
        return path, read_checkpoint(path)
    except CheckpointError as e:
        raise ConfigError(f"init: {e}") from None


def init_weights(model: "torch.nn.Module", path: Path, state: dict[str, Any]) -> Path:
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
