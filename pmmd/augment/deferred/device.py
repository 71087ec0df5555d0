"""The step's half of ``maps: deferred`` (:mod:`pmmd.augment.deferred`): depth, instance, masks and the
visible-pixel fields of a batch's deferred samples drawn on the training device.

Ids are the loader's: kept person j -> j + 1, every other body -> 255; stored unlabelled pixels (warped) replace
a pixel where it is empty or they are nearer (:func:`pmmd.augment.core._render_maps`' rule).
"""

from __future__ import annotations

import contextlib
import os
from typing import Any, Callable, Sequence

import torch

from pmmd.body.registry import by_gender, gendered_model
from pmmd.record import GT_KEY, INSTANCE_UNLABELLED
from pmmd.render.torch_zbuffer import mask_boxes, render_batch
from pmmd.threads import torch_threads

from ..truncation import boxes_and_truncation
from .loader import KEYS, OTHER_FIELDS

#: ``ground_truth(global_orient, body_pose, vertices, joints, has_smpl)`` of :class:`DeferredMaps`: the GT bodies'
#: dict from the persons' posed rows (vertices (P, V, 3), joints (P, 45, 3) at zero transl), stored under GT_KEY
GroundTruth = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], dict[str, Any]]


def deferred(targets: Sequence[dict[str, Any]]) -> list[int]:
    """Indices of the targets whose maps are still to be drawn."""
    return [i for i, t in enumerate(targets) if "deferred_order" in t]


