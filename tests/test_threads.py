"""pmmd.threads: how many threads each kind of pmmd process gives torch."""

from __future__ import annotations

import pytest

from pmmd import threads


@pytest.mark.parametrize("cores, setting, workers, processes, expected", [
    (2, None, 1, 1, 1),     # a 2-core machine with one loader worker: one thread beside it, not two fighting it
    (2, None, 0, 1, 2),     # no loader worker: every core
    (16, None, 4, 1, 12),
    (16, None, 2, 4, 2),    # torchrun with 4 processes on the node: 4 cores each, less 2 loader workers
    (2, None, 8, 1, 1),     # never below one
    (2, 3, 1, 1, 3),        # the recipe's threads key wins
])
def test_training_threads(monkeypatch, cores, setting, workers, processes, expected):
    monkeypatch.setattr(threads, "available_cores", lambda: cores)
    assert threads.training_threads(setting, workers, processes) == expected


def test_pmmd_train_sets_its_threads_and_gives_them_back(tmp_path, agora_sample, capsys):
    import torch

    from pmmd.cli.train import main

    before = torch.get_num_threads()
    assert main(["train_tiny", "--data", f"agora={agora_sample}", "--out", str(tmp_path / "run"), "max_steps=0",
                 "threads=3", "--no-progress"]) == 0
    assert "pmmd-train: 3 torch thread(s) per training process\n" in capsys.readouterr().out
    assert torch.get_num_threads() == before
    assert main(["train_tiny", "--data", f"agora={agora_sample}", "--out", str(tmp_path / "r2"), "threads=0"]) == 2
    assert "'threads' must be an integer in [1, 1024] or null" in capsys.readouterr().err
