"""Shared converter machinery: camera-frame SMPL parameters of all bodies of one image in, a pmmd record out.

A converter reads its dataset, brings every body of an image into the OpenCV camera frame (smplx parameter names,
11 betas), and hands them to :func:`build_record` as :class:`Bodies`. ``build_record``

1. poses the bodies with the body model (batched, no grad) from their parameters as stored (float32), and, where
   the converter says ``joints3d`` are the model's first J3 joints (``check_joints3d``), fills the 3D self-check
   ``joints3d_error`` (:func:`joints3d_error`),
2. applies the standard person rejects, in this order: ``nan_params`` (non-finite parameters), ``behind_camera``
   (a vertex at z < 1 mm), ``too_far`` (a vertex beyond the depth map's range), the converter's own ``check``
   (e.g. a reprojection self-check), ``outside_image`` (no pixel of the image sees the body), ``few_joints_in_image``
   (fewer than ``min_joints_in_image`` of the first ``count_joints`` projected joints inside the image), and then the
   converter's ``filtered`` reasons (dataset validity flags),
3. renders every renderable body of the image in one pass (rejected bodies too: they occlude the others) and fills
   the render-derived person fields; written persons get instance ids k + 1, bodies that are rendered but not
   written get :data:`pmmd.record.INSTANCE_UNLABELLED` (255),
4. marks every rejected person that is in the image (section "rejected persons": an ignore box, unlabelled pixels)
   and returns the record and one :class:`pmmd.shards.Reject` per rejected person, its mark in it.

A converter yields what :func:`finish_image` makes of that record and its rejects (the image, or its reject where a
rejected person cannot be located or ``--rejected-persons drop-image`` is set). Bodies rejected before posing
(``Bodies.reject``: missing or broken parameter files) and bodies behind the camera or too far are not rendered.
Body models come from the process's registry (:func:`cached_body_model`), so converters create them lazily inside
workers and never pickle them into units.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import cv2
import numpy as np

from pmmd.body.mirror import mirror_bodies
from pmmd.converters.resize import area_resize
from pmmd.geometry import project
from pmmd.geometry.projection import MIN_DEPTH, front_part_box, whole_body_box
from pmmd.record import INSTANCE_UNLABELLED, NUM_BETAS, PERSON_FIELD, empty_persons, ignore_boxes, num_persons
from pmmd.render.common import is_closed
from pmmd.shards import Reject, add_runner_arguments
from pmmd.shards.ledger import REJECTED_PERSONS
from pmmd.shards.schema import DEFAULT_JPEG_QUALITY, DEPTH_MAX_M, LEDGER  # noqa: F401  (the first: converters')
from pmmd.threads import torch_threads

if TYPE_CHECKING:  # torch, smplx and open3d are imported when a conversion runs (fast `pmmd-prepare --help`)
    from pmmd.body import BodyModel

DEFAULT_MAX_LONG_SIDE = 1280
TIMES: dict[str, float] = defaultdict(float)  # seconds per stage in this process (benchmarks read it)


class ImageError(Exception):
    """An image that cannot be used; ``reason`` is the reject code ('missing_image', 'unreadable_image', ...)."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class Timer:
    """``with Timer('render'):`` adds the block's wall time to ``TIMES['render']``."""

    def __init__(self, stage: str) -> None:
        self.stage = stage

    def __enter__(self) -> "Timer":
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        TIMES[self.stage] += time.perf_counter() - self.t0


# ------------------------------------------------------------------------------------------- options, paths
def check_options(args: Any, counts: tuple[str, ...]) -> None:
    """ValueError (one line) for option values no run can use: each of ``counts`` (argparse dests, e.g.
    'images_per_unit') and ``workers`` / ``max_long_side`` must be >= 1, and ``--out`` must not name a file."""
    for name in ("workers", "max_long_side", *counts):
        value = getattr(args, name, None)
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
            raise ValueError(f"--{name.replace('_', '-')} must be a whole number >= 1, got {value!r}")
    out = Path(str(getattr(args, "out", "") or "."))
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder (give a folder for shards and manifest)")


