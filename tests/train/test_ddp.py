"""``torchrun --nproc_per_node 2`` (gloo, CPU) trains the same parameters as one process with the same global
batch (gradient accumulation 4 x micro-batch 2 vs 2 ranks x accumulation 2 x micro-batch 2, so DDP's no_sync
micro-batches are exercised too)."""

import subprocess
import sys

import pytest
import torch
import yaml

from pmmd.cli.train import main

from tests.helpers import train as H
from tests.helpers.train import ENV


@pytest.mark.slow
def test_torchrun_two_ranks_equal_one_process(tmp_path, agora_sample, pw3d_sample):
    # no dropout: its masks come from per-rank generators, so only a dropout-free model can agree exactly
    recipe = tmp_path / "r.yaml"
    recipe.write_text(yaml.safe_dump(H.recipe(model={**H.TINY_MODEL, "dropout": 0.0}, max_steps=3,
                                              batch_size=8, checkpoint={"every_steps": 0},
                                              data={**H.recipe()["data"], "epoch_samples": 24})))
    data = ["--data", f"agora={agora_sample}", "--data", f"3dpw={pw3d_sample}"]
    assert main([str(recipe), *data, "--out", str(tmp_path / "one"), "--no-progress"]) == 0
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "tests.helpers.train_cli", str(recipe), *data, "--out", str(tmp_path / "two"), "--no-progress"]
    p = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    one, two = H.losses_by_step(tmp_path / "one"), H.losses_by_step(tmp_path / "two")
    assert sorted(one) == sorted(two) == [1, 2, 3]
    for s in one:
        for k in one[s]:
            assert abs(one[s][k] - two[s][k]) <= 1e-5 * max(1.0, abs(one[s][k])), (s, k, one[s][k], two[s][k])
    a = torch.load(tmp_path / "one" / "checkpoints" / "final.pt", weights_only=True)
    b = torch.load(tmp_path / "two" / "checkpoints" / "final.pt", weights_only=True)
    assert a["world"] == 1 and b["world"] == 2 and len(b["rng"]) == 2
    torch.manual_seed(3)  # the recipe's seed: pmmd.train.build seeds the initial weights with it
    start = H.build_tiny(H.TINY_MODEL).state_dict()
    moved = 0.0
    for k, v in a["model"].items():
        torch.testing.assert_close(b["model"][k], v, rtol=1e-5, atol=1e-6)
        moved = max(moved, float((v - start[k]).abs().max()))
    assert moved > 1e-4  # the runs trained (equal parameters are not the untouched initial ones)
