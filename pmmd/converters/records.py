"""The record of one image: camera-frame SMPL parameters of all its bodies in (:class:`Bodies`), a pmmd record and
its person rejects out (:func:`build_record`); persons with joints but no mesh: :func:`build_joints_record`.

A converter reads its dataset, brings every body of an image into the OpenCV camera frame (smplx parameter names,
11 betas), and hands them to :func:`build_record` as :class:`Bodies`. ``build_record``

1. poses the bodies with the body model (batched, no grad; :mod:`pmmd.converters.posing`) from their parameters as
   stored (float32), and, where the converter says ``joints3d`` are the model's first J3 joints
   (``check_joints3d``), fills the 3D self-check ``joints3d_error`` (:func:`joints3d_error`),
2. applies the standard person rejects, in this order: ``nan_params`` (non-finite parameters), ``behind_camera``
   (a vertex at z < 1 mm), ``too_far`` (a vertex beyond the depth map's range), the converter's own ``check``
   (e.g. a reprojection self-check), ``outside_image`` (no pixel of the image sees the body), ``few_joints_in_image``
   (fewer than ``min_joints_in_image`` of the first ``count_joints`` projected joints inside the image), and then the
   converter's ``filtered`` reasons (dataset validity flags),
3. renders every renderable body of the image in one pass (rejected bodies too: they occlude the others) and fills
   the render-derived person fields; written persons get instance ids k + 1, bodies that are rendered but not
   written get :data:`pmmd.record.INSTANCE_UNLABELLED` (255),
4. marks every rejected person that is in the image (:mod:`pmmd.converters.rejected`: an ignore box, unlabelled
   pixels) and returns the record and one :class:`pmmd.shards.Reject` per rejected person, its mark in it.

A converter yields what :func:`pmmd.converters.rejected.finish_image` makes of that record and its rejects (the
image, or its reject where a rejected person cannot be located or ``--rejected-persons drop-image`` is set). Bodies
rejected before posing (``Bodies.reject``: missing or broken parameter files) and bodies behind the camera or too
far are not rendered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import cv2
import numpy as np

from pmmd.converters.arguments import JOINTS_BOX_MARGIN
from pmmd.converters.posing import POSE_PARAMS, PosePrefetch, as_stored, by_model, flipped_boxes, pose_selected
from pmmd.converters.rejected import apply_marks, mark_unlabelled, marked_reject, union_box
from pmmd.converters.timers import Timer
from pmmd.geometry import project
from pmmd.geometry.projection import MIN_DEPTH, front_part_box, whole_body_box
from pmmd.record import INSTANCE_UNLABELLED, NUM_BETAS, empty_persons
from pmmd.render.common import is_closed
from pmmd.shards import Reject
from pmmd.shards.schema import DEPTH_MAX_M

if TYPE_CHECKING:  # torch, smplx and open3d are imported when a conversion runs (fast `pmmd-prepare --help`)
    from pmmd.body import BodyModel


@dataclass
class Bodies:
    """All P bodies of one source image, camera frame, in the record's names and shapes (see pmmd.record).

    ``reject[k]``: (reason, message) decided before posing (e.g. a missing parameter file); such a body is neither
    posed nor rendered and its parameters may hold anything. ``filtered[k]``: a dataset filter's (reason, message);
    the body is still posed and rendered (instance 255). ``joints2d`` (confidence > 0) and ``box`` locate a
    rejected body in the image whatever its parameters are (its ignore box). ``reproj_error`` may be filled by the
    converter's check; ``joints3d_error`` is filled by :func:`build_record` (``check_joints3d``).
    """

    person_id: np.ndarray  # (P,) int
    betas: np.ndarray  # (P, 11)
    global_orient: np.ndarray  # (P, 3)
    body_pose: np.ndarray  # (P, 69)
    transl: np.ndarray  # (P, 3)
    is_kid: np.ndarray  # (P,) bool
    gender: np.ndarray  # (P,) int8 index into pmmd.record.GENDERS
    joints2d: np.ndarray  # (P, J2, 3) stored pixels + confidence
    joints3d: np.ndarray  # (P, J3, 3) camera frame, metres
    occlusion_source: np.ndarray  # (P,) in [0, 1] or NaN
    is_valid: np.ndarray  # (P,) bool
    has_smpl: bool | np.ndarray = True  # one value for all bodies, or (P,)
    has_transl: bool | np.ndarray = True
    has_joints2d: bool | np.ndarray = True
    has_joints3d: bool | np.ndarray = True
    pseudo_gt: int | np.ndarray = 0  # index into pmmd.record.PSEUDO_GT (the public fit the parameters come from,
    # 0 = none), one or (P,)
    reject: list = field(default_factory=list)
    filtered: list = field(default_factory=list)
    box: np.ndarray | None = None  # (P, 4) the dataset's own box xyxy, stored pixels (NaN rows: none), or None
    reproj_error: np.ndarray | None = None  # (P,) pixels, NaN if unchecked
    reproj_error_box: np.ndarray | None = None  # (P,) in units of the annotated box's long side, NaN if unchecked
    joints3d_error: np.ndarray | None = None  # (P,) metres, NaN if unchecked

    def __post_init__(self) -> None:
        p = len(self.person_id)
        self.reject = list(self.reject) or [None] * p
        self.filtered = list(self.filtered) or [None] * p
        if self.reproj_error is None:
            self.reproj_error = np.full(p, np.nan)
        if self.reproj_error_box is None:
            self.reproj_error_box = np.full(p, np.nan)
        if self.joints3d_error is None:
            self.joints3d_error = np.full(p, np.nan)
        if self.box is None:
            self.box = np.full((p, 4), np.nan)
        if self.betas.shape[-1] != NUM_BETAS:
            raise ValueError(f"Bodies.betas must have {NUM_BETAS} entries, got {self.betas.shape}")

    def __len__(self) -> int:
        return len(self.person_id)


@dataclass
class Posed:
    """Bodies posed by :func:`build_record`; arrays are indexed by ``index`` (positions in :class:`Bodies`)."""

    index: np.ndarray  # (Q,) positions of the posed bodies in Bodies
    vertices: np.ndarray  # (Q, V, 3) camera frame
    joints: np.ndarray  # (Q, J, 3)
    pelvis: np.ndarray  # (Q, 3)


Check = Callable[[Posed, Bodies], "list[tuple[str, str] | None]"]


def joints_in_image(uv: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Per body, how many points (P, J, 2) lie in the closed image rectangle [0, W] x [0, H]."""
    h, w = image_size
    ok = np.isfinite(uv).all(-1) & (uv[..., 0] >= 0) & (uv[..., 0] <= w) & (uv[..., 1] >= 0) & (uv[..., 1] <= h)
    return ok.sum(-1)