def require_root_and_split(args: Any) -> None:
    """ValueError (one line; pmmd-prepare exits 2) unless ``--root`` and ``--split`` are given or ``--sample`` set
    them."""
    if not getattr(args, "root", None) or not getattr(args, "split", None):
        raise ValueError("--root and --split are required (or --sample)")


def require_smpl_dir(args: Any, fits_option: str | None) -> None:
    """ValueError (one line; pmmd-prepare exits 2) when ``fits_option`` (the option that gives SMPL fits, e.g.
    '--eft'; None: no fits, so no body model is loaded) is given and neither ``--smpl-dir`` nor $PMMD_SMPL_DIR names
    the SMPL folder."""
    from pmmd.body.files import ENV_VAR

    if fits_option and not getattr(args, "smpl_dir", None) and not os.environ.get(ENV_VAR):
        raise ValueError(f"{fits_option} needs --smpl-dir: the SMPL folder with the neutral model the fits are posed "
                         f"with (or set {ENV_VAR})")


def add_output_arguments(p: argparse.ArgumentParser, sample_format: str, converts: str = "it") -> None:
    """The options every converter shares: stored long side, JPEG quality, ``--sample`` (pmmd's sample in
    ``sample_format``, then converting ``converts``), ``--no-progress``, ``--rejected-persons`` and the runner's
    (workers, threads, part, start method, renderer)."""
    sample_help = (f"write pmmd's {sample_format}-format sample (stand-in bodies, NOT SMPL) under --out and convert "
                   f"{converts}")
    p.add_argument("--max-long-side", type=int, default=DEFAULT_MAX_LONG_SIDE,
                   help="stored long side; larger images are downscaled (default %(default)s)")
    p.add_argument("--jpeg-quality", type=int, default=DEFAULT_JPEG_QUALITY,
                   help="JPEG quality of re-encoded images (default %(default)s: docs/shard-format.md)")
    p.add_argument("--sample", action="store_true", help=sample_help)
    p.add_argument("--no-progress", action="store_true")
    add_label_arguments(p)
    add_runner_arguments(p)


def clean_relative(path: str | os.PathLike) -> str | None:
    """``path`` as a clean relative POSIX path (no '.', no '..', no empty parts), or None if it is absolute or
    climbs out of its base. Purely lexical: symlinks below the base (the user's own) are followed later as usual."""
    text = str(path).replace("\\", "/")
    if not text or text.startswith("/") or (len(text) > 1 and text[1] == ":"):
        return None
    parts: list[str] = []
    for part in text.split("/"):
        if part in ("", "."):
            continue
        if part == "..":
            if not parts:
                return None
            parts.pop()
        else:
            parts.append(part)
    return "/".join(parts) or None


def input_folder(path: str | os.PathLike) -> str:
    """An input folder option (``--root``, a fits folder) as every path below it is named: user expanded, absolute,
    symlinks resolved, as :func:`pmmd.shards.describe_sources` records it, so that the runner writes the paths that
    reject messages name below it relative to it (:func:`pmmd.shards.ledger.relative_message`)."""
    return str(Path(path).expanduser().resolve())


def relative_inside(path: str | os.PathLike, base: str | os.PathLike) -> str | None:
    """Clean relative path of ``path`` below ``base`` (lexically, both made absolute), or None if outside."""
    p, b = os.path.normpath(os.path.abspath(path)), os.path.normpath(os.path.abspath(base))
    rel = os.path.relpath(p, b)
    return None if rel == os.curdir else clean_relative(rel)


# ---------------------------------------------------------------------------------------------------- images
def stored_size(height: int, width: int, max_long_side: int | None) -> tuple[int, int]:
    """(H, W) an image of ``height`` x ``width`` is stored at: scaled down (never up) to the long-side cap."""
    if not max_long_side or max(height, width) <= max_long_side:
        return int(height), int(width)
    s = max_long_side / max(height, width)
    return max(1, round(height * s)), max(1, round(width * s))


_JPEG_SOI, _JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
_PNG_SIG, _PNG_IEND = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"


