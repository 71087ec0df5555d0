"""ResNet + FPN backbone on torchvision: from scratch with trainable normalisation, or from a local ImageNet state
dict the way torchvision's detection models use a pretrained trunk (frozen BatchNorm, the lower stages frozen)."""

from __future__ import annotations

import copy
import hashlib
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torchvision.models import resnet
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool
from torchvision.ops.misc import FrozenBatchNorm2d

from .imagenet import weights_hint

RESNETS = {"resnet18": 512, "resnet34": 512, "resnet50": 2048, "resnet101": 2048}
NORMS = ("auto", "batchnorm", "frozen_batchnorm", "groupnorm")
# torchvision's _resnet_fpn_extractor: the trunk's stages from the top; trainable_layers = how many train
STAGES = ("layer4", "layer3", "layer2", "layer1", "conv1")


def norm_layer(kind: str, groups: int = 32):
    """``batchnorm`` (trainable nn.BatchNorm2d, torchvision's choice for weights=None), ``frozen_batchnorm``
    (torchvision's FrozenBatchNorm2d, its choice for a pretrained detection trunk) or ``groupnorm``."""
    if kind == "batchnorm":
        return nn.BatchNorm2d
    if kind == "frozen_batchnorm":
        return FrozenBatchNorm2d
    if kind == "groupnorm":
        return lambda c: nn.GroupNorm(min(groups, c), c)
    raise ValueError(f"backbone norm must be one of {', '.join(NORMS[1:])}, got {kind!r}")


def resolve_backbone_config(cfg: dict[str, Any], weights: str | os.PathLike | None = None) -> dict[str, Any]:
    """The ``backbone`` section with its automatic values made explicit (what a checkpoint's config records).

    ``weights`` (a file) wins over ``cfg["weights"]``. With weights, ``norm: auto`` is ``frozen_batchnorm`` and
    ``trainable_layers: null`` is 3 (torchvision's detection defaults); without, they are ``batchnorm`` and 5
    (every stage trains, torchvision's ``weights=None`` practice).
    """
    out = copy.deepcopy(cfg)
    if weights:
        out["weights"] = str(weights)
    pretrained = bool(out["weights"])
    if out["norm"] == "auto":
        out["norm"] = "frozen_batchnorm" if pretrained else "batchnorm"
    if out["trainable_layers"] is None:
        out["trainable_layers"] = 3 if pretrained else len(STAGES)
    n = out["trainable_layers"]
    if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= len(STAGES):
        raise ValueError(f"backbone trainable_layers must be an integer in 0..{len(STAGES)}, got {n!r}")
    return out


class BackboneWeightsError(ValueError):
    """A ``--backbone-weights`` file that is missing or not a ResNet state dict of the configured depth."""


@dataclass(frozen=True)
class WeightsReport:
    """What :func:`load_backbone_weights` did: the file, its sha256, the trunk tensors it set and the file's
    tensors it left (``fc.*``, the ImageNet classifier; ``num_batches_tracked`` counters are neither)."""

    path: str
    sha256: str
    loaded: tuple[str, ...]
    unused: tuple[str, ...] = field(default_factory=tuple)

    def summary(self) -> str:
        return (f"backbone weights {Path(self.path).name} (sha256 {self.sha256}): {len(self.loaded)} of "
                f"{len(self.loaded)} trunk tensors loaded, 0 missing, 0 unexpected; unused: "
                f"{', '.join(self.unused) or 'none'}")


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_backbone_weights(body: nn.Module, path: str | os.PathLike, name: str = "resnet50") -> WeightsReport:
    """Load a local ImageNet ResNet state dict (torchvision layout) into the trunk ``body``, a torchvision
    ``resnet.<name>``: every trunk tensor must be in the file with its shape, and the file may hold nothing but
    those, ``fc.*`` and BatchNorm ``num_batches_tracked`` counters (else a :class:`BackboneWeightsError`)."""
    if not Path(path).is_file():
        raise BackboneWeightsError(f"backbone weights {path}: no such file (pmmd never downloads; torchvision "
                                   f"publishes {name} as {weights_hint(name)})")
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError) as e:  # foreign or corrupt
        raise BackboneWeightsError(f"{path}: cannot read backbone weights ({str(e).splitlines()[0]})") from None
    if isinstance(sd, dict) and "state_dict" in sd:
        sd = sd["state_dict"]
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise BackboneWeightsError(f"{path}: not a state dict of tensors")
    sd = {k.removeprefix("module."): v for k, v in sd.items() if not k.endswith("num_batches_tracked")}
    own = {k: v for k, v in body.state_dict().items() if not k.endswith("num_batches_tracked")
           and not k.startswith("fc.")}
    missing = [k for k in own if k not in sd]
    bad = [k for k in own if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)]
    unexpected = [k for k in sd if k not in own and not k.startswith("fc.")]
    if missing or bad or unexpected:
        first = (missing + bad + unexpected)[0]
        raise BackboneWeightsError(f"{path}: not a torchvision {name} state dict ({len(missing)} missing, "
                                   f"{len(bad)} wrongly shaped, {len(unexpected)} unexpected tensors, e.g. {first})")
    body.load_state_dict({k: sd[k] for k in own}, strict=False)  # strict but for fc.* and the counters
    return WeightsReport(str(path), file_sha256(path), tuple(own), tuple(k for k in sd if k.startswith("fc.")))


def freeze_stages(body: nn.Module, trainable_layers: int) -> None:
    """torchvision's rule: only the top ``trainable_layers`` of layer4 ... layer1, conv1 train (5: also bn1)."""
    train = list(STAGES[:trainable_layers]) + (["bn1"] if trainable_layers == len(STAGES) else [])
    for name, p in body.named_parameters():
        if not any(name.startswith(s) for s in train):
            p.requires_grad_(False)


def build_backbone(cfg: dict[str, Any]) -> tuple[BackboneWithFPN, WeightsReport | None]:
    """ResNet trunk + FPN over C2-C5 with a max-pool P6 ('0'..'3', 'pool') and the report of the ImageNet weights
    loaded (None without); ``cfg``: the model config's ``backbone`` section after :func:`resolve_backbone_config`."""
    name = str(cfg["name"])
    if name not in RESNETS:
        raise ValueError(f"backbone name must be one of {sorted(RESNETS)}, got {name!r}")
    body = getattr(resnet, name)(weights=None, norm_layer=norm_layer(str(cfg["norm"])))
    report = load_backbone_weights(body, cfg["weights"], name) if cfg["weights"] else None
    if int(cfg["trainable_layers"]) < len(STAGES):
        freeze_stages(body, int(cfg["trainable_layers"]))
    c5 = RESNETS[name]
    in_channels = [c5 // 8, c5 // 4, c5 // 2, c5]
    fpn = BackboneWithFPN(body, {"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"}, in_channels,
                          int(cfg["fpn_channels"]), extra_blocks=LastLevelMaxPool())
    return fpn, report