def joints3d_error(joints: np.ndarray, joints3d: np.ndarray) -> np.ndarray:
    """The 3D self-check per body: mean over joints of |joints - joints3d| (metres), for model joints (P, >= J3, 3)
    against a dataset's (P, J3, 3), compared joint for joint over the first J3; joints where ``joints3d`` is not
    finite are left out, NaN where none is."""
    j3 = np.asarray(joints3d, np.float64)
    d = np.linalg.norm(np.asarray(joints)[:, : j3.shape[1]] - j3, axis=-1)
    ok = np.isfinite(d)
    n = ok.sum(-1)
    with np.errstate(invalid="ignore"):
        return np.where(n > 0, np.where(ok, d, 0.0).sum(-1) / np.maximum(n, 1), np.nan)


def build_record(image: np.ndarray, K: np.ndarray, bodies: Bodies, model: "BodyModel | list[BodyModel]", *,
                 dataset: str, split: str, source: str, min_joints_in_image: int = 0, count_joints: int = 25,
                 check: Check | None = None, check_joints3d: bool = False, renderer: str | None = None,
                 poses: PosePrefetch | None = None) -> tuple[dict[str, Any], list[Reject]]:
    """The record of one image (written persons only, every rejected one in the image marked: ignore box and
    unlabelled pixels) and a marked Reject for every other person; see the module doc and
    :func:`pmmd.converters.rejected.finish_image`.

    ``check_joints3d``: ``bodies.joints3d`` are the body model's first J3 output joints (e.g. AGORA's 45, 3DPW's
    24 SMPL joints), so ``joints3d_error`` = :func:`joints3d_error` of the joints posed from the stored parameters
    against the stored ``joints3d`` is filled for every posed body (recomputable from the shard alone); otherwise it
    stays NaN.

    ``model``: one body model for every body, or a list with one per body (e.g. 3DPW's gendered actors; the
    models must share the faces, as SMPL's genders do). ``renderer``: :func:`pmmd.render.render_bodies`'s.
    ``poses``: bodies posed ahead (:class:`PosePrefetch`); the record is the same with or without.
    """
    from pmmd.render import render_bodies

    h, w = image.shape[:2]
    p = len(bodies)
    reason: list[tuple[str, str] | None] = list(bodies.reject)
    params = np.concatenate([as_stored(getattr(bodies, n), n) for n in POSE_PARAMS],
                            1)
    for k in range(p):
        if reason[k] is None and not np.isfinite(params[k]).all():
            reason[k] = ("nan_params", "SMPL parameters hold NaN or inf")
    idx = np.array([k for k in range(p) if reason[k] is None], dtype=np.int64)
    if poses is None and len(idx):  # this image's bodies and their mirrored twins (flipped_boxes): one call a model
        poses = PosePrefetch()
        for m, qs in by_model(model, idx):
            poses.add(m, *(getattr(bodies, n)[idx[qs]] for n in POSE_PARAMS), mirrored=True)
    posed = pose_selected(model, tuple(getattr(bodies, n) for n in POSE_PARAMS), idx, poses)
    verts = posed["vertices"]
    for q, k in enumerate(idx):
        zmin, zmax = float(verts[q, :, 2].min()), float(verts[q, :, 2].max())
        if zmin < MIN_DEPTH:
            reason[k] = ("behind_camera", f"body reaches z = {zmin:.3f} m (behind or at the camera)")
        elif zmax > DEPTH_MAX_M:
            reason[k] = ("too_far", f"body reaches z = {zmax:.2f} m, beyond the depth map's {DEPTH_MAX_M} m")
    keep = np.array([reason[k] is None for k in idx], dtype=bool)
    posed_ok = Posed(idx[keep], verts[keep], posed["joints"][keep], posed["pelvis"][keep])
    if check_joints3d and len(posed_ok.index):
        bodies.joints3d_error[posed_ok.index] = joints3d_error(
            posed_ok.joints, as_stored(bodies.joints3d[posed_ok.index], "joints3d"))
    untrusted: set[int] = set()  # bodies whose mesh the converter's check refuted: their silhouette is no mark
    if check is not None and len(posed_ok.index):
        for k, r in zip(posed_ok.index, check(posed_ok, bodies)):
            if r is not None and reason[k] is None:
                reason[k] = r
                untrusted.add(int(k))

    # Render every body that is in front of the camera, rejected by a check or not: it occludes the others.
    faces = (model[0] if isinstance(model, (list, tuple)) else model).faces
    with Timer("render"):
        res = render_bodies(posed_ok.vertices, faces, K, (h, w), alone=True, cull_backfaces=is_closed(faces),
                            renderer=renderer)
    uv = project(posed_ok.joints[:, :count_joints], K) if len(posed_ok.index) else np.zeros((0, count_joints, 2))
    n_in = joints_in_image(uv, (h, w))
    for q, k in enumerate(posed_ok.index):
        if reason[k] is not None:
            continue
        if res.alone_pixels[q] == 0:
            reason[k] = ("outside_image", "no pixel of the image sees the body")
        elif n_in[q] < min_joints_in_image:
            reason[k] = ("few_joints_in_image",
                         f"{n_in[q]} of the first {count_joints} joints in the image, fewer than {min_joints_in_image}")
        elif bodies.filtered[k] is not None:
            reason[k] = bodies.filtered[k]

    written_q = np.array([q for q, k in enumerate(posed_ok.index) if reason[k] is None], dtype=np.int64)
    lut = np.full(256, INSTANCE_UNLABELLED, np.uint8)  # rendered body q (instance q + 1) -> written id or 255
    lut[0] = 0
    lut[written_q + 1] = np.arange(1, len(written_q) + 1)
    instance = cv2.LUT(res.instance, lut) if res.instance.dtype == np.uint8 else lut[res.instance]

    wk = posed_ok.index[written_q]
    out = empty_persons(bodies.joints2d.shape[1], bodies.joints3d.shape[1], len(wk))
    for name in ("global_orient", "body_pose", "betas", "transl", "is_kid", "gender", "person_id", "joints2d",
                 "joints3d", "occlusion_source", "is_valid", "reproj_error", "reproj_error_box", "joints3d_error"):
        out[name][:] = np.asarray(getattr(bodies, name))[wk]
    out["pelvis"][:] = posed_ok.pelvis[written_q]
    out["bbox_body"][:] = res.bbox_body[written_q]
    out["bbox_visible"][:] = res.bbox_visible[written_q]
    out["truncation"][:] = res.truncation[written_q]
    out["occlusion"][:] = res.occlusion[written_q]
    out["visible_pixels"][:] = res.visible_pixels[written_q]
    for name in ("has_smpl", "has_transl", "has_joints2d", "has_joints3d", "pseudo_gt"):
        out[name][:] = np.broadcast_to(np.asarray(getattr(bodies, name)), (p,))[wk]
    out["bbox_body_flipped"][:] = flipped_boxes(model, wk, out, K, w, poses)
    record = dict(image=image, K=np.asarray(K, np.float64), image_size=np.array([h, w], np.int32), dataset=dataset,
                  split=split, source=source, depth=res.depth, instance=instance,
                  ignore_boxes=np.zeros((0, 4), np.float32), **out)
    # Marks of the rejected persons: the mesh box of every posed body (rendered, too far, or the part in front of
    # the camera plane), the confident 2D joints' box and the dataset's box, their union the ignore region.
    mesh_box: dict[int, np.ndarray | None] = {int(k): res.bbox_body[q] for q, k in enumerate(posed_ok.index)}
    in_front: dict[int, bool] = {}
    for q, k in enumerate(idx):
        if reason[k] is not None and reason[k][0] == "too_far":
            mesh_box[int(k)] = whole_body_box(verts[q], K)[0]
        elif reason[k] is not None and reason[k][0] == "behind_camera":
            mesh_box[int(k)] = front_part_box(verts[q], faces, K, (h, w))
            in_front[int(k)] = mesh_box[int(k)] is not None
    joint_boxes = box_from_joints2d(bodies.joints2d) if p and bodies.joints2d.shape[1] else np.full((p, 4), np.nan)
    rejects, fill = [], []
    rendered = set(int(k) for k in posed_ok.index)
    for k, r in enumerate(reason):
        if r is None:
            continue
        outside = r[0] == "outside_image" or in_front.get(k) is False  # posed, and no pixel of the image sees it
        if k in in_front:  # straddles or is behind the camera plane: only its part in front can be seen (the 2D
            box = mesh_box[k]  # joints of points behind the camera are no evidence of a pixel)
        else:  # the dataset's own evidence marks a person whose posed body misses the image (a wrong fit)
            box = union_box(None if outside else mesh_box.get(k), joint_boxes[k], bodies.box[k])
        rejects.append(marked_reject(source, int(bodies.person_id[k]), r, box, (h, w), outside))
        fill.append(k not in rendered or k in untrusted or outside)
    apply_marks(record, rejects, fill)
    return record, rejects


