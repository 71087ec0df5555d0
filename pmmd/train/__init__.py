"""Training (docs/training.md): recipes, dataset mixing, the loop, checkpoints and exact resume, logs, DDP.

Names are imported on first use (PEP 562), so ``from pmmd.train import ConfigError`` (and pmmd-train's
argument and recipe checks) does not import torch."""

from __future__ import annotations

from pmmd.lazy import lazy_namespace

_WHERE = {
    "DEFAULTS": "config", "ConfigError": "config", "load_recipe": "config", "parse_override": "config",
    "save_recipe": "config", "MixingSampler": "mixing", "mixing_probabilities": "mixing",
    "NonFiniteError": "loop", "Trainer": "loop",
}
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_namespace(__name__, _WHERE)
