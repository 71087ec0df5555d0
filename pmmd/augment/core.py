"""The start of a sample's augmentation (:func:`begin`), the exact point/K updates (:func:`image_affine`), and the
final resampling (:func:`finish`).

Geometric ops change the record's K, 2D points and SMPL parameters at once (exactly) and only *compose*
their image-space map into the state's ``A`` (:class:`pmmd.augment.state.AugState`: 3x3, pixel-corner convention,
stored image -> current canvas). :func:`finish` then resamples image, depth and instance once with the composed
map and recomputes what depends on the pixels: visible boxes and pixel counts, truncation against the new canvas,
and whole-body boxes where an op invalidated them (flip, rotation) from the body model. Its steps, in order:
:func:`_plan` (what happens to the maps; the stored ones read where used), :func:`_resample_image`,
:func:`_warp_maps`, :func:`_log` (``augment``), :func:`_pose` (boxes, truncation, the re-render),
:func:`pmmd.augment.deferred.defer` (``maps: deferred``), :func:`_release_inputs`, :func:`_truncate`, the visible
figures, :func:`_kept` and :func:`_drop`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from pmmd.geometry.projection import box_outside_share, on_canvas
from pmmd.record import INSTANCE_UNLABELLED, PERSON_FIELD_NAMES, ignore_boxes
from pmmd.render import check_renderer, get_renderer
from pmmd.render.common import visible_boxes

from . import deferred, persons
from .state import AugState, Posing
from .warp import is_identity, warp_depth_instance, warp_image, warp_nearest

IMAGE_KEYS = ("image", "depth", "instance")
MAPS = ("render", "warp", "deferred")


def begin(record: dict[str, Any], bodies: Posing | None = None, focus: int | None = None
          ) -> tuple[dict[str, Any], AugState]:
    """A working copy of a reader record and its augmentation state, the identity map pending. Arrays are copied,
    except the image and maps: :func:`finish` resamples them into new arrays, and copies those it returns
    unresampled. A lazily read record's ``read_maps`` moves to the state. ``bodies`` and ``focus``: see
    :class:`AugState`."""
    rec = {k: (v.copy() if isinstance(v, np.ndarray) and k not in IMAGE_KEYS else v) for k, v in record.items()
           if k != "read_maps"}
    rec["K"] = np.asarray(rec["K"], np.float64)
    rec["ignore_boxes"] = ignore_boxes(rec).copy()
    if "bbox_body_flipped" not in rec:  # optional in memory (schema < 6 shards read NaN): a flip then poses
        rec["bbox_body_flipped"] = np.full((len(rec["global_orient"]), 4), np.nan, np.float32)
    h, w = (int(v) for v in rec["image_size"])
    rec.setdefault("augment", {})
    st = AugState(A=np.eye(3), src_size=(h, w), inputs={k: record[k] for k in IMAGE_KEYS if k in record},
                  read_maps=record.get("read_maps"), bodies=bodies, focus=None if focus is None else int(focus))
    return rec, st


def size_of(rec: dict[str, Any]) -> tuple[int, int]:
    return int(rec["image_size"][0]), int(rec["image_size"][1])


def apply_points(M: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Apply a 3x3 affine to (..., 2) points."""
    xy = np.asarray(xy, float)
    return xy @ M[:2, :2].T + M[:2, 2]


