"""Bodies posed with the body model: the process's models (:func:`cached_body_model`), batched posing without
grad at a fixed thread count (:func:`pose_bodies`), poses computed ahead for a unit's frames
(:class:`PosePrefetch`), and the mirrored bodies whose boxes a loader's horizontal flip uses (:func:`flipped_boxes`).

Every body is posed from its parameters as the shard stores them (:func:`as_stored`: float32), so that what is
posed is what is written. Body models come from the process's registry, so converters create them lazily inside
workers and never pickle them into units.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from pmmd.body.mirror import mirror_bodies
from pmmd.converters.timers import Timer
from pmmd.record import PERSON_FIELD
from pmmd.threads import torch_threads

if TYPE_CHECKING:  # torch, smplx and open3d are imported when a conversion runs (fast `pmmd-prepare --help`)
    from pmmd.body import BodyModel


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
    """J0(betas) (B, 3) as float64 numpy, with the forward's fixed thread count
    (:data:`pmmd.threads.FORWARD_THREADS`)."""
    import torch

    with torch.no_grad(), torch_threads():
        return model.rest_pelvis(betas).double().numpy()


def as_stored(x: np.ndarray, name: str) -> np.ndarray:
    """A parameter array as the shard stores it (record dtype), so that what is posed is what is written."""
    with np.errstate(over="ignore"):  # a value beyond float32's range becomes inf (then nan_params)
        return np.asarray(x).astype(PERSON_FIELD[name].dtype)


POSE_PARAMS = ("betas", "global_orient", "body_pose", "transl")  # the parameters a body is posed from, in order


class PosePrefetch:
    """Bodies posed ahead in big batches and handed out by model and exact parameters.

    :meth:`pmmd.body.BodyModel.pose` gives a body the same arrays bit for bit whatever batch it is posed in
    (pmmd.body.lbs, ``BLOCK_ROWS``), and a batch of 1 costs about what 16 bodies cost (benchmarks/bench_body.py;
    docs/performance.md), so a converter that knows the parameters of its next frames (3DPW: a unit's camera-frame
    fits) poses them together with :meth:`add`, then passes this to :func:`pmmd.converters.records.build_record`,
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
        stored = {n: as_stored(a, n) for a, n in zip((betas, global_orient, body_pose, transl), POSE_PARAMS)}
        ok = np.isfinite(np.concatenate([a.reshape(len(a), -1) for a in stored.values()], 1)).all(1)
        params = [a[ok] for a in stored.values()]
        if mirrored:
            persons = dict(zip(POSE_PARAMS, params))
            persons["pelvis"] = as_stored(rest_pelvis(model, persons["betas"]), "pelvis") + persons["transl"]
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


def by_model(model: "BodyModel | list[BodyModel]", idx: np.ndarray) -> list[tuple["BodyModel", list[int]]]:
    """(model, positions q in ``idx``) for each distinct body model of the bodies ``idx``: ``model`` is one model
    for every body or a list with one per body (one forward per model)."""
    if not isinstance(model, (list, tuple)):
        return [(model, list(range(len(idx))))]
    groups: dict[int, tuple[BodyModel, list[int]]] = {}
    for q, k in enumerate(idx):
        groups.setdefault(id(model[k]), (model[k], []))[1].append(q)
    return list(groups.values())


def pose_selected(model: "BodyModel | list[BodyModel]", params: tuple[np.ndarray, ...], idx: np.ndarray,
                  poses: PosePrefetch | None = None) -> dict[str, np.ndarray]:
    """:func:`pose_bodies` (or ``poses.pose``) of the bodies at ``idx`` from their stored (float32) parameters
    ``params`` (the :data:`POSE_PARAMS` of every body, (P, ...) each); with one model per body, batched per model."""
    sel = lambda i: tuple(as_stored(a[i], n) for a, n in zip(params, POSE_PARAMS))  # noqa: E731
    pose = poses.pose if poses is not None else pose_bodies
    if not isinstance(model, (list, tuple)):
        return pose(model, *sel(idx))
    out = {k: np.zeros((len(idx),) + s) for k, s in zip(("vertices", "joints", "pelvis"), _shapes(model[0]))}
    for m, qs in by_model(model, idx):
        r = pose(m, *sel(idx[qs]))
        for k, v in r.items():
            out[k][qs] = v
    return out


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
    for m, qs in by_model(model, idx):
        if qs:
            v = pose(m, persons["betas"][qs], go[qs], bp[qs], tr[qs])["vertices"]
            out[qs] = whole_body_box(v, Kf)
    return out
