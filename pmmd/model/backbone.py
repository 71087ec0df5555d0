"""ResNet + FPN backbone on torchvision, trained from scratch with real normalisation (never a random FrozenBN)."""

from __future__ import annotations

import os
from typing import Any

import torch
from torch import nn
from torchvision.models import resnet
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

RESNETS = {"resnet18": 512, "resnet34": 512, "resnet50": 2048, "resnet101": 2048}


def norm_layer(kind: str, groups: int = 32):
    """``batchnorm`` (trainable nn.BatchNorm2d, torchvision's choice for weights=None) or ``groupnorm``."""
    if kind == "batchnorm":
        return nn.BatchNorm2d
    if kind == "groupnorm":
        return lambda c: nn.GroupNorm(min(groups, c), c)
    raise ValueError(f"backbone norm must be 'batchnorm' or 'groupnorm', got {kind!r}")


class BackboneWeightsError(ValueError):
    """A ``--backbone-weights`` file that is not a ResNet state dict of the configured depth."""


def load_backbone_weights(body: nn.Module, path: str | os.PathLike) -> None:
    """Load a local ImageNet ResNet state dict (torchvision layout; ``fc.*`` ignored) into the trunk."""
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError) as e:
        raise BackboneWeightsError(f"{path}: cannot read backbone weights ({e})") from None
    if isinstance(sd, dict) and "state_dict" in sd:
        sd = sd["state_dict"]
    if not isinstance(sd, dict):
        raise BackboneWeightsError(f"{path}: not a state dict")
    sd = {k.removeprefix("module."): v for k, v in sd.items() if not k.removeprefix("module.").startswith("fc.")}
    own = {k: v for k, v in body.state_dict().items() if not k.startswith("fc.")}
    missing = [k for k in own if k not in sd and not k.endswith("num_batches_tracked")]
    bad = [k for k in own if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)]
    if missing or bad:
        raise BackboneWeightsError(f"{path}: not a matching ResNet state dict ({len(missing)} missing, "
                                   f"{len(bad)} wrongly shaped tensors, e.g. {(missing + bad)[0]})")
    body.load_state_dict({k: sd[k] for k in own if k in sd}, strict=False)


def build_backbone(cfg: dict[str, Any], weights: str | os.PathLike | None = None) -> BackboneWithFPN:
    """ResNet trunk (all stages trainable) + FPN over C2-C5 with a max-pool P6 ('0'..'3', 'pool'); ``cfg``: the
    model config's ``backbone`` section; ``weights`` (a file) wins over its ``weights``."""
    name = str(cfg["name"])
    if name not in RESNETS:
        raise ValueError(f"backbone name must be one of {sorted(RESNETS)}, got {name!r}")
    body = getattr(resnet, name)(weights=None, norm_layer=norm_layer(str(cfg["norm"])))
    weights = weights or cfg["weights"]
    if weights:
        load_backbone_weights(body, weights)
    c5 = RESNETS[name]
    in_channels = [c5 // 8, c5 // 4, c5 // 2, c5]
    return BackboneWithFPN(body, {"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"}, in_channels,
                           int(cfg["fpn_channels"]), extra_blocks=LastLevelMaxPool())
