"""Body models the model needs, kept out of its state dict: the neutral adult for predictions (10 betas) and the
record's gendered models (kid template, 11 betas) for GT vertices and joints on the fly, all from the process's
registry (:mod:`pmmd.body.registry`)."""

from __future__ import annotations

import os
from typing import Any

import torch

from pmmd.body.registry import body_model, gendered_model
from pmmd.record import GENDERS, GT_KEY

from .rotation import axis_angle_to_matrix


class ModelBodies:
    """``spec``: the config's ``body_model`` (``{standin: true}`` or ``{smpl_dir: DIR}``); ``smpl_dir``: the SMPL
    folder given where the model is used (the commands pass ``--smpl-dir``, else ``PMMD_SMPL_DIR``), taken when
    DIR is not given or not an existing folder here (a training machine's folder may not exist where the
    checkpoint is used); None there leaves the folder to :func:`pmmd.body.files.resolve_smpl_dir`. GT bodies come
    from the same gendered models as :class:`pmmd.augment.BodyModels`'."""

    def __init__(self, spec: dict[str, Any] | None = None, smpl_dir: str | os.PathLike | None = None) -> None:
        self.spec = dict(spec or {})
        self.standin = bool(self.spec.get("standin", False))
        d = self.spec.get("smpl_dir")
        self.smpl_dir = d if d and os.path.isdir(d) else smpl_dir

    def neutral(self, device: torch.device):
        """The neutral adult model (10 betas) for the torch forward on ``device``."""
        return body_model(self.smpl_dir, "neutral", standin=self.standin).on(device)

    def gendered(self, gender: str):
        """The records' model of ``gender`` (kid template where there is one, 11 betas), on the CPU."""
        return gendered_model(self.smpl_dir, gender, standin=self.standin)

    def faces(self):
        return self.neutral(torch.device("cpu")).faces

    def predicted(self, rotmat: torch.Tensor, betas: torch.Tensor) -> dict[str, torch.Tensor]:
        """Neutral body at zero transl from rotation matrices (K, 24, 3, 3): vertices, joints (45), pelvis J0."""
        m = self.neutral(rotmat.device)
        with torch.autocast(rotmat.device.type, enabled=False):  # skinning stays float32 under AMP
            rotmat, betas = rotmat.float(), betas.float()
            out = m.smpl(betas=betas, global_orient=rotmat[:, :1], body_pose=rotmat[:, 1:], pose2rot=False,
                         transl=torch.zeros(len(betas), 3, dtype=betas.dtype, device=betas.device))
        return {"vertices": out.vertices, "joints": out.joints}

    @torch.no_grad()
    @torch.autocast("cuda", enabled=False)
    @torch.autocast("cpu", enabled=False)
    def ground_truth(self, t: dict[str, Any], device: torch.device) -> dict[str, torch.Tensor]:
        """Every person of a target: GT rotation matrices (P, 24, 3, 3), pelvis-centred vertices (P, V, 3) and
        pelvis-centred joints (P, 45, 3) from its gendered model (NaN rows for persons without SMPL). A target
        whose bodies were already posed in this step (``maps: deferred``, :mod:`pmmd.augment.deferred`) holds them
        under :data:`pmmd.record.GT_KEY`: that forward is reused, not repeated."""
        cached = t.get(GT_KEY)
        if cached is not None and cached["vertices"].device == torch.device(device):
            return cached
        has = t["has_smpl"].bool()
        v0, j0 = self.pose(t["betas"], t["global_orient"], t["body_pose"], t["gender"], has, device)
        return self.centred(t["global_orient"], t["body_pose"], v0, j0, has)

    @torch.no_grad()
    @torch.autocast("cuda", enabled=False)
    @torch.autocast("cpu", enabled=False)
    def pose(self, betas, global_orient, body_pose, gender, rows: torch.Tensor, device: torch.device
             ) -> tuple[torch.Tensor, torch.Tensor]:
        """Vertices (N, V, 3) and joints (N, 45, 3) at zero transl of the bodies ``rows`` (bool (N,); NaN
        elsewhere), one forward per gender in body order (as :meth:`pmmd.augment.BodyModels.forward` batches;
        on the CPU with its forward, :meth:`pmmd.body.BodyModel.pose`)."""
        go, bp = global_orient.float().to(device), body_pose.float().to(device)
        n = len(go)
        verts = torch.full((n, 6890, 3), float("nan"), device=device)
        joints = torch.full((n, 45, 3), float("nan"), device=device)
        gender, rows = gender.long().cpu(), rows.bool().cpu()
        for g in torch.unique(gender[rows]).tolist():
            sel = torch.nonzero(rows & (gender == g)).flatten().to(device)
            m = self.gendered(GENDERS[int(g)])
            if device.type == "cpu":  # the loaders' CPU forward (pmmd.body.lbs): maps: deferred then draws the
                out = m.pose(betas.float().cpu()[sel], go[sel], bp[sel], pelvis=False)  # loader's vertices exactly
                verts[sel], joints[sel] = torch.from_numpy(out["vertices"]), torch.from_numpy(out["joints"])
                continue
            out = m.on(device)(betas.float().to(device)[sel], go[sel], bp[sel])
            verts[sel], joints[sel] = out["vertices"], out["joints"]
        return verts, joints

    @staticmethod
    def centred(global_orient, body_pose, verts: torch.Tensor, joints: torch.Tensor, has: torch.Tensor
                ) -> dict[str, torch.Tensor]:
        """:meth:`ground_truth`'s dict from posed bodies (rows without ``has`` NaN)."""
        dev = verts.device
        go, bp = global_orient.float().to(dev), body_pose.float().to(dev)
        p = len(go)
        rot = axis_angle_to_matrix(torch.cat([go[:, None], bp.reshape(p, 23, 3)], 1))
        pel = joints[:, :1]
        keep = has.bool().to(dev)[:, None, None]
        nan = torch.tensor(float("nan"), device=dev)
        return {"rotmat": rot, "vertices": torch.where(keep, verts - pel, nan),
                "joints": torch.where(keep, joints - pel, nan)}
