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


def write_imagenet_resnet(path, name: str = "resnet18", seed: int = 7) -> dict[str, torch.Tensor]:
    """A torchvision-format ImageNet state dict of ``name`` with random values and the real key names (a randomly
    initialised ``torchvision.models.<name>()`` with its BatchNorm statistics drawn too); written to ``path`` and
    returned."""
    import torchvision

    torch.manual_seed(seed)
    net = getattr(torchvision.models, name)(weights=None)
    sd = net.state_dict()
    for k, v in sd.items():
        if k.endswith("running_mean"):
            v.normal_()
        elif k.endswith("running_var"):
            v.uniform_(0.5, 2.0)
    torch.save(sd, path)
    return sd