# ------------------------------------------------------------------------------------------ joints-only persons
def box_from_joints2d(joints2d: np.ndarray, margin: float = JOINTS_BOX_MARGIN) -> np.ndarray:
    """float32 box xyxy of the confident joints (confidence > 0 and finite x, y) of ``joints2d`` (J, 3) or
    (P, J, 3), grown by ``margin`` x the box's width / height on each side; NaN where no joint is confident.
    Not clipped to the image (like the mesh box)."""
    j = np.asarray(joints2d, np.float64)
    single = j.ndim == 2
    j = j[None] if single else j
    ok = (j[..., 2] > 0) & np.isfinite(j[..., :2]).all(-1)
    out = np.full((j.shape[0], 4), np.nan)
    for p in range(j.shape[0]):
        if ok[p].any():
            xy = j[p, ok[p], :2]
            lo, hi = xy.min(0), xy.max(0)
            grow = margin * (hi - lo)
            out[p] = np.concatenate([lo - grow, hi + grow])
    out = out.astype(np.float32)
    return out[0] if single else out


def build_joints_record(image: np.ndarray, K: np.ndarray, person_id: np.ndarray, joints2d: np.ndarray,
                        joints3d: np.ndarray, *, dataset: str, split: str, source: str, pelvis_joint: int = 0,
                        margin: float = JOINTS_BOX_MARGIN, filtered: list | None = None
                        ) -> tuple[dict[str, Any], list[Reject]]:
    """Record of an image whose persons have 3D / 2D joints but no mesh (``has_smpl`` 0): ``bbox_body`` from
    :func:`box_from_joints2d` (``box_source`` 'joints2d'), ``pelvis`` = joint ``pelvis_joint`` of ``joints3d``
    (metric, camera frame; ``has_transl`` stays 0: there is no SMPL ``transl``), an empty depth map, an instance
    map whose pixels in each person's box are unlabelled (255: a body present, no mesh to draw), and NaN for the
    render-derived fields (truncation, occlusion, bbox_visible). Person rejects, in order: ``nan_joints``
    (non-finite joints3d), ``behind_camera`` (pelvis z < 1 mm), ``no_joints2d`` (no confident 2D joint),
    ``outside_image`` (the joint box misses the image), then ``filtered``; each rejected person in the image is an
    ignore box of its joints (an 'unlocated' one without confident joints:
    :func:`pmmd.converters.rejected.finish_image` rejects the image)."""
    from pmmd.record import BOX_SOURCES

    h, w = image.shape[:2]
    p = len(person_id)
    j2, j3 = np.asarray(joints2d, np.float64), np.asarray(joints3d, np.float64)
    boxes = box_from_joints2d(j2, margin) if p else np.zeros((0, 4), np.float32)
    reason: list[tuple[str, str] | None] = list(filtered) if filtered else [None] * p
    for k in range(p):
        r = None
        if not np.isfinite(j3[k]).all():
            r = ("nan_joints", "3D joints hold NaN or inf")
        elif j3[k, pelvis_joint, 2] < MIN_DEPTH:
            r = ("behind_camera", f"pelvis at z = {j3[k, pelvis_joint, 2]:.3f} m (behind or at the camera)")
        elif not np.isfinite(boxes[k]).all():
            r = ("no_joints2d", "no confident 2D joint to make a box from")
        elif boxes[k, 2] <= 0 or boxes[k, 3] <= 0 or boxes[k, 0] >= w or boxes[k, 1] >= h:
            r = ("outside_image", f"the 2D joint box {np.round(boxes[k], 1).tolist()} misses the {w}x{h} image")
        reason[k] = r or reason[k]
    keep = np.array([r is None for r in reason], bool)
    out = empty_persons(j2.shape[1], j3.shape[1], int(keep.sum()))
    out["person_id"][:] = np.asarray(person_id)[keep]
    out["joints2d"][:] = j2[keep]
    out["joints3d"][:] = j3[keep]
    out["pelvis"][:] = j3[keep, pelvis_joint]
    out["bbox_body"][:] = boxes[keep]
    out["box_source"][:] = BOX_SOURCES.index("joints2d")
    out["has_joints2d"][:] = True
    out["has_joints3d"][:] = True
    record = dict(image=image, K=np.asarray(K, np.float64), image_size=np.array([h, w], np.int32), dataset=dataset,
                  split=split, source=source, depth=np.zeros((h, w), np.float32),
                  instance=mark_unlabelled(np.zeros((h, w), np.uint8), boxes[keep]),
                  ignore_boxes=np.zeros((0, 4), np.float32), **out)
    rejects = [marked_reject(source, int(person_id[k]), r, boxes[k], (h, w)) for k, r in enumerate(reason)
               if r is not None]
    apply_marks(record, rejects, [True] * len(rejects))
    return record, rejects
