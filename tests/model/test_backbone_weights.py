"""ImageNet backbone initialisation from a local torchvision state dict: every trunk tensor loaded, torchvision's
detection practice for a pretrained trunk (frozen BatchNorm, stem and layer1 frozen), the file checks."""

import hashlib

import pytest
import torch
from torchvision.ops.misc import FrozenBatchNorm2d

from pmmd.model import build_model, load_checkpoint, load_model_config, save_checkpoint
from pmmd.model.backbone import BackboneWeightsError
from pmmd.model.imagenet import IMAGENET_WEIGHTS

from tests.helpers.model import write_imagenet_resnet


def test_the_weights_table_is_the_installed_torchvisions():
    from torchvision.models import resnet

    for name, files in IMAGENET_WEIGHTS.items():
        enum = getattr(resnet, f"ResNet{name.removeprefix('resnet')}_Weights")
        assert [(w.name, w.url) for w in enum] == list(files), name


def test_every_trunk_tensor_loads_and_the_trunk_is_frozen_as_torchvision_does(tmp_path):
    sd = write_imagenet_resnet(tmp_path / "resnet18.pth")
    m = build_model(load_model_config("model_small"), backbone_weights=tmp_path / "resnet18.pth")
    r = m.backbone_report
    body = m.backbone.body
    trunk = {k for k in sd if not k.startswith("fc.") and not k.endswith("num_batches_tracked")}
    assert set(body.state_dict()) == trunk == set(r.loaded) and len(trunk) == 100  # 20 convs + 20 BN x 4 tensors
    assert r.unused == ("fc.weight", "fc.bias")
    assert r.sha256 == hashlib.sha256((tmp_path / "resnet18.pth").read_bytes()).hexdigest()
    assert all(torch.equal(body.state_dict()[k], sd[k]) for k in trunk)
    assert "100 of 100 trunk tensors loaded, 0 missing, 0 unexpected; unused: fc.weight, fc.bias" in r.summary()
    assert isinstance(body.bn1, FrozenBatchNorm2d) and not any(
        isinstance(x, torch.nn.BatchNorm2d) for x in body.modules())
    trainable = {n.split(".")[0] for n, p in body.named_parameters() if p.requires_grad}
    assert trainable == {"layer2", "layer3", "layer4"}  # torchvision's default: 3 trainable stages
    assert m.config["backbone"] == {**load_model_config("model_small")["backbone"], "norm": "frozen_batchnorm",
                                    "trainable_layers": 3, "weights": str(tmp_path / "resnet18.pth")}

    save_checkpoint(tmp_path / "ckpt.pt", m)
    (tmp_path / "resnet18.pth").unlink()  # a checkpoint needs its ImageNet start no more
    back = load_checkpoint(tmp_path / "ckpt.pt")
    assert isinstance(back.backbone.body.bn1, FrozenBatchNorm2d) and back.backbone_report is None
    assert all(torch.equal(v, m.state_dict()[k]) for k, v in back.state_dict().items())


def test_trainable_layers_and_norm_are_keys(tmp_path):
    write_imagenet_resnet(tmp_path / "resnet18.pth")
    cfg = load_model_config({"base": "model_small", "backbone": {"trainable_layers": 5, "norm": "batchnorm"}})
    m = build_model(cfg, backbone_weights=tmp_path / "resnet18.pth")
    assert isinstance(m.backbone.body.bn1, torch.nn.BatchNorm2d)
    assert all(p.requires_grad for p in m.backbone.body.parameters())
    m = build_model({"base": "model_small", "backbone": {"trainable_layers": 0}}, backbone_weights=tmp_path /
                    "resnet18.pth")
    assert not any(p.requires_grad for p in m.backbone.body.parameters())
    with pytest.raises(ValueError, match=r"trainable_layers' must be an integer in \[0, 5\]"):
        build_model({"base": "model_small", "backbone": {"trainable_layers": 6}})


def test_without_weights_every_stage_trains_with_batchnorm():
    m = build_model("model_small")
    assert m.backbone_report is None and m.config["backbone"]["norm"] == "batchnorm"
    assert m.config["backbone"]["trainable_layers"] == 5
    assert isinstance(m.backbone.body.bn1, torch.nn.BatchNorm2d)
    assert all(p.requires_grad for p in m.backbone.parameters())


def test_wrong_files_are_one_line_errors(tmp_path):
    with pytest.raises(BackboneWeightsError, match=r"nope.pth: no such file .*resnet18-f37072fd.pth .*"
                                                   r"https://download.pytorch.org/models/resnet18-f37072fd.pth"):
        build_model("model_small", backbone_weights=tmp_path / "nope.pth")
    write_imagenet_resnet(tmp_path / "resnet34.pth", "resnet34")  # deeper: extra blocks, same shapes
    with pytest.raises(BackboneWeightsError, match=r"not a torchvision resnet18 state dict \(0 missing, 0 wrongly "
                                                   r"shaped, \d+ unexpected tensors, e.g. layer1.2"):
        build_model("model_small", backbone_weights=tmp_path / "resnet34.pth")
    write_imagenet_resnet(tmp_path / "resnet50.pth", "resnet50")
    with pytest.raises(BackboneWeightsError, match="wrongly shaped"):
        build_model("model_small", backbone_weights=tmp_path / "resnet50.pth")
    torch.save({"conv1.weight": torch.zeros(3)}, tmp_path / "bad.pth")
    with pytest.raises(BackboneWeightsError, match="bad.pth: not a torchvision resnet18 state dict"):
        build_model("model_small", backbone_weights=tmp_path / "bad.pth")
    (tmp_path / "text.pth").write_text("not torch")
    with pytest.raises(BackboneWeightsError, match="cannot read backbone weights"):
        build_model("model_small", backbone_weights=tmp_path / "text.pth")
