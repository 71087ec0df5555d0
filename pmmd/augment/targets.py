"""Canonical-focal targets: the one explicit step where "scale s => depth z / s" appears (docs/augmentation.md)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pmmd.geometry import CANONICAL_FOCAL, to_canonical_focal


def canonical_K(image_size, f0: float = CANONICAL_FOCAL) -> np.ndarray:
    h, w = int(image_size[0]), int(image_size[1])
    return np.array([[f0, 0.0, w / 2.0], [0.0, f0, h / 2.0], [0.0, 0.0, 1.0]])


def add_canonical(rec: dict[str, Any], f0: float = CANONICAL_FOCAL) -> None:
    """``pelvis_canonical`` (exact: same pixel, depth x f0 / f) and ``transl_canonical`` = pelvis_canonical -
    J0(betas): the body moved rigidly with its pelvis into the canonical camera (approximate off the pelvis
    depth; see pmmd.geometry.canonical)."""
    size = tuple(int(v) for v in rec["image_size"])
    pel = rec["pelvis"].astype(np.float64)
    pc = np.zeros_like(pel)
    ok = pel[:, 2] > 0  # persons without a translation (2D only: pelvis 0) keep zeros, never NaN targets
    if ok.any():
        pc[ok] = to_canonical_focal(pel[ok], rec["K"], size, f0)
    rec["pelvis_canonical"] = pc.astype(np.float32)
    rec["transl_canonical"] = np.where(ok[:, None], pc - (pel - rec["transl"]), 0).astype(np.float32)
    rec["K_canonical"] = canonical_K(size, f0)
