"""Model test helpers: the small model and the deterministic Step-1 crop config."""

from __future__ import annotations

import torch

from pmmd.augment import load_config


def deterministic_step1(size: int | None = None) -> dict:
    """Step-1 crops without random ops (only the centre-padded square crop, of side ``size`` if given)."""
    cfg = load_config("augment_step1")
    cfg["ops"] = [dict(o, **({"size": size} if size else {})) for o in cfg["ops"] if o["type"] == "SquareCrop"]
    return cfg


def small_model(**over) -> torch.nn.Module:
    from pmmd.model import build_model, load_model_config
    from pmmd.model.config import merge_config

    torch.manual_seed(0)
    return build_model(merge_config(load_model_config("model_small"), over))
