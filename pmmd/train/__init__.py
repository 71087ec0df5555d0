"""Training (docs/training.md): recipes, dataset mixing, the loop, checkpoints and exact resume, logs, DDP.

Names are imported on first use (PEP 562), so ``from pmmd.train import ConfigError`` (and pmmd-train's
argument and recipe checks) does not import torch."""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "DEFAULTS": "config", "ConfigError": "config", "load_recipe": "config", "parse_override": "config",
    "save_recipe": "config", "MixingSampler": "mixing", "mixing_probabilities": "mixing",
    "NonFiniteError": "loop", "Trainer": "loop",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'pmmd.train' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"pmmd.train.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
