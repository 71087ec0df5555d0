"""One canvas key: a Step-2 recipe's canvas sets training, validation and the checkpoint's inference alike."""

from __future__ import annotations

import pytest
import torch

from pmmd.train.build import model_config
from pmmd.train.config import ConfigError, augment_config, load_recipe, recipe_canvas


def padding(aug: dict) -> dict:
    return next(op for op in aug["ops"] if op["type"] == "Padding3D")


def test_the_canvas_key_sets_augmentation_validation_and_the_model():
    cfg = load_recipe("train_tiny", ["canvas=[256, 416]"])
    assert recipe_canvas(cfg) == (256, 416)
    for evaluation in (False, True):
        aug = augment_config(cfg, evaluation)
        assert padding(aug)["size"] == [256, 416] and aug["canonical_focal"] == 500.0
    assert padding(augment_config(cfg, True))["p"] == 0.0  # validation fits and centres on the same canvas
    mcfg = model_config(cfg)
    assert mcfg["predict"]["canvas"] == [256, 416] and mcfg["canonical_focal"] == 500.0


def test_the_paper_canvas_is_unchanged():
    for name in ("train_step2", "train_tiny"):
        cfg = load_recipe(name)
        mcfg = model_config(cfg)
        assert recipe_canvas(cfg) == (512, 832) and mcfg["predict"]["canvas"] == [512, 832]
        assert mcfg["canonical_focal"] == 1000.0 and augment_config(cfg)["canonical_focal"] == 1000.0


def test_a_padding3d_size_alone_moves_the_inference_canvas_with_it():
    """Setting only the training canvas (the augment config's Padding3D size) used to leave the model predicting
    at 512 x 832: the canvas of the training data now travels into the model config."""
    over = ['data.augment_overrides={ops: [{type: Padding3D, size: [320, 512], p: 0.5}]}']
    cfg = load_recipe("train_tiny", over)
    mcfg = model_config(cfg)
    assert mcfg["predict"]["canvas"] == [320, 512] and mcfg["canonical_focal"] == pytest.approx(1000 * 512 / 832)


@pytest.mark.parametrize("overrides, message", [
    (["canvas=[256, 416]", "model.predict.canvas=[300, 400]"], "the model's predict.canvas is 300 x 400"),
    (["canvas=[256, 416]", "model.canonical_focal=800"], "the model's canonical_focal is 800"),
    (["canvas=[256, 416]", "data.augment_overrides={canonical_focal: 700.0}"], "canonical_focal is 700"),
    (["canvas=[256]"], "'canvas' must be [H, W]"),
    (["canvas=[16, 416]"], "'canvas' must be [H, W]"),
    (["canvas=[256.5, 416]"], "'canvas' must be [H, W]"),
    (["data.augment_overrides={ops: [{type: HorizontalFlip, p: 0.5}]}"], "needs one Padding3D op"),
])
def test_a_canvas_that_disagrees_is_one_line(overrides, message):
    with pytest.raises(ConfigError) as e:
        model_config(load_recipe("train_tiny", overrides))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_step1_takes_no_canvas_and_its_focal_must_be_its_targets():
    with pytest.raises(ConfigError, match="Step-2 canvas"):
        load_recipe("train_step1", ["canvas=[256, 416]"])
    assert recipe_canvas(load_recipe("train_step1")) is None
    with pytest.raises(ConfigError, match="not its targets'"):
        model_config(load_recipe("train_step1", ["model.canonical_focal=500"]))


def test_an_untrained_checkpoint_carries_the_canvas(tmp_path, agora_sample, capsys):
    """max_steps=0 writes the untrained model's checkpoint; it predicts at the canvas it would have trained at."""
    from pmmd.cli.train import main
    from pmmd.model import load_checkpoint

    run = tmp_path / "run"
    assert main(["train_tiny", "--data", f"agora={agora_sample}", "--out", str(run), "canvas=[256, 416]",
                 "max_steps=0", "--no-progress"]) == 0
    assert "finished after 0 steps" in capsys.readouterr().out
    ckpt = torch.load(run / "checkpoints" / "final.pt", map_location="cpu", weights_only=True)
    assert ckpt["step"] == 0 and ckpt["config"]["predict"]["canvas"] == [256, 416]
    model = load_checkpoint(run / "checkpoints" / "final.pt")
    assert model.config["predict"]["canvas"] == [256, 416] and model.f0 == 500.0
    from pmmd.shards import ShardDataset

    rec = ShardDataset(str(agora_sample))[0]
    persons = model.predict([rec["image"]], [rec["K"]])[0]  # letterboxed into 256 x 416; untrained: any count
    assert all(p["pelvis"].shape == (3,) for p in persons)
