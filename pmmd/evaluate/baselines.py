"""Reference baselines without a model: GT meshes placed by a depth rule, as prediction persons.

* ``gt``: the GT itself (a sanity check: 0 errors, F1 = 1);
* ``crmh-depth``: GT mesh and orientation, translation from CRMH's weak-perspective camera (JiangWenPL/multiperson
  ``SMPLLoss.forward`` / ``simple_test_smpl``): the per-person camera (s, t) is the one a perfect head would
  output, the least-squares weak-perspective fit u ~ (s b / 2) J_xy + c + b t of the GT body's 24 joints
  (model frame, transl = 0) to their true projections in the f = 1000 canvas camera, with b the long side and c
  the centre of the GT whole-body box in canvas pixels; then CRMH's z = 2 f / (s b) and
  (X, Y) = z (c + b t - (W, H) / 2) / f. That translation lives in the canonical camera
  and is mapped back to the true camera with :func:`pmmd.geometry.from_canonical_focal` (exact for the pelvis).
  The box size b cancels in z = f / (s b / 2): depth is what the body's 2D extent implies for its metric extent;
* ``const-depth``: GT mesh with its pelvis on its true pixel ray at one depth for every person (default: the
  median GT pelvis depth of the evaluated set).

Baselines predict the persons a matcher may match (``Protocol.valid``): a detector that ignores invalid GT.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pmmd.geometry import CANONICAL_FOCAL, canvas_K, fit_to_canvas, from_canonical_focal, project
from pmmd.record import GENDERS

from .engine import PARAM_KEYS, stack_params
from .protocols import Protocol

if TYPE_CHECKING:  # torch: imported where bodies are posed, not by pmmd-eval's argument checks
    from .bodies import Bodies

BASELINES = ("gt", "crmh-depth", "const-depth")
LABELS = {
    "gt": "GT as prediction (sanity check)",
    "crmh-depth": "GT meshes + CRMH weak-perspective depth (ideal s, t)",
    "const-depth": "GT meshes at constant depth {depth:.2f} m",
}


def _frame(rec: dict[str, Any], canvas: tuple[int, int] | None) -> tuple[np.ndarray, tuple[int, int]]:
    size = tuple(int(v) for v in rec["image_size"])
    return (np.asarray(rec["K"], np.float64), size) if canvas is None else (canvas_K(rec["K"], size, canvas), canvas)


def weak_perspective_translation(joints0: np.ndarray, uv: np.ndarray, box: np.ndarray, size_c: tuple[int, int],
                                 f: float = CANONICAL_FOCAL) -> tuple[np.ndarray, np.ndarray]:
    """CRMH's translation from its camera (s, t_x, t_y), with (s, t) fitted to ``uv`` (N, J, 2) from the model-
    frame joints ``joints0`` (N, J, 3); ``box`` (N, 4) xyxy, ``size_c`` (H, W). Returns (translation (N, 3),
    cam (N, 3) = (s, t_x, t_y))."""
    x = joints0[..., :2]
    xc, uc = x - x.mean(1, keepdims=True), uv - uv.mean(1, keepdims=True)
    a = np.einsum("njk,njk->n", xc, uc) / np.einsum("njk,njk->n", xc, xc)  # pixels per metre
    d = uv.mean(1) - a[:, None] * x.mean(1)
    b = np.maximum(box[:, 2] - box[:, 0], box[:, 3] - box[:, 1])
    c = (box[:, :2] + box[:, 2:]) / 2
    s, t = 2 * a / b, (d - c) / b[:, None]
    z = 2 * f / (s * b + 1e-6)  # CRMH adds 1e-6 to the denominator
    half = np.array([size_c[1], size_c[0]], np.float64) / 2
    xy = z[:, None] * (c + b[:, None] * t - half) / f
    return np.concatenate([xy, z[:, None]], 1), np.concatenate([s[:, None], t], 1)


def baseline_persons(name: str, rec: dict[str, Any], bodies: Bodies, protocol: Protocol,
                     canvas: tuple[int, int] | None, const_depth: float | None = None) -> list[dict[str, Any]]:
    """Prediction persons (pmmd.predictions layout, plus ``gender``) of baseline ``name`` for one record."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    idx = np.flatnonzero(protocol.valid(rec))
    if len(idx) == 0:
        return []
    params = {k: np.asarray(rec[k], np.float64)[idx] for k in PARAM_KEYS}
    pelvis = np.asarray(rec["pelvis"], np.float64)[idx]
    rest = pelvis - params["transl"]  # J0(betas): pelvis of the body at transl = 0
    if name == "const-depth":
        if const_depth is None or not const_depth > 0:
            raise ValueError("const-depth needs a positive depth")
        pelvis = pelvis * (const_depth / pelvis[:, 2:3])
    elif name == "crmh-depth":
        Kc, size_c = _frame(rec, canvas)
        zero = {**params, "transl": np.zeros_like(params["transl"])}
        body0 = bodies.forward(stack_params([{k: zero[k][i] for k in PARAM_KEYS} for i in range(len(idx))]),
                               rec["gender"][idx])
        j0 = body0["joints"][:, :24]
        uv = project(j0 + params["transl"][:, None], Kc)
        box = np.asarray(rec["bbox_body"], np.float64)[idx]  # GT whole-body box, stored pixels -> canvas
        if canvas is not None:
            sc, tx, ty = fit_to_canvas(tuple(int(v) for v in rec["image_size"]), canvas)
            box = box * sc + np.array([tx, ty, tx, ty])
        bad = ~np.isfinite(box).all(1)  # no whole-body box (a vertex behind the camera): the joints' box
        box[bad] = np.concatenate([uv.min(1), uv.max(1)], 1)[bad]
        transl_c, _ = weak_perspective_translation(j0, uv, box, size_c)
        pelvis = from_canonical_focal(rest + transl_c, Kc, size_c)
    transl = pelvis - rest
    out = []
    for k, i in enumerate(idx):
        out.append({"bbox": np.asarray(rec["bbox_body"][i], np.float64), "score": 1.0,
                    "global_orient": params["global_orient"][k], "body_pose": params["body_pose"][k],
                    "betas": params["betas"][k], "transl": transl[k], "pelvis": pelvis[k],
                    "gender": GENDERS[int(rec["gender"][i])]})
    return out


def median_depth(records, protocol: Protocol) -> float:
    """Median camera-frame pelvis depth of the valid GT persons of ``records``."""
    z = [np.asarray(r["pelvis"], np.float64)[protocol.valid(r), 2] for r in records]
    z = np.concatenate(z) if z else np.zeros(0)
    if z.size == 0:
        raise ValueError("no valid GT person to take a constant depth from")
    return float(np.median(z))
