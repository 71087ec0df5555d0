"""``maps: deferred``: the loader ships bodies instead of depth / instance maps, and the trainer draws the maps on
its device in the step, exactly as ``maps: render`` would have on the CPU (docs/training.md, "maps: deferred").

Two halves, one format:

- :mod:`.loader` (:func:`defer`, :func:`select`; numpy, in the loader's workers): where ``render`` would
  re-render (the map moved, the image has persons), it records instead of drawing which bodies the CPU render
  would draw (:func:`pmmd.augment.persons.drawn`, the rule of ``maps: render`` too), every body of the image at
  that point in its order (kept persons and the bodies that become "present, not a target", id 255: Step-1's
  other persons, dropped persons), the latter's parameters, and the warped stored pixels of unlabelled bodies
  (id 255, no parameters) with their depth. ``visible_pixels`` / ``bbox_visible`` are -1 / NaN until drawn, and
  so is the ``truncation`` of persons whose box the canvas cuts, so that the loader poses nothing at all where
  the shards hold the flipped boxes (schema 6).
- :mod:`.device` (:class:`DeferredMaps`; torch, in the step, after the batch is on the device): poses every body
  of each image in one forward per gender in the loader's order with the process's body models
  (:func:`pmmd.body.gendered_model`; the loader's batch, under the loader's torch thread count on CPU, so the
  float32 vertices are the loader's), draws them with :func:`pmmd.render.torch_zbuffer.render_batch` (back
  faces culled, as the CPU re-render; same tie rule, same near-plane clipping), merges the stored unlabelled
  pixels with the CPU rule, estimates the pending truncations with the CPU loader's function, and keeps the
  persons' posed rows as the step's GT bodies under :data:`pmmd.record.GT_KEY`.

Target keys of a deferred sample (:data:`KEYS`, besides the person fields; ``N`` bodies of the image, ``P``
persons, ``U = N - P`` other bodies), which :class:`DeferredMaps` replaces:

- ``deferred_order`` (N,) int64: the draw order, j >= 0 kept person j (id j + 1), -(u + 1) other body u (id 255);
- ``deferred_draw`` (N,) bool: the bodies the CPU render would draw (box touching the canvas, or reaching
  behind the camera);
- ``deferred_truncation`` (P,) int32: the grid size n (n x n samples over the box) of each person whose
  ``truncation`` is NaN, to be estimated from the posed body; 0 elsewhere;
- ``other_global_orient``, ``other_body_pose``, ``other_betas``, ``other_transl``, ``other_gender`` (U, ...):
  the other bodies' parameters (:data:`OTHER_FIELDS`);
- ``stored_unlabelled_mask`` (H, W) bool and ``stored_unlabelled_depth`` (H, W) float32, only where the image
  has such pixels: warped stored pixels of unlabelled bodies, taken wherever the canvas is empty there or they
  are nearer.

After the draw the target holds, as with ``maps: render``, ``depth`` (H, W) float32, ``instance`` (H, W) uint8,
``masks`` (P, H, W) bool, ``visible_pixels`` (P,) int32, ``boxes_visible`` (P, 4) float32 and the estimated
``truncation``; the keys above are gone, and ``gt_body`` (:data:`pmmd.record.GT_KEY`) holds the GT bodies
posed for it where :class:`DeferredMaps` was given a ``ground_truth`` function.

:class:`DeferredMaps` is imported on first use, so that importing :mod:`pmmd.augment` does not import torch.
"""

from __future__ import annotations

from typing import Any

from .loader import KEYS, OTHER_FIELDS, defer, select

__all__ = ["KEYS", "OTHER_FIELDS", "DeferredMaps", "defer", "deferred", "select"]


def __getattr__(name: str) -> Any:
    if name in ("DeferredMaps", "deferred"):
        from . import device

        return getattr(device, name)
    raise AttributeError(f"module 'pmmd.augment.deferred' has no attribute {name!r}")