def _kind(data: bytes) -> str | None:
    return "JPEG" if data.startswith(_JPEG_SOI) else "PNG" if data.startswith(_PNG_SIG) else None


def _ends_complete(data: bytes) -> bool:
    """The bytes end with JPEG's end-of-image marker or PNG's IEND chunk (trailing zero padding allowed)."""
    return data.rstrip(b"\0").endswith(_JPEG_EOI if data.startswith(_JPEG_SOI) else _PNG_IEND)


def incomplete_image(data: bytes) -> str | None:
    """Why the bytes of a JPEG or PNG file (told apart by content, not by name: AGORA ``.png`` files may hold JPEG
    data) are incomplete, or None. OpenCV decodes a truncated file with only a libjpeg / libpng warning and fills
    the missing rows with grey, so a file must end with JPEG's end-of-image marker or PNG's IEND chunk. A file that
    does not (data appended after the end, e.g. camera trailers) is decoded by Pillow, which raises on truncation."""
    kind = _kind(data)
    if kind is None or _ends_complete(data):
        return None  # another format (OpenCV's decoder decides), or complete
    from PIL import Image, ImageFile  # slow path, rare: torchvision's dependency

    before, ImageFile.LOAD_TRUNCATED_IMAGES = ImageFile.LOAD_TRUNCATED_IMAGES, False
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
    except (OSError, EOFError) as e:  # 'image file is truncated (n bytes not processed)'
        if isinstance(e, EOFError) or "truncated" in str(e):
            return f"truncated {kind} data ({len(data)} bytes, no end-of-image marker; {e})"
    except Exception:  # not an image at all: OpenCV's decoder fails next ('unreadable_image')
        pass
    finally:
        ImageFile.LOAD_TRUNCATED_IMAGES = before
    return None


# Decoded straight into RGB where OpenCV can (>= 4.10: the codec writes RGB, no extra pass over the pixels).
_DECODES_RGB = hasattr(cv2, "IMREAD_COLOR_RGB")
_READ_FLAGS = (cv2.IMREAD_COLOR_RGB if _DECODES_RGB else cv2.IMREAD_COLOR) | cv2.IMREAD_IGNORE_ORIENTATION