def transform_boxes(M: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """xyxy boxes through an axis-aligned affine (a box of transformed corners for anything else)."""
    b = np.asarray(boxes, float)
    corners = np.stack([b[:, [0, 1]], b[:, [2, 1]], b[:, [0, 3]], b[:, [2, 3]]], 1)
    c = apply_points(M, corners)
    return np.concatenate([c.min(1), c.max(1)], -1)


def image_affine(rec: dict[str, Any], st: AugState, M: np.ndarray, new_size: tuple[int, int], *,
                 K: np.ndarray | None = None, stale_boxes: bool = False) -> None:
    """Record an image-space map ``M`` (current canvas -> a new canvas of ``new_size``).

    By default the 3D scene stays put and ``K' = M K`` (valid for scale + translation, the exact image-space
    ops). Ops that also move the scene (flip, rotation) pass their own ``K`` and update SMPL / 3D fields
    themselves. 2D joints move as points; whole-body boxes move exactly for axis-aligned maps without
    flip, and are marked for recomputation from the mesh otherwise (``stale_boxes``).
    """
    M = np.asarray(M, float)
    st.A = M @ st.A
    rec["K"] = M @ rec["K"] if K is None else np.asarray(K, float)
    rec["image_size"] = np.array(new_size, np.int32)
    j = rec["joints2d"]
    if j.size:
        rec["joints2d"] = np.concatenate([apply_points(M, j[..., :2]), j[..., 2:]], -1).astype(j.dtype)
    if len(rec["bbox_body"]):
        rec["bbox_body"] = transform_boxes(M, rec["bbox_body"]).astype(np.float32)
    if len(rec["ignore_boxes"]):  # exact for every op but the in-plane rotation (there: the box of the corners)
        rec["ignore_boxes"] = transform_boxes(M, rec["ignore_boxes"]).astype(np.float32)
    if "bbox_body_flipped" in rec:  # the flipped boxes of the stored view only (HorizontalFlip reads them first)
        rec["bbox_body_flipped"] = np.full_like(rec["bbox_body_flipped"], np.nan)
    st.stale_boxes = st.stale_boxes or stale_boxes


def select_persons(rec: dict[str, Any], keep: np.ndarray) -> None:
    """Keep persons ``keep`` (bool (P,) or indices), renumbering the (already resampled) instance map."""
    p = len(rec["global_orient"])
    idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep, int)
    if len(idx) == p and np.array_equal(idx, np.arange(p)):
        return
    for name in PERSON_FIELD_NAMES:
        rec[name] = rec[name][idx]
    lut = np.zeros(256, np.uint8)
    lut[INSTANCE_UNLABELLED] = INSTANCE_UNLABELLED
    lut[idx + 1] = np.arange(1, len(idx) + 1)
    # a dropped body that still has pixels becomes "present but not a target"
    dropped = np.setdiff1d(np.arange(p), idx)
    lut[dropped + 1] = INSTANCE_UNLABELLED
    if "instance" in rec:  # maps: deferred has none (the trainer draws them with the same ids)
        rec["instance"] = lut[rec["instance"]]


