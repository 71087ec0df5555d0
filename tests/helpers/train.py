"""A small real model with PMMD's training contract, for tests of the training machinery (pmmd.train).

``model(images, targets)`` in train mode returns weighted ``loss_*`` terms computed from the real targets of
``pmmd.data`` (betas and canonical pelvis of every person with those labels); weight 0 drops a term.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import torch
from torch import nn

from pmmd.train.build import register_builder


ROOT = Path(__file__).resolve().parents[2]
#: environment of a training command run as a child process (``python -m tests.helpers.train_cli``): the repository
#: on the path and one OpenMP thread
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
       "OMP_NUM_THREADS": "1"}


class TinyRegressor(nn.Module):
    def __init__(self, config: dict) -> None:
        super().__init__()
        self.config = dict(config)
        self.weights = {k: float(v) for k, v in config["losses"].items()}
        self.features = nn.Sequential(nn.Conv2d(3, 8, 5, stride=4, padding=2), nn.ReLU(),
                                      nn.Conv2d(8, 16, 3, stride=2, padding=1), nn.ReLU(),
                                      nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.drop = nn.Dropout(float(config.get("dropout", 0.0)))
        self.head = nn.Linear(16, 10 + 3)

    def forward(self, images: torch.Tensor, targets=None):
        x = self.head(self.drop(self.features(images.float() / 255.0 - 0.5)))
        if not self.training:
            return [{"betas": r[:10], "pelvis": r[10:]} for r in x]
        betas, pelvis, has = [], [], []
        for t in targets:
            ok = t["has_smpl"] & torch.isfinite(t["pelvis_canonical"]).all(1)
            has.append(bool(ok.any()))
            betas.append(t["betas"][ok, :10].mean(0) if ok.any() else torch.zeros(10))
            pelvis.append(t["pelvis_canonical"][ok].mean(0) if ok.any() else torch.zeros(3))
        m = torch.tensor(has, dtype=torch.float32)
        n = m.sum().clamp(min=1)
        out = {}
        if self.weights.get("loss_betas", 0):
            err = ((x[:, :10] - torch.stack(betas)) ** 2).mean(1)
            out["loss_betas"] = self.weights["loss_betas"] * (err * m).sum() / n
        if self.weights.get("loss_trans", 0):
            # log-depth and x/z, y/z: scale-free targets for canonical pelvis positions of a few metres to 40 m
            p = torch.stack(pelvis)
            z = p[:, 2].clamp(min=0.1)
            goal = torch.stack([p[:, 0] / z, p[:, 1] / z, torch.log(z)], 1)
            err = (x[:, 10:] - goal).abs().mean(1)
            out["loss_trans"] = self.weights["loss_trans"] * (err * m).sum() / n
        return out


def build_tiny(config: dict) -> TinyRegressor:
    return TinyRegressor(config)


register_builder("tiny", build_tiny)  # recipes name it: model_builder: tiny


TINY_MODEL = {"losses": {"loss_betas": 1.0, "loss_trans": 1.0}, "dropout": 0.1}


def recipe(**over) -> dict:
    """A machinery-test recipe on Step-1 crops (small, warp maps, no workers)."""
    cfg = {"step": 1, "seed": 3, "model": dict(TINY_MODEL), "model_builder": "tiny",
           "epochs": 2, "batch_size": 4, "micro_batch": 2, "amp": "off", "deterministic": True,
           "data": {"dataset": "step1", "augment_overrides": {"maps": "warp"}, "num_workers": 0,
                    "mixing": {"agora": 0.5, "3dpw": 0.5}, "epoch_samples": 16},
           "optim": {"lr": 1e-3, "warmup_steps": 2},
           "checkpoint": {"every_steps": 2, "keep_last": 2},
           "log": {"every_steps": 1, "progress": False, "tensorboard": False}}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(cfg.get(k), dict):
            cfg[k] = {**cfg[k], **v}
        else:
            cfg[k] = v
    return cfg


def losses_by_step(run: Path) -> dict[int, dict[str, float]]:
    """The last record of every step in a run's log.jsonl (a resumed run re-logs the steps after its checkpoint; a
    line cut short by a full disk is passed over, as pmmd.train.logging.run_summary does)."""
    out = {}
    for line in (Path(run) / "log.jsonl").read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if "step" in rec and "train/loss" in rec:
            out[rec["step"]] = {k: v for k, v in rec.items() if k.startswith("train/loss")}
    return out


def finite(values) -> bool:
    return all(math.isfinite(v) for v in values)
