"""``maps: deferred``: the loader ships bodies instead of maps and the step draws them (pmmd.augment.deferred); the
targets must be the CPU loader's (``maps: render``) for the same sample and seed, unlabelled bodies included."""


import numpy as np
import pytest
import torch

from pmmd.augment import Pipeline, body_models_for, load_config, sample_rng
from pmmd.data import Step1CropDataset, Step2Dataset, collate, collate_padded, to_target
from pmmd.record import INSTANCE_UNLABELLED, PERSON_FIELD_NAMES
from pmmd.shards import ShardDataset
from pmmd.train.targets import maps_for


pytestmark = pytest.mark.usefixtures("one_thread")

#: deferred depth vs the CPU render: 0 when the vertices are the loader's bit for bit (CPU, the loader's threads);
#: float32 rounding of z otherwise (docs/training.md)
DEPTH_TOL = 1e-6


def _same_targets(cpu: dict, dev: dict) -> None:
    assert set(cpu) == set(dev) - {"gt_body"}
    for k, v in cpu.items():
        if k == "augment":
            assert v["maps"] == "render" and dev[k]["maps"] == "deferred"
        elif k == "depth":
            assert dev[k].dtype == v.dtype and (dev[k] - v).abs().max() <= DEPTH_TOL
        elif torch.is_tensor(v):
            assert dev[k].dtype == v.dtype and dev[k].shape == v.shape, k
            assert torch.equal(dev[k], v) if not v.is_floating_point() else torch.allclose(
                dev[k], v, rtol=0, atol=0, equal_nan=True), k
        else:
            assert dev[k] == v, k


def _draw(ds, targets, images=None):
    maps = maps_for(torch.nn.Module(), {"x": ds})
    images = torch.zeros(1, 3, *targets[0]["valid"].shape) if images is None else images
    maps(images, targets, "cpu")
    return targets


@pytest.fixture(scope="module")
def bodies(agora_sample):
    return body_models_for(ShardDataset(agora_sample))


def _tight_crops():
    """Step-1 crops smaller than the focus body's box (scale < 1 / context): the crop cuts the focus, whose
    truncation the deferred step then estimates."""
    cfg = load_config("augment_step1")
    for op in cfg["ops"]:
        if op["type"] == "SquareCrop":
            op["scale"] = [0.55, 0.75]
    return cfg


@pytest.mark.parametrize("cls, tight", [(Step2Dataset, False), (Step1CropDataset, False), (Step1CropDataset, True)])
def test_deferred_targets_equal_the_cpu_loader(agora_sample, cls, tight):
    cfg = _tight_crops() if tight else load_config(f"augment_step{cls.step}")
    cpu = cls(agora_sample, cfg, seed=5)
    dev = cls(agora_sample, dict(cfg, maps="deferred"), seed=5)
    idx = range(len(cpu)) if cls is Step2Dataset else range(0, len(cpu), 9)
    others = pending = 0
    for i in idx:
        (ia, ta), (ib, tb) = cpu[i], dev[i]
        assert torch.equal(ia, ib) and "instance" not in tb and "depth" not in tb
        assert (tb["visible_pixels"] == -1).all()  # known only once drawn
        cut = tb["deferred_truncation"] > 0  # the canvas cuts these: truncation estimated in the step
        assert torch.isnan(tb["truncation"][cut]).all() and not torch.isnan(ta["truncation"][cut]).any()
        pending += int(cut.sum())
        others += int((tb["deferred_order"] < 0).sum())
        if i == 0:  # dense batches would need every image's draw list padded: refused in one line
            with pytest.raises(ValueError, match="DeferredMaps"):
                collate_padded([(ib, tb)])
        images, targets = collate([(ib, tb)])
        _same_targets(ta, _draw(dev, targets, images)[0])
    if cls is Step1CropDataset and not tight:
        assert others > 0  # the crops' other persons are drawn from their parameters, as 255
    else:
        assert pending > 0


def _with_unlabelled(rec: dict, k: int) -> dict:
    """Person ``k`` becomes a body of the image that is not among the written persons (a converter's reject)."""
    rec = dict(rec)
    keep = np.arange(len(rec["global_orient"])) != k
    for f in PERSON_FIELD_NAMES:
        rec[f] = rec[f][keep]
    inst = rec["instance"].astype(np.int64)
    rec["instance"] = np.where(inst == k + 1, INSTANCE_UNLABELLED, np.where(inst > k + 1, inst - 1, inst)
                               ).astype(np.uint8)
    return rec