def load_image(path: str | os.PathLike, max_long_side: int | None = DEFAULT_MAX_LONG_SIDE
               ) -> tuple[np.ndarray, tuple[int, int]]:
    """RGB uint8 image at the stored resolution and the (H, W) of the file.

    Raises :class:`ImageError` ('missing_image', 'truncated_image' (:func:`incomplete_image`), 'unreadable_image').
    Downscaling (:func:`downscale_to_stored`) is ``cv2.INTER_AREA``'s pixel-area average, which is pixel-area
    aligned, so K and 2D points scale by exactly (W'/W, H'/H) (docs/conventions.md).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageError("missing_image", f"image file not found: {p}")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ImageError("unreadable_image", f"cannot read {p}: {e.strerror or e}") from None
    with Timer("image_check"):
        problem = incomplete_image(data)
    if problem:
        raise ImageError("truncated_image", f"{p}: {problem}")
    with Timer("png_decode"):
        img = cv2.imdecode(np.frombuffer(data, np.uint8), _READ_FLAGS)
    if img is None:
        raise ImageError("unreadable_image", f"image does not decode: {p}")
    h, w = img.shape[:2]
    img = downscale_to_stored(img, max_long_side)  # per channel: the same pixels in either channel order
    if not _DECODES_RGB:
        with Timer("resize"):
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=img)
    return img, (h, w)


def downscale_to_stored(image: np.ndarray, max_long_side: int | None) -> np.ndarray:
    """``image`` at its :func:`stored_size` by pixel-area averaging (:func:`pmmd.converters.resize.area_resize`,
    ``cv2.INTER_AREA``'s result), or ``image`` itself if it is small enough."""
    h, w = image.shape[:2]
    H, W = stored_size(h, w, max_long_side)
    if (H, W) == (h, w):
        return image
    with Timer("resize"):
        return area_resize(image, (H, W))


# ------------------------------------------------------------------------------------------------ body model
def cached_body_model(smpl_dir: str | os.PathLike | None, gender: str = "neutral",
                      kid_template: str | os.PathLike | bool | None = None) -> BodyModel:
    """The process's body model (:func:`pmmd.body.registry.body_model`)."""
    from pmmd.body.registry import body_model

    return body_model(smpl_dir, gender, kid_template)


def pose_bodies(model: BodyModel, betas: np.ndarray, global_orient: np.ndarray, body_pose: np.ndarray,
                transl: np.ndarray, batch_size: int = 64) -> dict[str, np.ndarray]:
    """Vertices (P, V, 3), joints (P, J, 3) and pelvis (P, 3) as float64 numpy, in batches without grad, with a
    fixed thread count (:meth:`pmmd.body.BodyModel.pose`), so that the result does not depend on --workers or
    the machine's cores."""
    n = len(betas)
    out: dict[str, list[np.ndarray]] = {"vertices": [], "joints": [], "pelvis": []}
    with Timer("body_model"):
        for s in range(0, n, batch_size):
            r = model.pose(betas[s:s + batch_size], global_orient[s:s + batch_size], body_pose[s:s + batch_size],
                           transl[s:s + batch_size])
            for k in out:
                out[k].append(r[k].astype(np.float64))
    return {k: np.concatenate(v) if v else np.zeros((0,) + s) for (k, v), s in zip(out.items(), _shapes(model))}


def _shapes(model: BodyModel) -> tuple[tuple[int, ...], ...]:
    """Per-body shapes of :func:`pose_bodies`' vertices, joints and pelvis."""
    return (model.smpl.v_template.shape[0], 3), (45, 3), (3,)


def rest_pelvis(model: BodyModel, betas: np.ndarray) -> np.ndarray:
    """J0(betas) (B, 3) as float64 numpy, with the forward's fixed thread count (:data:`pmmd.threads.FORWARD_THREADS`)."""
    import torch

    with torch.no_grad(), torch_threads():
        return model.rest_pelvis(betas).double().numpy()


# ---------------------------------------------------------------------------------------------------- record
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
    pseudo_gt: int | np.ndarray = 0  # index into pmmd.record.PSEUDO_GT, one or (P,)
    reject: list = field(default_factory=list)
    filtered: list = field(default_factory=list)
    box: np.ndarray | None = None  # (P, 4) the dataset's own box xyxy, stored pixels (NaN rows: none), or None
    reproj_error: np.ndarray | None = None  # (P,) pixels, NaN if unchecked
    reproj_error_box: np.ndarray | None = None  # (P,) in units of the annotated box's long side, NaN if unchecked
    joints3d_error: np.ndarray | None = None  # (P,) metres, NaN if unchecked
    pseudo_gt: int = 0  # index into pmmd.record.PSEUDO_GT: the public fit the parameters come from (0 = none)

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


def _stored(x: np.ndarray, name: str) -> np.ndarray:
    """A parameter array as the shard stores it (record dtype), so that what is posed is what is written."""
    with np.errstate(over="ignore"):  # a value beyond float32's range becomes inf (then nan_params)
        return np.asarray(x).astype(PERSON_FIELD[name].dtype)


_POSE_PARAMS = ("betas", "global_orient", "body_pose", "transl")


class PosePrefetch:
    """Bodies posed ahead in big batches and handed out by model and exact parameters.

    :meth:`pmmd.body.BodyModel.pose` gives a body the same arrays bit for bit whatever batch it is posed in
    (pmmd.body.lbs, ``BLOCK_ROWS``), and a batch of 1 costs about what 16 bodies cost (benchmarks/bench_body.py;
    docs/performance.md), so a converter that knows the parameters of its next frames (3DPW:
    a unit's camera-frame fits) poses them together with :meth:`add`, then passes this to :func:`build_record`,
    whose :meth:`pose` takes the prefetched rows and poses only the rest. Rows are keyed by the float32
    parameters the forward sees, so a miss costs time, never a different result; :meth:`clear` drops what is left.
    """

    def __init__(self) -> None:
        self._rows: dict[tuple[int, bytes], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    @staticmethod
    def _keys(model: BodyModel, params: tuple[np.ndarray, ...]) -> list[tuple[int, bytes]]:
        flat = np.concatenate([np.asarray(a, np.float32).reshape(len(params[0]), -1) for a in params], 1)
        return [(id(model), row.tobytes()) for row in flat]

    def add(self, model: BodyModel, betas: np.ndarray, global_orient: np.ndarray, body_pose: np.ndarray,
            transl: np.ndarray, mirrored: bool = False) -> None:
        """Pose the bodies whose stored (float32) parameters are finite, in one batched :func:`pose_bodies` call,
        and keep them; with ``mirrored`` also (in the same call) the mirrored bodies :func:`flipped_boxes` poses
        for those of them that are written (their pelvis is J0(betas) + transl in float32, as
        :meth:`pmmd.body.BodyModel.pose` adds it: a mismatch would only cost a miss)."""
        stored = {n: _stored(a, n) for a, n in zip((betas, global_orient, body_pose, transl), _POSE_PARAMS)}
        ok = np.isfinite(np.concatenate([a.reshape(len(a), -1) for a in stored.values()], 1)).all(1)
        params = [a[ok] for a in stored.values()]
        if mirrored:
            persons = dict(zip(_POSE_PARAMS, params))
            persons["pelvis"] = _stored(rest_pelvis(model, persons["betas"]), "pelvis") + persons["transl"]
            params = [np.concatenate([a, m]) for a, m in zip(params, (persons["betas"], *mirrored_bodies(persons)[:3]))]
        r = pose_bodies(model, *params)
        for q, key in enumerate(self._keys(model, params)):
            self._rows[key] = (r["vertices"][q], r["joints"][q], r["pelvis"][q])

    def pose(self, model: BodyModel, betas: np.ndarray, global_orient: np.ndarray, body_pose: np.ndarray,
             transl: np.ndarray) -> dict[str, np.ndarray]:
        """:func:`pose_bodies`' result: prefetched rows taken out of the store, the others posed in one batch."""
        params = (betas, global_orient, body_pose, transl)
        got = [self._rows.pop(k, None) for k in self._keys(model, params)]
        miss = np.array([g is None for g in got], bool)
        if miss.all():
            return pose_bodies(model, *params)
        if miss.any():
            r = pose_bodies(model, *(np.asarray(a)[miss] for a in params))
            posed = iter(zip(r["vertices"], r["joints"], r["pelvis"]))
            got = [next(posed) if g is None else g for g in got]
        return {k: np.stack([g[i] for g in got]) for i, k in enumerate(("vertices", "joints", "pelvis"))}

    def clear(self) -> None:
        self._rows.clear()

    def __len__(self) -> int:
        return len(self._rows)


def _by_model(model: "BodyModel | list[BodyModel]", idx: np.ndarray) -> list[tuple["BodyModel", list[int]]]:
    """(model, positions q in ``idx``) for each distinct body model of the bodies ``idx``: ``model`` is one model
    for every body or a list with one per body (one forward per model)."""
    if not isinstance(model, (list, tuple)):
        return [(model, list(range(len(idx))))]
    groups: dict[int, tuple[BodyModel, list[int]]] = {}
    for q, k in enumerate(idx):
        groups.setdefault(id(model[k]), (model[k], []))[1].append(q)
    return list(groups.values())


def _pose_selected(model: "BodyModel | list[BodyModel]", bodies: Bodies, idx: np.ndarray,
                   poses: PosePrefetch | None = None) -> dict[str, np.ndarray]:
    """:func:`pose_bodies` (or ``poses.pose``) of the bodies at ``idx`` from their stored (float32) parameters;
    with one model per body, batched per model."""
    sel = lambda i: tuple(_stored(getattr(bodies, n)[i], n) for n in _POSE_PARAMS)  # noqa: E731
    pose = poses.pose if poses is not None else pose_bodies
    if not isinstance(model, (list, tuple)):
        return pose(model, *sel(idx))
    out = {k: np.zeros((len(idx),) + s) for k, s in zip(("vertices", "joints", "pelvis"), _shapes(model[0]))}
    for m, qs in _by_model(model, idx):
        r = pose(m, *sel(idx[qs]))
        for k, v in r.items():
            out[k][qs] = v
    return out


# ---------------------------------------------------------------------------------------------- rejected persons
# Every person of a written image is a labelled person or a marked region (docs/shard-format.md, "Rejected
# persons"). A rejected person that is in the image gets an ignore box from whatever locates it (the union of its
# mesh's box where it can be posed, its confident 2D joints' box and the dataset's own box) and unlabelled pixels
# (instance 255): its rendered silhouette where its mesh is trusted, else the background pixels of its ignore box.
# A person that is in the image but cannot be located makes the image a reject; ``--rejected-persons drop-image``
# rejects every image holding a rejected person instead of marking it.
DEFAULT_REJECTED_PERSONS = "ignore"  # of pmmd.shards.ledger.REJECTED_PERSONS


def add_label_arguments(p: argparse.ArgumentParser) -> None:
    """``--rejected-persons``: what a converter does with an image holding a person it cannot label."""
    p.add_argument("--rejected-persons", choices=REJECTED_PERSONS, default=DEFAULT_REJECTED_PERSONS,
                   help="a person that is in an image but cannot be labelled exactly: 'ignore' writes the image with "
                        "the person as an ignore region and unlabelled pixels, 'drop-image' rejects the image "
                        "(default %(default)s; recorded in the manifest)")


def label_options(policy: str) -> dict[str, Any]:
    """The manifest's record of the rejected-persons rule (``ShardSpec.options``; ``pmmd-inspect --verify`` reads
    ``rejected_persons``)."""
    if policy not in REJECTED_PERSONS:
        raise ValueError(f"--rejected-persons must be one of {', '.join(REJECTED_PERSONS)}, got {policy!r}")
    return dict(rejected_persons=policy, rejected_persons_rule=(
        "a rejected person in a written image is an ignore box (union of its mesh box, confident 2D joints' box "
        "and dataset box) with unlabelled pixels (its silhouette where its mesh is trusted, else its box's "
        "background); an unlocatable one rejects the image" if policy == "ignore" else
        "an image holding a rejected person that is in the image is rejected ('rejected_person')"))


def union_box(*boxes: np.ndarray | None) -> np.ndarray | None:
    """float32 xyxy box around every finite box of ``boxes`` ((4,) each, None / NaN rows left out), or None."""
    ok = [np.asarray(b, np.float64) for b in boxes if b is not None and np.isfinite(b).all()]
    if not ok:
        return None
    b = np.stack(ok)
    return np.concatenate([b[:, :2].min(0), b[:, 2:].max(0)]).astype(np.float32)


def overlaps_image(box: np.ndarray, image_size: tuple[int, int]) -> bool:
    """The box xyxy covers part of the image rectangle [0, W] x [0, H] with positive area."""
    h, w = image_size
    return bool(min(box[2], w) > max(box[0], 0) and min(box[3], h) > max(box[1], 0))


def marked_reject(source: str, person_id: int, reason: tuple[str, str], box: np.ndarray | None,
                  image_size: tuple[int, int], seen_outside: bool = False) -> Reject:
    """The Reject of a person, with its mark: 'ignore_box' with ``box`` (the region :func:`apply_marks` adds to the
    image's ``ignore_boxes``) where ``box`` covers part of the image; 'not_in_image' where it misses the closed image
    rectangle, or where there is no box and ``seen_outside`` (its body was posed and no pixel of the image sees it);
    else 'unlocated' (no box, or a box of no area in the image, e.g. one 2D joint: nothing to mark it by)."""
    code, message = reason
    b = None if box is None or not np.isfinite(box).all() else np.asarray(box, np.float32)
    h, w = image_size
    if b is None:
        mark = "not_in_image" if seen_outside else "unlocated"
    elif overlaps_image(b, image_size):
        mark = "ignore_box"
    elif b[0] <= w and b[2] >= 0 and b[1] <= h and b[3] >= 0 and (b[2] <= b[0] or b[3] <= b[1]):
        mark = "unlocated"  # a point or a line in the image: a person is there, but the box covers no pixel
    else:
        mark = "not_in_image"
    return Reject(source, code, message, person_id=int(person_id), mark=mark,
                  box=None if b is None else tuple(float(v) for v in b))


def mark_unlabelled(instance: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Background pixels whose centres lie in any of ``boxes`` (xyxy) set to INSTANCE_UNLABELLED."""
    h, w = instance.shape
    out = instance.copy()
    for x0, y0, x1, y1 in np.asarray(boxes, float).reshape(-1, 4):
        c0, c1 = max(0, int(np.ceil(x0 - 0.5))), min(w, int(np.ceil(x1 - 0.5)))
        r0, r1 = max(0, int(np.ceil(y0 - 0.5))), min(h, int(np.ceil(y1 - 0.5)))
        if c1 > c0 and r1 > r0:
            win = out[r0:r1, c0:c1]
            win[win == 0] = INSTANCE_UNLABELLED
    return out


def apply_marks(record: dict[str, Any], rejects: list[Reject], fill: list[bool]) -> None:
    """Add the ignore box of every 'ignore_box' reject of ``rejects`` to ``record['ignore_boxes']`` and, where
    ``fill`` says so (no trusted silhouette of the person was rendered), set its box's background pixels to
    INSTANCE_UNLABELLED."""
    marked = [(r, f) for r, f in zip(rejects, fill) if r.mark == "ignore_box"]
    if not marked:
        return
    boxes = np.array([r.box for r, _ in marked], np.float32).reshape(-1, 4)
    record["ignore_boxes"] = np.concatenate([ignore_boxes(record), boxes])
    filled = boxes[[f for _, f in marked]]
    if len(filled):
        record["instance"] = mark_unlabelled(record["instance"], filled)


def finish_image(record: dict[str, Any], rejects: list[Reject], policy: str = DEFAULT_REJECTED_PERSONS
                 ) -> list[dict[str, Any] | Reject]:
    """What a converter yields for one image: ``[record, *rejects]``, or, where a rejected person of it is in the
    image but 'unlocated', or is marked and ``policy`` is 'drop-image', the image's Reject ('unlocated_person' /
    'rejected_person', counting the record's persons) and the person rejects (their ignore marks turned into
    'image_rejected')."""
    inside = [r for r in rejects if r.mark in ("ignore_box", "unlocated")]
    lost = [r for r in inside if r.mark == "unlocated"]
    if not lost and not (policy == "drop-image" and inside):
        return [record, *rejects]
    first = (lost or inside)[0]
    code, why = (("unlocated_person", "is in the image but has no 2D joints, box or posable body to mark it by")
                 if lost else ("rejected_person", "is in the image and --rejected-persons is drop-image"))
    image_reject = Reject(record["source"], code, f"person {first.person_id} ({first.reason}) {why}",
                          num_persons=num_persons(record))
    return [image_reject, *(replace(r, mark="image_rejected", box=None) if r.mark == "ignore_box" else r
                            for r in rejects)]


def build_record(image: np.ndarray, K: np.ndarray, bodies: Bodies, model: "BodyModel | list[BodyModel]", *,
                 dataset: str, split: str, source: str, min_joints_in_image: int = 0, count_joints: int = 25,
                 check: Check | None = None, check_joints3d: bool = False, renderer: str | None = None,
                 poses: PosePrefetch | None = None) -> tuple[dict[str, Any], list[Reject]]:
    """The record of one image (written persons only, every rejected one in the image marked: ignore box and
    unlabelled pixels) and a marked Reject for every other person; see the module doc and :func:`finish_image`.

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
    params = np.concatenate([_stored(getattr(bodies, n), n) for n in ("betas", "global_orient", "body_pose", "transl")],
                            1)
    for k in range(p):
        if reason[k] is None and not np.isfinite(params[k]).all():
            reason[k] = ("nan_params", "SMPL parameters hold NaN or inf")
    idx = np.array([k for k in range(p) if reason[k] is None], dtype=np.int64)
    if poses is None and len(idx):  # this image's bodies and their mirrored twins (flipped_boxes): one call a model
        poses = PosePrefetch()
        for m, qs in _by_model(model, idx):
            poses.add(m, *(getattr(bodies, n)[idx[qs]] for n in _POSE_PARAMS), mirrored=True)
    posed = _pose_selected(model, bodies, idx, poses)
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
            posed_ok.joints, _stored(bodies.joints3d[posed_ok.index], "joints3d"))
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


def mirrored_bodies(persons: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`pmmd.body.mirror.mirror_bodies` of stored persons (global_orient, body_pose, transl, pelvis)."""
    return mirror_bodies(persons["global_orient"], persons["body_pose"], persons["transl"], persons["pelvis"])


def flipped_boxes(model: "BodyModel | list[BodyModel]", idx: np.ndarray, persons: dict[str, np.ndarray],
                  K: np.ndarray, width: int, poses: PosePrefetch | None = None) -> np.ndarray:
    """(Q, 4) ``bbox_body_flipped`` of the written persons ``persons`` (bodies ``idx``): the whole-body boxes
    :class:`pmmd.augment.HorizontalFlip` gives the mirrored bodies in the flipped image, so that a loader flips the
    stored view without posing (the same mirroring, forward and box as the loader's)."""
    from pmmd.geometry import flip_K, whole_body_box

    go, bp, tr, _ = mirrored_bodies(persons)
    pose = poses.pose if poses is not None else pose_bodies
    out = np.full((len(idx), 4), np.nan, np.float32)
    Kf = flip_K(K, width)
    for m, qs in _by_model(model, idx):
        if qs:
            v = pose(m, persons["betas"][qs], go[qs], bp[qs], tr[qs])["vertices"]
            out[qs] = whole_body_box(v, Kf)
    return out


def print_summary(manifest: dict[str, Any], out_dir: str | os.PathLike, label: str, selfcheck_line: str | None,
                  what: str = "persons") -> int:
    """The closing lines of a converter CLI: totals, rejects, the self-check, a stand-in warning, the manifest;
    returns the run's exit status: 1 (and a line on stderr) when every image was rejected, so that a conversion
    that wrote nothing never exits 0."""
    import json

    t = manifest["totals"]
    print(f"{label}: {t['images_written']} of {t['images_seen']} images, {t['persons_written']} of "
          f"{t['persons_seen']} {what} written; rejects {json.dumps(t['rejects_by_reason'])}")
    if selfcheck_line:
        print(f"self-check: {selfcheck_line}")
    if (manifest.get("body_model") or {}).get("standin"):
        print("NOTE: made with pmmd's stand-in body model (NOT SMPL): for trying pmmd out, not for training.")
    print(f"manifest: {Path(out_dir) / 'manifest.json'}")
    if t["images_written"] == 0:
        print(f"{label}: nothing written: every image was rejected (reasons in {Path(out_dir) / LEDGER})",
              file=sys.stderr)
        return 1
    return 0



# ------------------------------------------------------------------------------------------ joints-only persons
# Whole-body box from 2D joints: the tight box of the confident joints grown by this share of its width (height)
# on the left and right (top and bottom), i.e. 1.2x the tight box, SPIN's crop scale. Joints sit inside the body
# (ankles above the soles, wrists before the finger tips, head top on the skin), so the tight joint box is smaller
# than the mesh box. Measured on the stand-in H36M sample (24 frames): with 0.1 the joint box has 0.96x the mesh
# box's area on average (0.74-1.09), IoU 0.88 (datasets/h36m.md, "Boxes without a mesh").
JOINTS_BOX_MARGIN = 0.1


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
    ignore box of its joints (an 'unlocated' one without confident joints: :func:`finish_image` rejects the
    image)."""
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
