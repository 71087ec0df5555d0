"""Shard sets (pmmd.train.sets) -> datasets, the mixing sampler and DataLoaders of a recipe."""

from __future__ import annotations

import os
from typing import Any, Mapping

import torch

from pmmd.data import Step1CropDataset, Step2Dataset, collate, worker_init
from pmmd.data import to_device as move_targets

from .config import ConfigError, augment_config
from .mixing import MixingSampler, mixing_probabilities

DATASETS = {"step1": Step1CropDataset, "step2": Step2Dataset}


def build_datasets(cfg: Mapping[str, Any], sets: Mapping[str, os.PathLike], evaluation: bool = False,
                   smpl_dir: str | os.PathLike | None = None) -> dict[str, torch.utils.data.Dataset]:
    cls = DATASETS[cfg["data"]["dataset"]]
    aug = augment_config(cfg, evaluation)
    out = {}
    for name, path in sets.items():
        try:
            out[name] = cls(str(path), aug, seed=int(cfg["seed"]), smpl_dir=smpl_dir)
        except (OSError, ValueError) as e:  # a shard that does not open, a keypoint format without a table, ...
            raise ConfigError(f"data set '{name}': {str(e).splitlines()[0]}") from None
    if evaluation:  # the same validation samples at every validation (reads would otherwise advance the epoch)
        for d in out.values():
            d.set_epoch(0)
    return out


class EpochData:
    """The training sets, their mixing sampler and a fresh DataLoader per epoch (workers see ``set_epoch``)."""

    def __init__(self, cfg: Mapping[str, Any], datasets: Mapping[str, torch.utils.data.Dataset], rank: int = 0,
                 world: int = 1) -> None:
        self.names = list(datasets)
        self.sets = [datasets[n] for n in self.names]
        try:
            probs = mixing_probabilities(self.names, cfg["data"]["mixing"])
        except ValueError as e:
            raise ConfigError(str(e)) from None
        n_total = sum(len(d) for d in self.sets)
        for name, d, p in zip(self.names, self.sets, probs):
            if len(d) == 0 and p > 0:
                raise ConfigError(f"data set '{name}' has no training samples")
        epoch_samples = cfg["data"]["epoch_samples"]
        if epoch_samples is None:  # null: one pass over every set's samples
            epoch_samples = n_total
        elif int(epoch_samples) < 1:
            raise ConfigError(f"data.epoch_samples must be >= 1 (or null for all samples), got {epoch_samples}")
        self.concat = torch.utils.data.ConcatDataset(self.sets)
        try:
            self.sampler = MixingSampler([len(d) for d in self.sets], probs, epoch_samples=int(epoch_samples),
                                         batch_size=cfg["batch_size"], micro_batch=cfg["micro_batch"],
                                         seed=int(cfg["seed"]), rank=rank, world=world)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        self.probs = dict(zip(self.names, probs.tolist()))
        self.workers = int(cfg["data"]["num_workers"])
        self.prefetch = int(cfg["data"]["prefetch_factor"])

    def loader(self, epoch: int, start_step: int = 0, pin_memory: bool = False) -> torch.utils.data.DataLoader:
        for d in self.sets:
            d.set_epoch(epoch)
        self.sampler.set_position(epoch, start_step)
        # Its own generator: the worker base seed drawn per iterator must not consume the global torch stream
        # (a resumed run creates its iterator at another point of that stream than an uninterrupted one).
        gen = torch.Generator().manual_seed(int(self.sampler.seed) * 7919 + epoch)
        kw = dict(num_workers=self.workers, collate_fn=collate, pin_memory=pin_memory, generator=gen)
        if self.workers:
            kw.update(worker_init_fn=worker_init, prefetch_factor=self.prefetch)
        return torch.utils.data.DataLoader(self.concat, batch_sampler=self.sampler, **kw)


def to_device(images: torch.Tensor, targets: list[dict[str, Any]], device: torch.device
              ) -> tuple[torch.Tensor, list[dict[str, Any]]]:
    """Images and every tensor of the targets on ``device`` (non-blocking from pinned memory)."""
    if device.type == "cpu":
        return images, targets
    nb = device.type == "cuda"
    return images.to(device, non_blocking=nb), move_targets(targets, device, non_blocking=nb)