@pytest.mark.parametrize("step, image, focus", [(2, 0, None), (2, 2, None), (1, 0, 2)])
def test_stored_unlabelled_bodies_are_merged_exactly(agora_sample, bodies, step, image, focus):
    """Person 1 of the image is stored as an unlabelled body (255, no parameters); Step-1 crops person 2 next to it."""
    cfg = load_config(f"augment_step{step}")
    for op in cfg["ops"]:  # flip and 3D padding fire: the maps move and the scene is mirrored
        if op["type"] in ("HorizontalFlip", "Padding3D"):
            op["p"] = 1.0
    rec = _with_unlabelled(ShardDataset(agora_sample)[image], 1)
    assert (rec["instance"] == INSTANCE_UNLABELLED).sum() > 100
    a = Pipeline(cfg, bodies)(rec, sample_rng(3, 0, image), focus=focus)
    b = Pipeline(dict(cfg, maps="deferred"), bodies)(rec, sample_rng(3, 0, image), focus=focus)
    ta, tb = to_target(a)[1], to_target(b)[1]
    stored = tb["stored_unlabelled_mask"].clone()
    # the stored unlabelled pixels are in the target, in front of or between the bodies
    assert ((ta["instance"] == INSTANCE_UNLABELLED) & stored).sum() > 100
    _same_targets(ta, _draw(None, [tb])[0])


@pytest.mark.parametrize("over, message", [({"min_visible_pixels": 5}, "min_visible_pixels"),
                                           ({"renderer": "raycast"}, "renderer: zbuffer"),
                                           ({"ops": [{"type": "SyntheticOcclusion", "p": 0.5}]}, "SyntheticOcc")])
def test_what_deferred_cannot_give_exactly_is_refused(over, message):
    cfg = dict(load_config("augment_step2"), maps="deferred", **over)
    with pytest.raises(ValueError, match=message):
        Pipeline(cfg)


@pytest.mark.slow
def test_trainer_step_with_deferred_maps_gives_the_same_loss(tmp_path, agora_sample, monkeypatch):
    """One PMMD (model_small) step on CPU: the same loss terms as with maps: render, the depth and mask terms
    included, and the GT bodies posed once per image (the losses reuse the deferred render's forward)."""
    from pmmd.augment.deferred import device
    from pmmd.model.bodies import ModelBodies
    from pmmd.train import load_recipe
    from pmmd.train.build import build
    from pmmd.train.data import build_datasets
    from pmmd.train.loop import Trainer

    calls = []  # GT forwards of the step: the losses' (ModelBodies.pose) and the deferred draw's (device.pose)
    pose, draw_pose = ModelBodies.pose, device.pose
    monkeypatch.setattr(ModelBodies, "pose", lambda self, *a: calls.append(1) or pose(self, *a))
    monkeypatch.setattr(device, "pose", lambda *a: calls.append(1) or draw_pose(*a))
    out = {}
    for maps in ("render", "deferred"):
        cfg = load_recipe("train_step2", ["model=model_small", "batch_size=2", "micro_batch=2", "amp=off",
                                          "data.num_workers=0", f"data.augment_overrides.maps={maps}",
                                          "require_init=false", "optim.warmup_steps=0", "log.tensorboard=false",
                                          "deterministic=true", "data.epoch_samples=2"])
        torch.manual_seed(0)
        model, mcfg = build(cfg)
        tr = Trainer(cfg, model, mcfg, build_datasets(cfg, {"agora": agora_sample}), tmp_path / maps,
                     progress=False)
        calls.clear()
        out[maps] = tr.train_step(iter(tr.data.loader(0)))
        out[maps]["poses"] = len(calls)
    a, b = out["render"], out["deferred"]
    terms = [k for k in a if k.startswith("loss")]
    assert {"loss_depth", "loss_mask"} <= set(terms) and a["loss_depth"] > 0
    for k in terms:
        assert b[k] == pytest.approx(a[k], rel=1e-5, abs=1e-7), k
    assert b["poses"] == 2  # one forward per image, shared by the render and the losses
