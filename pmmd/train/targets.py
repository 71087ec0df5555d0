"""``maps: deferred`` in the step: the device half (:class:`pmmd.augment.deferred.DeferredMaps`) with the body
models the model uses, its GT bodies made as the model's losses make them (docs/training.md, "maps: deferred")."""

from __future__ import annotations

import torch

from pmmd.augment.deferred import DeferredMaps
from pmmd.model.bodies import ModelBodies


def maps_for(model: torch.nn.Module, datasets) -> DeferredMaps:
    """The step's :class:`DeferredMaps`: with the model's own body models where it has them (PMMD), else with
    those the (first) data set's shards name; the GT bodies it poses are :meth:`ModelBodies.centred`'s, which
    :meth:`ModelBodies.ground_truth` then reads back."""
    bodies = getattr(model, "bodies", None)
    if isinstance(bodies, ModelBodies):
        smpl_dir, standin = bodies.smpl_dir, bodies.standin
    else:
        spec = next((d.bodies for d in datasets.values() if hasattr(d, "bodies")), None)
        smpl_dir, standin = (spec.smpl_dir, spec.standin) if spec else (None, True)
    return DeferredMaps(smpl_dir, standin, ground_truth=ModelBodies.centred)
