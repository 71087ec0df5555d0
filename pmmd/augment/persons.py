"""Which persons of a record have a body mesh, whose whole-body box touches the canvas, and which of them the
re-render draws: one rule for :func:`pmmd.augment.core.finish` (``maps: render``) and :mod:`pmmd.augment.deferred`
(``maps: deferred``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pmmd.record import BOX_SOURCES


def meshed(rec: dict[str, Any]) -> np.ndarray:
    """(P,) bool: persons with a body mesh (SMPL parameters and a box from the mesh). The others (2D-only persons
    of in-the-wild datasets) are never posed: their boxes move as boxes and they have no pixels in the maps."""
    return np.asarray(rec["has_smpl"], bool) & (np.asarray(rec["box_source"]) == BOX_SOURCES.index("mesh"))


def touches(box: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Per body (P,): the whole-body box overlaps the (H, W) canvas, or is not finite (a body reaching behind
    the camera has no box; it is clipped at the near plane and may draw anywhere). A body whose box does not
    touch the canvas covers no pixel centre (a centre is at least 0.5 px inside the canvas), so it can be left
    unposed and unrendered without changing any map or target."""
    h, w = size
    b = np.asarray(box, np.float64)
    return ~np.isfinite(b).all(1) | ((b[:, 2] > 0) & (b[:, 3] > 0) & (b[:, 0] < w) & (b[:, 1] < h))


def drawn(rec: dict[str, Any]) -> np.ndarray:
    """(P,) bool: the bodies the re-render draws: those with a mesh (:func:`meshed`) whose box touches the canvas,
    or that have no finite box (behind the camera; :func:`touches`)."""
    return touches(rec["bbox_body"], (int(rec["image_size"][0]), int(rec["image_size"][1]))) & meshed(rec)
