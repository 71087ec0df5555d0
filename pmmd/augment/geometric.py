"""Geometric ops: horizontal flip, in-plane rotation, portrait rotation by 90 degrees, 3D padding (scale + shift +
pad to the canvas) and the Step-1 square crop. Each samples its parameters, applies them exactly to K / points / SMPL at once and
composes its image map for the one final resampling (:func:`pmmd.augment.core.finish`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pmmd.body.mirror import mirror_bodies
from pmmd.geometry import CANONICAL_FOCAL, fit_to_canvas, flip_K, project, rigid_transform_smpl
from pmmd.geometry.rotation import rot_z

from .core import image_affine, size_of
from .persons import meshed
from .state import AugState
from .tables import keypoint_permutation


def _exact_boxes(rec: dict[str, Any], st: AugState) -> bool:
    """Recompute whole-body boxes from the mesh now if a body model is at hand; else leave them stale."""
    bodies = st.bodies
    if bodies is None or not len(rec["global_orient"]):
        st.stale_boxes = True
        return False
    from pmmd.geometry import whole_body_box

    mesh = np.flatnonzero(meshed(rec))  # persons without a mesh keep their moved box
    verts = np.zeros((len(rec["global_orient"]), 6890, 3))
    if len(mesh):
        verts[mesh] = bodies.forward(rec, mesh)["vertices"]
        rec["bbox_body"][mesh] = whole_body_box(verts[mesh], rec["K"]).astype(np.float32)
    st.verts = verts  # the mesh of the current parameters, reused by finish()
    return True


class HorizontalFlip:
    """Mirror image and scene: u' = W - u, X' = -X; SMPL pose mirrored (left/right swapped, axis-angle
    (x, y, z) -> (x, -y, -z)), pelvis mirrored and transl' = pelvis' - J0(betas); keypoints mirrored and
    swapped by format; whole-body boxes of the mirrored-parameter mesh (stored by the converter as
    ``bbox_body_flipped`` for the stored view, schema 6; otherwise posed here)."""

    def __init__(self, p: float = 0.5) -> None:
        self.p = float(p)

    def __call__(self, rec: dict[str, Any], st: AugState, rng: np.random.Generator) -> None:
        if rng.random() >= self.p:
            return
        apply_flip(rec, st)


def apply_flip(rec: dict[str, Any], st: AugState) -> None:
    h, w = size_of(rec)
    stored = rec["bbox_body_flipped"]  # of the stored view; NaN once any op moved it (core.image_affine)
    st.verts = None
    M = np.array([[-1.0, 0, w], [0, 1.0, 0], [0, 0, 1.0]])
    image_affine(rec, st, M, (h, w), K=flip_K(rec["K"], w))
    p2 = keypoint_permutation(rec.get("joints2d_format", ""), rec["joints2d"].shape[1])
    rec["joints2d"] = rec["joints2d"][:, p2]
    j3 = rec["joints3d"]
    p3 = keypoint_permutation(rec.get("joints3d_format", ""), j3.shape[1])
    rec["joints3d"] = (j3[:, p3] * np.array([-1, 1, 1], j3.dtype)).astype(j3.dtype)
    rec["global_orient"], rec["body_pose"], rec["transl"], rec["pelvis"] = mirror_bodies(
        rec["global_orient"], rec["body_pose"], rec["transl"], rec["pelvis"])
    b = rec["bbox_body"]  # the mirrored box; replaced by the exact one of the mirrored parameters
    mesh = meshed(rec)
    if np.isfinite(stored[mesh]).all():
        b = b.copy()  # the converter posed the mirrored bodies (schema 6): their boxes without a forward here
        rec["bbox_body"][mesh] = stored[mesh]
        exact = True
    else:
        exact = _exact_boxes(rec, st)
    st.ops.append({"op": "flip", "width": w, "exact_boxes": exact, "mirrored_box": b})


class InPlaneRotation:
    """Rotate the image by an angle in [-max_deg, max_deg] about the principal point: a camera roll, i.e.
    X' = R_z X applied pelvis-aware to SMPL and to 3D joints; K is unchanged. Exact for fx = fy, no skew."""

    def __init__(self, p: float = 0.0, max_deg: float = 15.0) -> None:
        self.p, self.max_deg = float(p), float(max_deg)

    def __call__(self, rec: dict[str, Any], st: AugState, rng: np.random.Generator) -> None:
        if rng.random() >= self.p:
            return
        apply_rotation(rec, st, float(rng.uniform(-self.max_deg, self.max_deg)))