def visible_stats(instance: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Visible boxes [cmin, rmin, cmax+1, rmax+1] (NaN if none) and visible pixel counts of bodies 1..p."""
    boxes = visible_boxes(instance, p)
    counts = np.bincount(instance.ravel(), minlength=256)[1:p + 1].astype(np.int32)
    return boxes, counts


def _render_maps(rec: dict[str, Any], which: np.ndarray, verts: np.ndarray, faces: np.ndarray,
                 warped: tuple | None, renderer: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Depth and instance of the labelled bodies rendered for the new view (exact by construction); pixels of
    unlabelled bodies (255, no parameters) come from the warped maps where they are in front. ``verts`` are the
    meshes of bodies ``which``; rendered: the meshed ones whose box touches the canvas (:func:`.persons.drawn`;
    bodies reaching behind the camera are clipped at the near plane by the z-buffer, see docs/rendering.md), with
    :func:`pmmd.render.render_bodies`'s renderer (back-face culled: exact for closed meshes such as SMPL's). Returns
    the visible boxes and pixel counts of all P bodies when the render alone decides them (no warped pixels merged
    in), else None."""
    h, w = size_of(rec)
    p = len(rec["global_orient"])
    on = np.flatnonzero(persons.drawn(rec)[which])  # the bodies maps: deferred draws too
    depth, inst = np.zeros((h, w), np.float32), np.zeros((h, w), np.uint8)
    boxes, counts = np.full((p, 4), np.nan, np.float32), np.zeros(p, np.int32)
    if len(on):
        r = get_renderer(renderer, threads=1, cull_backfaces=True).render(
            verts[on], faces, rec["K"], (h, w), alone=False, boxes=False)
        lut = np.zeros(256, np.uint8)
        lut[np.arange(1, len(on) + 1)] = which[on] + 1
        depth, inst = r.depth, (cv2.LUT(r.instance, lut) if r.instance.size else r.instance)
        boxes[which[on]], counts[which[on]] = r.bbox_visible, r.visible_pixels
    stats = (boxes, counts)
    if warped is not None:
        wd, wi = warped
        un = (wi == INSTANCE_UNLABELLED) & ((inst == 0) | (wd < depth))
        depth, inst = np.where(un, wd, depth), np.where(un, wi, inst)
        stats = None
    rec["depth"], rec["instance"] = depth.astype(np.float32, copy=False), inst.astype(np.uint8, copy=False)
    return stats


@dataclass(frozen=True)
class _Plan:
    """What :func:`finish` does with one record's maps, decided before anything is resampled."""

    mesh: np.ndarray  # (P,) bool: persons with a body mesh (persons.meshed)
    moved: bool  # the composed map is not the identity: image and maps are resampled
    unread: bool  # the stored maps were left unread: the sample does not use them (_load_maps)
    has_maps: bool  # the record has maps (read, or left unread)
    render: bool  # maps: render re-renders them for the new view
    defer: bool  # maps: deferred ships what the trainer needs to draw them

    @property
    def label(self) -> str:
        """``augment["maps"]``: how the returned maps were made."""
        if self.render or self.defer:
            return "render" if self.render else "deferred"
        return "warp" if self.moved and self.has_maps else "stored"


def _load_maps(rec: dict[str, Any], st: AugState, maps: str, redrawn: bool) -> bool:
    """Read a lazily read record's stored maps (:class:`pmmd.shards.ShardDataset` ``maps="lazy"``) unless the
    sample does not use them, and say so (True: not read, not needed). Maps re-rendered or deferred for a moved
    view with bodies (``redrawn``) use the stored ones only for the pixels of unlabelled bodies (id 255), which the
    shard counts (schema 6; an older shard's count is unknown, so its maps are read)."""
    load, st.read_maps = st.read_maps, None
    if load is None:
        return False
    if maps != "warp" and redrawn and int(rec.get("unlabelled_pixels", -1)) == 0:
        return True
    rec["depth"], rec["instance"] = load()
    return False


def _plan(rec: dict[str, Any], st: AugState, maps: str) -> _Plan:
    """Decide the maps' fate (reading the stored ones where the sample uses them): a moved view of bodies is
    rendered (or deferred) unless ``maps`` is ``warp``; any other moved view's maps are warped."""
    mesh = persons.meshed(rec)
    moved = not is_identity(st.A, st.src_size, size_of(rec))
    redrawn = moved and bool(mesh.any())
    unread = _load_maps(rec, st, maps, redrawn)
    has_maps = "depth" in rec or unread
    drawn = has_maps and maps != "warp" and redrawn
    return _Plan(mesh, moved, unread, has_maps, render=drawn and maps != "deferred", defer=drawn and maps == "deferred")


def _resample_image(rec: dict[str, Any], st: AugState, plan: _Plan, pad_value) -> None:
    """The image through the composed map, and ``valid``: the canvas pixels that hold image content."""
    size = size_of(rec)
    if plan.moved:
        rec["image"] = warp_image(rec["image"], st.A, size, pad_value)
        rec["valid"] = warp_nearest(np.ones(st.src_size, np.uint8), st.A, size).astype(bool)
    else:
        rec["valid"] = np.ones(size, bool)


def _warp_maps(rec: dict[str, Any], st: AugState, plan: _Plan) -> tuple[np.ndarray, np.ndarray] | None:
    """The stored maps of a moved view warped to the canvas, where they are returned (``warp``) or their unlabelled
    bodies' pixels are merged into the render (or shipped with the deferred draw); None where nothing is warped."""
    if not (plan.has_maps and plan.moved and not plan.unread):
        return None
    if (plan.render or plan.defer) and not (rec["instance"] == INSTANCE_UNLABELLED).any():
        return None
    warped = warp_depth_instance(rec["depth"], rec["instance"], st.A, size_of(rec))
    rec["depth"], rec["instance"] = warped
    return warped


def _log(rec: dict[str, Any], st: AugState, plan: _Plan) -> None:
    """``augment``: the composed map, how the maps were made, and the ops (the photometric ones append later)."""
    rec["augment"]["A"] = st.A
    rec["augment"]["maps"] = plan.label
    rec["augment"]["ops"] = st.ops


def _where(box: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(P,) bool each: xyxy boxes wholly inside the (H, W) canvas, and wholly outside it."""
    h, w = size
    inside = (box[:, 0] >= 0) & (box[:, 1] >= 0) & (box[:, 2] <= w) & (box[:, 3] <= h)
    outside = (box[:, 2] <= 0) | (box[:, 3] <= 0) | (box[:, 0] >= w) | (box[:, 1] >= h)
    return inside, outside


def _cut(box: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(P,) bool: finite boxes the canvas edge cuts (their truncation depends on the body, not the box)."""
    inside, outside = _where(box, size)
    return ~inside & ~outside & np.isfinite(box).all(1)


def _targets(st: AugState, p: int) -> np.ndarray:
    """(P,) bool: the persons whose figures matter (Step-1: only the ``keep_only`` person)."""
    return np.ones(p, bool) if st.keep_only is None else np.arange(p) == int(st.keep_only)


def _posed(box: np.ndarray, st: AugState, plan: _Plan, need: np.ndarray, partial: np.ndarray,
           size: tuple[int, int]) -> np.ndarray:
    """Indices of the bodies to pose: for the render every meshed body the canvas can show (all of them where the
    boxes come from the meshes, or the meshes are at hand), else those needing a box or a truncation."""
    if plan.render and (st.stale_boxes or st.verts is not None):
        return np.flatnonzero(plan.mesh)
    if plan.render:
        return np.flatnonzero((persons.touches(box, size) & plan.mesh) | partial)
    return np.flatnonzero(need | partial)


def _pose(rec: dict[str, Any], st: AugState, plan: _Plan, warped: tuple | None, samples: int, renderer: str
          ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """Pose what the new view needs: the whole-body boxes the ops left stale and the truncation of bodies the canvas
    cuts (of the targets; ``deferred`` leaves the truncation to the trainer), and for ``render`` the maps of every
    body the canvas can show (:func:`_render_maps`). Returns the whole-body boxes (P, 4) float64 and the render's
    visible figures (None: not decided by the render)."""
    size = size_of(rec)
    p = len(rec["global_orient"])
    box = rec["bbox_body"].astype(np.float64)
    only = _targets(st, p)
    need = (plan.mesh if st.stale_boxes else np.zeros(p, bool)) & only
    partial = np.zeros(p, bool) if plan.defer else _cut(box, size) & plan.mesh & only
    if not p or not (need.any() or partial.any() or plan.render):
        return box, None
    if st.bodies is None:
        raise ValueError("this augmentation needs the body model (pass begin(record, bodies=BodyModels(...)))")
    from .truncation import boxes_and_truncation

    which = _posed(box, st, plan, need, partial, size)
    if st.verts is not None:
        verts = st.verts[which]
    else:
        verts = st.bodies.forward(rec, which)["vertices"] if len(which) else np.zeros((0, 0, 3))
    sel = need[which] | partial[which]
    b, t = boxes_and_truncation(verts[sel], st.bodies.faces(), rec["K"], size, samples, renderer=renderer,
                                truncation=not plan.defer)
    ws = which[sel]
    box[ws] = np.where(need[ws, None], b, box[ws])
    rec["bbox_body"] = box.astype(np.float32)
    rec["truncation"][ws] = t
    stats = _render_maps(rec, which, verts, st.bodies.faces(), warped, renderer) if plan.render else None
    return box, stats


def _release_inputs(rec: dict[str, Any], st: AugState) -> None:
    """Copy the caller's arrays the record would hand back unresampled (the photometric ops write), drop the
    meshes."""
    st.verts = None
    for k, v in st.inputs.items():
        if rec.get(k) is v:
            rec[k] = v.copy()


def _truncate(rec: dict[str, Any], box: np.ndarray, mesh: np.ndarray) -> None:
    """``truncation`` against the canvas: 0 inside, 1 outside; a person without a mesh: its box's share outside."""
    size = size_of(rec)
    inside, outside = _where(box, size)
    for k in np.flatnonzero(~mesh & np.isfinite(box).all(1)):
        rec["truncation"][k] = box_outside_share(box[k], size)
    rec["truncation"][inside] = 0.0
    rec["truncation"][outside] = 1.0


def _kept(rec: dict[str, Any], st: AugState, box: np.ndarray, mesh: np.ndarray, drop_outside: bool,
          min_visible_pixels: int) -> np.ndarray:
    """(P,) bool: the persons that stay targets. Step-1: the ``keep_only`` person (every other body is present,
    not a target); else all but those outside the canvas (``drop_outside``) and those with fewer visible pixels
    than ``min_visible_pixels`` (persons without a mesh have no pixels by construction)."""
    p = len(rec["global_orient"])
    if st.keep_only is not None:
        return np.arange(p) == int(st.keep_only)
    keep = np.ones(p, bool)
    if drop_outside:
        keep &= ~_where(box, size_of(rec))[1]
    if min_visible_pixels > 0:
        keep &= (rec["visible_pixels"] >= min_visible_pixels) | ~mesh
    return keep


def _drop(rec: dict[str, Any], st: AugState, plan: _Plan, keep: np.ndarray) -> None:
    """Keep persons ``keep``. A dropped person still on the canvas is an ignore region, never background; regions
    that left the canvas (or have no area) are dropped, the rest stay unclipped."""
    regions = np.concatenate([rec["ignore_boxes"], person_regions(rec, ~keep)])
    rec["ignore_boxes"] = regions[on_canvas(regions, size_of(rec))]
    if plan.defer:
        deferred.select(rec, st, np.flatnonzero(keep))
    if st.keep_only is None and not keep.all():
        rec["augment"]["dropped_person_ids"] = rec["person_id"][~keep].tolist()
    select_persons(rec, keep)


def finish(rec: dict[str, Any], st: AugState, *, pad_value=0, maps: str = "render", truncation_samples: int = 64,
           drop_outside: bool = True, min_visible_pixels: int = 0, renderer: str | None = None) -> dict[str, Any]:
    """Resample the image (and maps) with the composed map, refresh the pixel-derived person fields, drop
    persons that left the canvas, and return the record (``augment`` holds what was applied).

    ``maps``: ``"render"`` re-renders depth and instance of the labelled bodies for the new view from their
    SMPL parameters (exact); ``"warp"`` resamples the stored maps (ids nearest, depth bilinear in 1/z inside a
    body; see docs/augmentation.md for its measured error); ``"deferred"``: where ``render`` would render, ship
    what the trainer needs to draw the same maps on its device instead (:mod:`.deferred`). The state's
    ``keep_only`` keeps only that person (Step-1 crops; every other body becomes "present, not a target", id 255),
    else ``drop_outside`` and ``min_visible_pixels`` decide (:func:`_kept`). Every person dropped whose box still
    overlaps the canvas is appended to ``ignore_boxes`` (:func:`person_regions`), so that no detector takes it for
    background. ``renderer``: ``zbuffer`` (default) or ``raycast`` for the re-render and the truncation
    (:mod:`pmmd.render`). Persons without a mesh (:func:`.persons.meshed`) are never posed: their boxes move as
    boxes.
    """
    if maps not in MAPS:
        raise ValueError(f"maps must be one of {', '.join(MAPS)}")
    renderer = check_renderer(renderer)
    plan = _plan(rec, st, maps)
    _resample_image(rec, st, plan, pad_value)
    warped = _warp_maps(rec, st, plan)
    _log(rec, st, plan)
    box, stats = _pose(rec, st, plan, warped, truncation_samples, renderer)
    if plan.defer:  # the bodies the canvas cuts: the trainer estimates their truncation from its draw
        pending = _cut(box, size_of(rec)) & plan.mesh & _targets(st, len(box))
        deferred.defer(rec, st, warped, pending, truncation_samples)
    _release_inputs(rec, st)
    _truncate(rec, box, plan.mesh)
    if plan.has_maps and not plan.defer:
        rec["bbox_visible"], rec["visible_pixels"] = stats if stats is not None else \
            visible_stats(rec["instance"], len(box))
    _drop(rec, st, plan, _kept(rec, st, box, plan.mesh, drop_outside, min_visible_pixels))
    return rec


def person_regions(rec: dict[str, Any], which: np.ndarray) -> np.ndarray:
    """(D, 4) float32 xyxy ignore regions of persons ``which`` ((P,) bool): each one's whole-body box, else (no
    finite box: a body reaching behind the camera) its visible box, persons with neither left out."""
    box = rec["bbox_body"][which].astype(np.float32)
    vis = rec["bbox_visible"][which].astype(np.float32)
    box = np.where(np.isfinite(box).all(1, keepdims=True), box, vis)
    return box[np.isfinite(box).all(1)].reshape(-1, 4)
