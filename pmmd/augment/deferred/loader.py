"""The loader's half of ``maps: deferred`` (:mod:`pmmd.augment.deferred`): what a sample ships instead of its maps."""

from __future__ import annotations

from typing import Any

import numpy as np

from pmmd.record import INSTANCE_UNLABELLED

from ..persons import drawn
from ..state import AugState

#: body parameters shipped for the bodies that are drawn but not targets
OTHER_FIELDS = ("global_orient", "body_pose", "betas", "transl", "gender")
#: target keys of a deferred sample (besides the person fields; :mod:`pmmd.augment.deferred` describes them); the
#: stored-unlabelled pair only where the image has such pixels
KEYS = ("deferred_order", "deferred_draw", "deferred_truncation", "stored_unlabelled_mask",
        "stored_unlabelled_depth") + tuple(f"other_{k}" for k in OTHER_FIELDS)


def defer(rec: dict[str, Any], st: AugState, warped: tuple | None, pending: np.ndarray, samples: int) -> None:
    """Instead of :func:`pmmd.augment.core._render_maps`: drop the maps, keep what the trainer needs to draw them.
    ``pending`` (P,): persons whose box the canvas cuts; the trainer estimates their truncation on ``samples`` x
    ``samples`` grids from the bodies it poses (:func:`pmmd.augment.truncation.boxes_and_truncation`, as ``render``
    does on the CPU); NaN until then. The state keeps the drawn bodies and the grid sizes for :func:`select`."""
    st.draw = drawn(rec)
    st.truncation_pending = np.where(pending, int(samples), 0).astype(np.int32)
    rec["truncation"][pending] = np.nan
    if warped is not None:
        wd, wi = warped
        un = wi == INSTANCE_UNLABELLED
        rec["stored_unlabelled_mask"] = un
        rec["stored_unlabelled_depth"] = np.where(un, wd, 0).astype(np.float32)
    rec.pop("depth", None)  # absent where the stored maps were not read (pmmd.augment.core._load_maps)
    rec.pop("instance", None)
    p = len(rec["global_orient"])
    rec["visible_pixels"] = np.full(p, -1, np.int32)  # known once drawn (.device)
    rec["bbox_visible"] = np.full((p, 4), np.nan, np.float32)


def select(rec: dict[str, Any], st: AugState, kept: np.ndarray) -> None:
    """Before :func:`pmmd.augment.core.select_persons` keeps persons ``kept`` (sorted indices): the draw order of every
    body (j >= 0: kept person j; -(u + 1): other body u, id 255) and the other bodies' parameters."""
    p = len(rec["global_orient"])
    order = np.zeros(p, np.int64)
    is_kept = np.zeros(p, bool)
    is_kept[kept] = True
    order[is_kept] = np.arange(int(is_kept.sum()))
    other = np.flatnonzero(~is_kept)
    order[other] = -(np.arange(len(other)) + 1)
    rec["deferred_order"] = order
    rec["deferred_draw"], st.draw = st.draw, None
    rec["deferred_truncation"], st.truncation_pending = st.truncation_pending[kept], None
    for k in OTHER_FIELDS:
        rec[f"other_{k}"] = np.ascontiguousarray(rec[k][other])
