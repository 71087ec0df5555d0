"""Where torchvision publishes its ImageNet ResNet state dicts (the ``url`` of each ``ResNet*_Weights`` enum value of
``torchvision.models.resnet``; tests/model/test_backbone_weights.py checks this table against the installed one).

pmmd never downloads: :func:`weights_hint` is the sentence its errors print so that the user can fetch the file.
Torch-free, so that a command can say it before it imports torch.
"""

from __future__ import annotations

#: backbone name -> ((torchvision weights tag, URL), ...); V1 first: the file mmdetection's ``torchvision://resnet50``
#: (CRMH's initialisation) loads
IMAGENET_WEIGHTS: dict[str, tuple[tuple[str, str], ...]] = {
    "resnet18": (("IMAGENET1K_V1", "https://download.pytorch.org/models/resnet18-f37072fd.pth"),),
    "resnet34": (("IMAGENET1K_V1", "https://download.pytorch.org/models/resnet34-b627a593.pth"),),
    "resnet50": (("IMAGENET1K_V1", "https://download.pytorch.org/models/resnet50-0676ba61.pth"),
                 ("IMAGENET1K_V2", "https://download.pytorch.org/models/resnet50-11ad3fa6.pth")),
    "resnet101": (("IMAGENET1K_V1", "https://download.pytorch.org/models/resnet101-63fe2227.pth"),
                  ("IMAGENET1K_V2", "https://download.pytorch.org/models/resnet101-cd907fc2.pth")),
}


def weights_hint(name: str) -> str:
    """``resnet50-0676ba61.pth (IMAGENET1K_V1, https://...)`` and the other published files of backbone ``name``."""
    files = IMAGENET_WEIGHTS.get(str(name), ())
    return "; ".join(f"{url.rsplit('/', 1)[-1]} ({tag}, {url})" for tag, url in files) or \
        f"no torchvision ImageNet weights are known for {name!r}"
