"""Training on the in-the-wild datasets, whose persons are mostly 2D-only (no SMPL fit, no translation): one step of
``train_tiny`` on each built-in sample alone and mixed with AGORA gives finite gradients (the masked losses never
compute with the NaN GT of unlabelled rows: tests/model/test_losses.py)."""

from __future__ import annotations

import json

import pytest

from pmmd.cli.train import main as train

pytestmark = [pytest.mark.usefixtures("one_thread"), pytest.mark.slow]

WILD = ("coco", "mpii", "lsp", "lspet")
QUICK = ["data.num_workers=0", "log.tensorboard=false", "checkpoint.every_steps=0", "max_steps=1"]


def _has_unfitted_person(folder) -> bool:
    from pmmd.shards import ShardDataset

    ds = ShardDataset(folder)
    return any((~ds[i]["has_smpl"]).any() for i in range(len(ds)))


@pytest.mark.parametrize("name", WILD)
def test_one_step_on_a_2d_only_sample_alone(name, sample_shards, tmp_path, capsys):
    assert _has_unfitted_person(sample_shards(name))  # the case that made every gradient NaN
    run = tmp_path / "run"
    rc = train(["train_tiny", *QUICK, f"data.mixing.{name}=1.0", "--data", f"{name}={sample_shards(name)}",
                "--out", str(run), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    logged = [json.loads(s) for s in (run / "log.jsonl").read_text().splitlines()]
    assert any("train/loss" in r for r in logged)


def test_one_step_on_the_2d_only_samples_mixed_with_agora(sample_shards, agora_sample, tmp_path, capsys):
    data = [a for n in WILD for a in ("--data", f"{n}={sample_shards(n)}")]
    mixing = [f"data.mixing.{n}=0.125" for n in WILD]
    rc = train(["train_tiny", *QUICK, "data.mixing.agora=0.5", *mixing, "--data", f"agora={agora_sample}", *data,
                "--out", str(tmp_path / "run"), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