def apply_rotation(rec: dict[str, Any], st: AugState, deg: float) -> None:
    K = rec["K"]
    if abs(K[0, 0] - K[1, 1]) > 1e-9 * K[0, 0] or K[0, 1] != 0:
        raise ValueError("in-plane rotation is a camera roll only for fx = fy and zero skew")
    R = rot_z(deg)
    st.verts = None
    c = K[:2, 2]
    M = np.eye(3)
    M[:2, :2] = R[:2, :2]
    M[:2, 2] = c - R[:2, :2] @ c
    image_affine(rec, st, M, size_of(rec), K=K)
    go, tr, pel = rigid_transform_smpl(rec["global_orient"], rec["transl"], rec["pelvis"].astype(np.float64)
                                       - rec["transl"], R, np.zeros(3))
    rec["global_orient"], rec["transl"], rec["pelvis"] = (go.astype(np.float32), tr.astype(np.float32),
                                                          pel.astype(np.float32))
    rec["joints3d"] = (rec["joints3d"] @ R.T).astype(np.float32)
    _exact_boxes(rec, st)
    st.ops.append({"op": "rotate", "deg": deg, "exact_boxes": not st.stale_boxes})


class RotatePortrait:
    """Portrait images (H > W) turned by exactly 90 degrees into landscape ones before they are placed on the
    landscape canvas, so they fill it (3DPW's 1080 x 1920 frames fill ~35 % of 512 x 832 fitted upright, ~91 %
    turned). The camera rolls by 90 degrees about its optical axis: image (u, v) -> (H - v, u) (``cw``) or
    (v, W - u) (``ccw``), K' = M K R^T (fx and fy swap, the principal point moves with the pixels), X' = R X for
    the scene (SMPL pelvis-aware, 3D joints), and 2D joints and boxes move as points. Every target stays exact,
    but the persons now lie sideways in the image (docs/augmentation.md). ``direction``: ``cw``, ``ccw`` or
    ``random``; ``only_portrait`` False turns every image (for tests)."""

    def __init__(self, p: float = 1.0, direction: str = "random", only_portrait: bool = True) -> None:
        if direction not in ("cw", "ccw", "random"):
            raise ValueError("direction must be 'cw', 'ccw' or 'random'")
        self.p, self.direction, self.only_portrait = float(p), direction, bool(only_portrait)

    def __call__(self, rec: dict[str, Any], st: AugState, rng: np.random.Generator) -> None:
        h, w = size_of(rec)
        if self.only_portrait and h <= w:
            return  # landscape images draw nothing: their augmentation streams are unchanged
        if rng.random() >= self.p:
            return
        cw = bool(rng.random() < 0.5) if self.direction == "random" else self.direction == "cw"
        apply_rotate90(rec, st, cw)


def apply_rotate90(rec: dict[str, Any], st: AugState, clockwise: bool = True) -> None:
    """Turn the record's image by 90 degrees (see :class:`RotatePortrait`); exact, integer maps."""
    h, w = size_of(rec)
    K = rec["K"]
    if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0:
        raise ValueError("a 90-degree turn keeps K upper-triangular only for zero skew")
    if clockwise:
        M = np.array([[0.0, -1, h], [1, 0, 0], [0, 0, 1]])
        R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    else:
        M = np.array([[0.0, 1, 0], [-1, 0, w], [0, 0, 1]])
        R = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    image_affine(rec, st, M, (w, h), K=M @ K @ R.T)  # boxes turn exactly: the box of turned corners
    go, tr, pel = rigid_transform_smpl(rec["global_orient"], rec["transl"], rec["pelvis"].astype(np.float64)
                                       - rec["transl"], R, np.zeros(3))
    rec["global_orient"], rec["transl"], rec["pelvis"] = (go.astype(np.float32), tr.astype(np.float32),
                                                          pel.astype(np.float32))
    rec["joints3d"] = (rec["joints3d"] @ R.T).astype(np.float32)
    if st.verts is not None:
        st.verts = st.verts @ R.T
    st.ops.append({"op": "rotate90", "clockwise": clockwise, "from_size": (h, w)})


