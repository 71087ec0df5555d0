"""Model configs: ``pipelines/model_pmmd.yaml`` is the schema and holds every default (each key commented); a
loaded config is that schema with the user's keys merged over it, key by key, and a key the schema lacks is a
:class:`ModelConfigError`. ``base: NAME`` (``pipelines/model_small.yaml``) merges a config over another one."""

from __future__ import annotations

import copy
import difflib
import os
from pathlib import Path
from typing import Any

from pmmd.configs import load_config, read_config

SCHEMA = "model_pmmd"  # the shipped config that names every key and holds its default


class ModelConfigError(ValueError):
    """A model config key the schema does not have, or a mapping where a value belongs (one line, for the user)."""


def _unknown(key: str, known: list[str], prefix: str) -> ModelConfigError:
    name = key.rsplit(".", 1)[-1]
    near = difflib.get_close_matches(name, known, n=3, cutoff=0.5) or sorted(known)
    return ModelConfigError(f"unknown model config key '{key}' (nearest known: "
                            f"{', '.join(prefix + k for k in near)})")


def merge_config(base: dict[str, Any], over: dict[str, Any], *, strict: bool = True,
                 prefix: str = "") -> dict[str, Any]:
    """``over`` merged over ``base`` (nested mappings key by key, everything else replaced; both left as they are).

    ``strict``: every key of ``over``, at any depth, must be one of ``base`` and a mapping must meet a mapping,
    else a :class:`ModelConfigError` naming the dotted key (``prefix`` is the dotted path of ``base``)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        key = f"{prefix}{k}"
        if strict and k not in base:
            raise _unknown(key, [str(b) for b in base], prefix)
        if isinstance(out.get(k), dict):
            if not isinstance(v, dict):
                if strict:
                    raise ModelConfigError(f"model config key '{key}' must be a mapping, got {v!r}")
                out[k] = copy.deepcopy(v)
                continue
            out[k] = merge_config(out[k], v, strict=strict, prefix=key + ".")
        elif strict and isinstance(v, dict) and k in base:
            raise ModelConfigError(f"model config key '{key}' takes a value, not a mapping")
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_model_config(config: dict | str | os.PathLike | None = None, *, strict: bool = True) -> dict[str, Any]:
    """The complete model config of a dict, a YAML path or a name in ``pipelines/`` (``model_pmmd``,
    ``model_small``; None: ``model_pmmd``).

    The named-file lookup is :func:`pmmd.configs.load_config`'s. The config's keys are merged over its ``base:``
    (a name or path, itself loaded this way) or, without one, over the schema :data:`SCHEMA`; an unknown key is a
    :class:`ModelConfigError`. ``strict=False`` loads another builder's config (``pmmd-train``'s
    ``model_builder``): its keys over its ``base:`` only, unchecked.
    """
    if config is not None and not isinstance(config, (str, os.PathLike, dict)):
        raise ModelConfigError(f"model config {str(config)[:60]!r} is {type(config).__name__}: give a name in "
                               "pipelines/, a YAML path or a mapping")
    cfg = load_config(config, SCHEMA)
    if not isinstance(cfg, dict):
        raise ModelConfigError(f"model config {config!r} is not a mapping")
    base = cfg.pop("base", None)
    if base:
        parent = load_model_config(base, strict=strict)
    else:
        parent = read_config(SCHEMA) if strict else {}
    return merge_config(parent, cfg, strict=strict)


def config_name(config: Any) -> str:
    return Path(str(config)).stem if isinstance(config, (str, os.PathLike)) else "dict"