@torch.no_grad()
@torch.autocast("cuda", enabled=False)
@torch.autocast("cpu", enabled=False)
def pose(smpl_dir: str | os.PathLike | None, standin: bool, betas: torch.Tensor, global_orient: torch.Tensor,
         body_pose: torch.Tensor, gender: torch.Tensor, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Vertices (N, V, 3) and joints (N, 45, 3), float32, at zero transl of N bodies on ``device``, one forward
    per gender in body order with the records' gendered models (:func:`pmmd.body.gendered_model`). On the CPU
    with the loaders' forward (:meth:`pmmd.body.BodyModel.pose`), so that the vertices are the loader's exactly;
    elsewhere with the torch forward on ``device`` (:meth:`pmmd.body.BodyModel.on`)."""
    go, bp = global_orient.float().to(device), body_pose.float().to(device)
    n = len(go)
    verts = torch.empty((n, 6890, 3), dtype=torch.float32, device=device)
    joints = torch.empty((n, 45, 3), dtype=torch.float32, device=device)
    for name, rows in by_gender(gender.long().cpu().numpy()):
        sel = torch.from_numpy(rows).to(device)
        m = gendered_model(smpl_dir, name, standin=standin)
        if device.type == "cpu":
            out = m.pose(betas.float().cpu()[sel], go[sel], bp[sel], pelvis=False)
            verts[sel], joints[sel] = torch.from_numpy(out["vertices"]), torch.from_numpy(out["joints"])
            continue
        out = m.on(device)(betas.float().to(device)[sel], go[sel], bp[sel])
        verts[sel], joints[sel] = out["vertices"], out["joints"]
    return verts, joints


def _bodies_in_order(t: dict[str, Any]) -> dict[str, torch.Tensor]:
    """Parameters of every body of the image in the loader's order (kept persons and other bodies interleaved)."""
    order = t["deferred_order"].long()
    n = len(order)
    out = {}
    for k in OTHER_FIELDS:
        mine, other = t[k], t[f"other_{k}"]
        full = mine.new_zeros((n,) + tuple(mine.shape[1:]))
        person = order >= 0
        full[person] = mine[order[person]]
        full[~person] = other[-order[~person] - 1].to(mine.dtype)
        out[k] = full
    return out


class DeferredMaps:
    """Draws the deferred samples' maps of a batch in place (``targets`` already on ``device``) with the body
    models of ``smpl_dir`` (None: ``PMMD_SMPL_DIR``) or pmmd's stand-in (``standin``), those the loader posed with.
    ``ground_truth`` (:data:`GroundTruth`, optional): makes the persons' GT bodies from their posed rows, stored
    under :data:`pmmd.record.GT_KEY` for the losses to reuse; ``chunk``: :func:`render_batch`'s."""

    def __init__(self, smpl_dir: str | os.PathLike | None, standin: bool, ground_truth: GroundTruth | None = None,
                 chunk: int = 1 << 22) -> None:
        self.smpl_dir, self.standin = smpl_dir, bool(standin)
        self.ground_truth = ground_truth
        self.chunk = int(chunk)
        self._faces: dict[torch.device, torch.Tensor] = {}

    def _neutral_faces(self):
        return gendered_model(self.smpl_dir, "neutral", standin=self.standin).faces

    def faces(self, device: torch.device) -> torch.Tensor:
        f = self._faces.get(device)
        if f is None:
            f = self._faces[device] = torch.as_tensor(self._neutral_faces(), dtype=torch.long, device=device)
        return f

    def __call__(self, images: torch.Tensor, targets: Sequence[dict[str, Any]], device: torch.device | str):
        todo = deferred(targets)
        if not todo:
            return targets
        device = torch.device(device)
        h, w = int(images.shape[-2]), int(images.shape[-1])
        # the loader's thread count on CPU: float32 sums depend on it (pmmd.threads)
        threads = torch_threads() if device.type == "cpu" else contextlib.nullcontext()
        verts, labels = [], []
        with threads:
            for i in todo:
                t = targets[i]
                full = _bodies_in_order(t)
                v0, j0 = pose(self.smpl_dir, self.standin, full["betas"], full["global_orient"], full["body_pose"],
                              full["gender"], device)
                order = t["deferred_order"].to(device).long()
                person = torch.nonzero(order >= 0).flatten()
                if self.ground_truth is not None:
                    t[GT_KEY] = self.ground_truth(t["global_orient"], t["body_pose"], v0[person], j0[person],
                                                  t["has_smpl"])
                draw = t["deferred_draw"].to(device).bool()
                posed = v0 + full["transl"].float().to(device)[:, None]
                self._truncation(t, posed[person], h, w)
                verts.append(posed[draw])
                labels.append(torch.where(order >= 0, order + 1, INSTANCE_UNLABELLED)[draw])
        n = max(len(v) for v in verts)
        V = torch.zeros(len(todo), n, 6890, 3, dtype=torch.float64, device=device)
        valid = torch.zeros(len(todo), n, dtype=torch.bool, device=device)
        lut = torch.zeros(len(todo), n + 1, dtype=torch.uint8, device=device)
        for b, (v, lab) in enumerate(zip(verts, labels)):
            V[b, :len(v)], valid[b, :len(v)], lut[b, 1:len(v) + 1] = v, True, lab.to(torch.uint8)
        K = torch.stack([targets[i]["K"].to(device, torch.float64) for i in todo])
        r = render_batch(V, self.faces(device), K, (h, w), valid=valid, cull_backfaces=True, chunk=self.chunk)
        inst = torch.gather(lut, 1, r["instance"].view(len(todo), -1).long()).view(len(todo), h, w)
        depth = r["depth"]
        for b, i in enumerate(todo):
            self._fill(targets[i], depth[b], inst[b])
        return targets

    def _truncation(self, t: dict[str, Any], verts: torch.Tensor, h: int, w: int) -> None:
        """The truncation the loader left to the step (persons the canvas cuts): the CPU loader's estimate
        (:func:`pmmd.augment.truncation.boxes_and_truncation`, its z-buffer kernel on the CPU) from these
        bodies, bit for bit the loader's on CPU; a few grids of a few partial bodies per image."""
        n = t.get("deferred_truncation")
        if n is None or not bool((n > 0).any()):
            return
        n = n.cpu()
        K = t["K"].detach().cpu().double().numpy()
        trunc = t["truncation"].cpu().clone()
        for size in torch.unique(n[n > 0]).tolist():  # one call per grid size (the loader gives all persons one)
            rows = torch.nonzero(n == size).flatten()
            v = verts[rows.to(verts.device)].detach().to("cpu", torch.float64).numpy()
            _, tr = boxes_and_truncation(v, self._neutral_faces(), K, (h, w), int(size),
                                         renderer="zbuffer")
            trunc[rows] = torch.from_numpy(tr)
        t["truncation"] = trunc.to(t["truncation"].device)

    @staticmethod
    def _fill(t: dict[str, Any], depth: torch.Tensor, inst: torch.Tensor) -> None:
        if "stored_unlabelled_mask" in t:  # pmmd.augment.core._render_maps' rule
            wd = t.pop("stored_unlabelled_depth").to(depth.device)
            un = t.pop("stored_unlabelled_mask").to(depth.device) & ((inst == 0) | (wd < depth))
            depth = torch.where(un, wd, depth)
            inst = torch.where(un, torch.tensor(INSTANCE_UNLABELLED, dtype=torch.uint8, device=inst.device), inst)
        p = len(t["boxes"])
        ids = torch.arange(1, p + 1, dtype=torch.uint8, device=inst.device)
        masks = inst[None] == ids[:, None, None]
        t["depth"], t["instance"], t["masks"] = depth, inst, masks
        t["visible_pixels"] = masks.sum((1, 2)).to(torch.int32)
        t["boxes_visible"] = mask_boxes(masks)
        for k in KEYS:
            t.pop(k, None)

