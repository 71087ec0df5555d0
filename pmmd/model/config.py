"""Model configs: pipelines/model_*.yaml, with ``base:`` inheritance (a small config overrides the full one)."""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

from pmmd.configs import load_config


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def load_model_config(config: dict | str | os.PathLike | None = None) -> dict[str, Any]:
    """A complete model config from a dict, a YAML path or a name in ``pipelines/`` ("model_pmmd", "model_small").

    The named-file lookup is :func:`pmmd.configs.load_config`'s (one place to change it). A config with
    ``base: NAME`` is that base with the config's keys merged over it (nested dicts key by key).
    """
    cfg = load_config(config, "model_pmmd")
    if not isinstance(cfg, dict):
        raise ValueError(f"model config {config!r} is not a mapping")
    base = cfg.pop("base", None)
    if base:
        cfg = _merge(load_model_config(base), cfg)
    return cfg


def config_name(config: Any) -> str:
    return Path(str(config)).stem if isinstance(config, (str, os.PathLike)) else "dict"
