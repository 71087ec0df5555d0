"""A pipeline of ops built from a YAML config (pipelines/augment_step*.yaml), seeded per sample."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from pmmd import configs
from pmmd.geometry import CANONICAL_FOCAL
from pmmd.render import check_renderer

from .core import MAPS, begin, finish
from .geometric import HorizontalFlip, InPlaneRotation, Padding3D, RotatePortrait, SquareCrop
from .photometric import ColorJitter, SyntheticOcclusion
from .targets import add_canonical

OPS = {c.__name__: c for c in (HorizontalFlip, InPlaneRotation, RotatePortrait, Padding3D, SquareCrop,
                               ColorJitter, SyntheticOcclusion)}
PHOTOMETRIC = (ColorJitter, SyntheticOcclusion)


def sample_rng(seed: int, epoch: int, index: int, sub: int = 0) -> np.random.Generator:
    """The generator of one sample: a pure function of (seed, epoch, index, sub), so any worker count gives
    the same augmentation."""
    return np.random.default_rng([int(seed), int(epoch), int(index), int(sub)])


def load_config(config: str | os.PathLike | dict | None, step: int = 2) -> dict[str, Any]:
    """A config dict from a dict, a YAML path, a shipped config's name (``augment_step2``, see
    :mod:`pmmd.configs`) or the default of ``step``."""
    return configs.load_config(config, f"augment_step{step}")


class Pipeline:
    """Geometric ops (exact, one final resampling), then photometric ops, then canonical-focal targets."""

    def __init__(self, config: dict[str, Any] | str | os.PathLike | None = None, bodies=None) -> None:
        self.config = load_config(config)
        self.bodies = bodies
        self.geometric, self.photometric = [], []
        ops = self.config.get("ops", [])
        if not isinstance(ops, list) or not all(isinstance(o, dict) and "type" in o for o in ops):
            raise ValueError("an augmentation config's 'ops' is a list of mappings, each with a 'type' "
                             f"(pipelines/augment_step2.yaml); got {ops!r}")
        self.f0 = float(self.config.get("canonical_focal", CANONICAL_FOCAL))
        for spec in ops:
            spec = dict(spec)
            name = spec.pop("type")
            cls = OPS.get(name)
            if cls is None:
                raise ValueError(f"unknown op {name!r}; known: {sorted(OPS)}")
            if cls is Padding3D:  # its depth range is in the canonical camera of the targets
                if float(spec.setdefault("f0", self.f0)) != self.f0:
                    raise ValueError(f"op Padding3D: f0 {spec['f0']} differs from the config's canonical_focal "
                                     f"{self.f0:g} (the depth range is in the targets' canonical camera)")
            try:
                op = cls(**spec)
            except TypeError as e:  # an option the op does not have
                raise ValueError(f"op {name}: {e}") from None
            (self.photometric if isinstance(op, PHOTOMETRIC) else self.geometric).append(op)
        maps = str(self.config.get("maps", "render"))
        if maps not in MAPS:  # checked here, not in a worker
            raise ValueError(f"maps must be one of {', '.join(MAPS)}, got {self.config.get('maps')!r}")
        if maps == "deferred":
            self._check_deferred()
        pad = self.config.get("pad_value", 0)
        self.pad_value = tuple(pad) if isinstance(pad, (list, tuple)) else pad
        self.finish_kw = dict(truncation_samples=int(self.config.get("truncation_samples", 64)),
                              drop_outside=bool(self.config.get("drop_outside", True)),
                              min_visible_pixels=int(self.config.get("min_visible_pixels", 0)),
                              maps=str(self.config.get("maps", "render")),
                              renderer=check_renderer(self.config.get("renderer")))

    def _check_deferred(self) -> None:
        """What ``maps: deferred`` cannot give exactly: the loader knows no visible pixels before the trainer draws."""
        why = "maps: deferred draws the maps in the trainer, so the loader knows no visible pixels"
        if int(self.config.get("min_visible_pixels", 0)) > 0:
            raise ValueError(f"{why}: min_visible_pixels must be 0 (drop by visible pixels needs maps: render)")
        if any(isinstance(op, SyntheticOcclusion) and op.p > 0 for op in self.photometric):
            raise ValueError(f"{why}: SyntheticOcclusion (centred in visible boxes) needs p: 0 or maps: render")
        if check_renderer(self.config.get("renderer")) != "zbuffer":
            raise ValueError("maps: deferred draws with the z-buffer's torch twin: it needs renderer: zbuffer")

    def __call__(self, record: dict[str, Any], rng: np.random.Generator, focus: int | None = None) -> dict[str, Any]:
        rec, st = begin(record, self.bodies, focus)
        for op in self.geometric:
            op(rec, st, rng)
        finish(rec, st, pad_value=self.pad_value, **self.finish_kw)
        for op in self.photometric:
            op(rec, rng)
        add_canonical(rec, self.f0)
        return rec
