"""The state of one sample's augmentation, passed beside its record (in the manner of detectron2's ``AugInput``).

:func:`pmmd.augment.core.begin` makes it with the working copy of a record; the geometric ops
(:mod:`pmmd.augment.geometric`), :func:`pmmd.augment.core.image_affine`, :func:`pmmd.augment.core.finish` and
:mod:`pmmd.augment.deferred` read and update it. The record keeps only the fields of :mod:`pmmd.record` and the
public outputs (``rec["augment"]``: the composed map, the maps mode and the applied ops); the photometric ops, which
run after :func:`~pmmd.augment.core.finish`, take the record alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np


class Posing(Protocol):
    """What the augmentation asks of a body model (:class:`pmmd.augment.BodyModels` is one)."""

    def forward(self, rec: dict[str, Any], which: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``{"vertices": (len(which), V, 3), ...}`` of the record's persons ``which`` (default all)."""

    def faces(self) -> np.ndarray:
        """(F, 3) triangle indices of the mesh."""


@dataclass
class AugState:
    """One sample's augmentation state, from :func:`pmmd.augment.core.begin` to the end of
    :func:`pmmd.augment.core.finish`. P is the record's current person count (persons are only dropped at the end of
    ``finish``, so every per-person array here has the record's rows).

    - ``A``: (3, 3) float64, the composed image-space map, stored image -> current canvas, in the pixel-corner
      convention of :mod:`pmmd.record`; each geometric op multiplies its own map on the left
      (:func:`~pmmd.augment.core.image_affine`) and ``finish`` resamples image and maps with it once.
    - ``src_size``: (H, W) of the stored image, the source of that one resampling.
    - ``inputs``: the caller's ``image`` / ``depth`` / ``instance`` arrays, which ``begin`` does not copy; ``finish``
      copies any it would hand back unresampled (the photometric ops write into the image).
    - ``read_maps``: the function that reads the stored depth and instance maps of a record read with
      ``ShardDataset(maps="lazy")`` (its ``read_maps`` field), None otherwise; ``finish`` calls it only where the
      sample uses the stored maps, then sets it to None.
    - ``bodies``: the body model the ops pose with (:class:`Posing`), None where the caller has none: then an op
      that moves the bodies leaves their whole-body boxes stale and ``finish`` refuses to pose.
    - ``focus``: Step-1, the index of the person the sample is made for (``Pipeline(..., focus=k)``): the person
      :class:`~pmmd.augment.SquareCrop` centres on. None for Step-2 samples.
    - ``keep_only``: the person ``finish`` keeps as the only target (set by :class:`~pmmd.augment.SquareCrop`):
      every body is still posed and rendered, the others become "present, not a target" (instance 255) and ignore
      regions. None: persons are kept by ``finish``'s ``drop_outside`` / ``min_visible_pixels``.
    - ``stale_boxes``: an op moved the bodies without recomputing their whole-body boxes (a flip without stored
      flipped boxes, or a rotation, with no ``bodies`` to pose them); ``finish`` then poses every meshed target.
    - ``verts``: (P, 6890, 3) float64 meshes of every person's current parameters (zero rows for persons without a
      mesh), posed by a flip or rotation for exact boxes and turned along by the 90-degree turn; None where no op
      posed or an op changed the parameters since. ``finish`` uses them instead of posing again.
    - ``ops``: the parameters of each op applied, in order (``{"op": name, ...}``); ``finish`` hands this list on
      as ``rec["augment"]["ops"]``, where the photometric ops append theirs.
    - ``draw``: ``maps: deferred`` only, between :func:`pmmd.augment.deferred.defer` and
      :func:`~pmmd.augment.deferred.select`: (P,) bool, the bodies the render would have drawn
      (:func:`pmmd.augment.persons.drawn`), shipped as ``deferred_draw``.
    - ``truncation_pending``: ``maps: deferred`` only, as ``draw``: (P,) int32, the grid size per side the trainer
      estimates each person's truncation on (0: known already); the kept persons' rows are shipped as
      ``deferred_truncation``.
    """

    A: np.ndarray
    src_size: tuple[int, int]
    inputs: dict[str, np.ndarray] = field(default_factory=dict)
    read_maps: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
    bodies: Posing | None = None
    focus: int | None = None
    keep_only: int | None = None
    stale_boxes: bool = False
    verts: np.ndarray | None = None
    ops: list[dict[str, Any]] = field(default_factory=list)
    draw: np.ndarray | None = None
    truncation_pending: np.ndarray | None = None