class Padding3D:
    """The paper's global 3D padding, as an exact image-space placement onto the training canvas.

    The stored image is first fitted to the canvas (``s_fit = min(Wc / W, Hc / H)``). With probability ``p``
    it is then scaled by ``r`` in ``scale`` and shifted to a random valid position: every *kept* body (box,
    or pelvis with ``keep: pelvis``, inside the stored image and visible) must end inside the canvas by
    ``margin`` pixels, with canonical-focal depth ``z f0 / (s f)`` inside ``depth_range``, and the image must
    cover at least ``min_image_overlap`` of the canvas along each axis (when it can). The valid scales and
    offsets are intervals, computed analytically and sampled uniformly; where none exists the image is fitted
    and centred (``fallback``). Otherwise (probability 1 - p) the image is fitted and centred.
    """

    def __init__(self, size=(512, 832), p: float = 0.5, scale=(0.8, 1.2), margin: float = 0.0, keep: str = "box",
                 depth_range=(1.0, 40.0), min_image_overlap: float = 0.5, f0: float = CANONICAL_FOCAL) -> None:
        if keep not in ("box", "pelvis"):
            raise ValueError("keep must be 'box' or 'pelvis'")
        self.size = (int(size[0]), int(size[1]))
        self.p, self.scale, self.margin, self.keep = float(p), tuple(map(float, scale)), float(margin), keep
        self.depth_range, self.min_image_overlap, self.f0 = tuple(map(float, depth_range)), float(min_image_overlap), float(f0)

    def kept(self, rec: dict[str, Any]) -> np.ndarray:
        h, w = size_of(rec)
        box = rec["bbox_body"].astype(np.float64)
        pel = rec["pelvis"].astype(np.float64)
        ok = np.isfinite(box).all(1) & (pel[:, 2] > 0)
        if self.keep == "box":
            ok &= (box[:, 0] >= 0) & (box[:, 1] >= 0) & (box[:, 2] <= w) & (box[:, 3] <= h)
        else:
            uv = pel[:, :2] / np.where(ok, pel[:, 2], 1)[:, None] @ rec["K"][:2, :2].T + rec["K"][:2, 2]
            ok &= (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] <= h)
        if "visible_pixels" in rec:
            ok &= rec["visible_pixels"] > 0
        return ok

    def extents(self, rec: dict[str, Any], kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P', 2) low and high image points that must end inside the canvas."""
        if self.keep == "box":
            b = rec["bbox_body"][kept].astype(np.float64)
            return b[:, :2], b[:, 2:]
        uv = project(rec["pelvis"][kept], rec["K"])
        return uv, uv

    def __call__(self, rec: dict[str, Any], st: AugState, rng: np.random.Generator) -> None:
        h, w = size_of(rec)
        hc, wc = self.size
        s_fit, tx, ty = fit_to_canvas((h, w), (hc, wc))
        fired = bool(rng.random() < self.p)
        info: dict[str, Any] = {"op": "padding3d", "fired": fired, "fallback": False, "s_fit": s_fit}
        s = s_fit
        if fired:
            placed = self.sample(rec, rng, s_fit)
            if placed is None:
                info["fallback"] = True
            else:
                s, tx, ty = placed
        M = np.array([[s, 0, tx], [0, s, ty], [0, 0, 1.0]])
        image_affine(rec, st, M, (hc, wc))
        info.update(scale=s, rel_scale=s / s_fit, offset=(tx, ty))
        st.ops.append(info)

    def sample(self, rec: dict[str, Any], rng: np.random.Generator, s_fit: float):
        h, w = size_of(rec)
        hc, wc = self.size
        m = self.margin
        lo, hi = self.scale[0] * s_fit, self.scale[1] * s_fit
        kept = self.kept(rec)
        f = float(rec["K"][0, 0] + rec["K"][1, 1]) / 2
        if kept.any():
            z = rec["pelvis"][kept, 2].astype(np.float64)
            zmin, zmax = self.depth_range
            lo = max(lo, float(np.max(z * self.f0 / (f * zmax))))
            hi = min(hi, float(np.min(z * self.f0 / (f * zmin))))
            a, b = self.extents(rec, kept)
            span = b.max(0) - a.min(0)
            for ax, room in ((0, wc - 2 * m), (1, hc - 2 * m)):
                if room < 0:
                    return None
                if span[ax] > 0:
                    hi = min(hi, room / span[ax])
        if lo > hi:
            return None
        s = float(rng.uniform(lo, hi))
        offs = []
        for ax, (n_src, n_dst) in enumerate(((w, wc), (h, hc))):
            ov = self.min_image_overlap * min(s * n_src, n_dst)
            t_lo, t_hi = ov - s * n_src, n_dst - ov
            if kept.any():
                b_lo = float(np.max(m - s * a[:, ax]))
                b_hi = float(np.min(n_dst - m - s * b[:, ax]))
                if b_lo > b_hi + 1e-9:
                    return None
                if max(t_lo, b_lo) <= min(t_hi, b_hi):
                    t_lo, t_hi = max(t_lo, b_lo), min(t_hi, b_hi)
                else:  # the bodies rule: the image may cover less of the canvas
                    t_lo, t_hi = b_lo, max(b_lo, b_hi)
            offs.append(float(rng.uniform(t_lo, t_hi)))
        return s, offs[0], offs[1]


class SquareCrop:
    """The paper's Step-1 single-person crop: a square of side ``context * max(box w, box h)`` centred on the
    focus person's whole-body box (aspect ratio kept, out-of-image area padded), resized to ``size``. Optional
    jitter: side x ``scale`` range, centre shifted by up to ``shift`` x side along each axis, but never beyond the
    focus person's box (:func:`crop_centre`): a crop is centred on its labelled person, never on a neighbour
    (an ignored person, or one that is not the target). Other bodies become "present, not a target"
    (instance 255) and ignore regions (:func:`pmmd.augment.core.finish`)."""

    def __init__(self, size: int = 256, context: float = 1.2, scale=(1.0, 1.0), shift: float = 0.0) -> None:
        self.size, self.context, self.scale, self.shift = int(size), float(context), tuple(map(float, scale)), float(shift)

    def __call__(self, rec: dict[str, Any], st: AugState, rng: np.random.Generator) -> None:
        if st.focus is None:
            raise ValueError("SquareCrop crops around one person: make the sample with Pipeline(..., focus=k)")
        k = st.focus
        box = rec["bbox_body"][k].astype(np.float64)
        side = max(box[2] - box[0], box[3] - box[1]) * self.context * float(rng.uniform(*self.scale))
        cx, cy = crop_centre(box, self.shift * side, rng)
        s = self.size / side
        M = np.array([[s, 0, self.size / 2 - s * cx], [0, s, self.size / 2 - s * cy], [0, 0, 1.0]])
        st.keep_only = k  # finish() keeps only this person, after rendering every body
        image_affine(rec, st, M, (self.size, self.size))
        st.ops.append({"op": "square_crop", "person": k, "centre": (cx, cy), "side": side, "scale": s})


def crop_centre(box: np.ndarray, shift: float, rng: np.random.Generator) -> tuple[float, float]:
    """The centre of a crop around the xyxy ``box``: its centre, moved (``shift`` > 0 pixels) by a uniform offset
    of at most ``shift`` along each axis and at most half the box's extent there, so it always lies in the box."""
    x0, y0, x1, y1 = (float(v) for v in box)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    if shift > 0:
        rx, ry = min(shift, (x1 - x0) / 2), min(shift, (y1 - y0) / 2)
        cx += float(rng.uniform(-rx, rx))
        cy += float(rng.uniform(-ry, ry))
    return cx, cy
