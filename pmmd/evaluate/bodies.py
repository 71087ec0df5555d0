"""Body meshes for evaluation: GT with the record's gender (11 betas, kid template), predictions neutral."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

from pmmd.body.model import BodyModel
from pmmd.body.registry import by_gender, gendered_model


class Bodies:
    """The evaluator's body models (:func:`pmmd.body.registry.gendered_model`): pmmd's stand-in (``standin=True``)
    or SMPL from ``smpl_dir``, posed with the torch forward on the CPU."""

    def __init__(self, smpl_dir: str | os.PathLike | None = None, standin: bool = False) -> None:
        self.smpl_dir, self.standin = smpl_dir, standin
        self._genders: dict[str, None] = {}  # the genders used, in the order of first use (identity())

    def model(self, gender: str) -> BodyModel:
        self._genders.setdefault(gender)
        return gendered_model(self.smpl_dir, gender, standin=self.standin)

    def identity(self) -> dict[str, Any]:
        """{gender: :attr:`pmmd.body.BodyModel.identity`} of the models used so far."""
        return {g: self.model(g).identity for g in self._genders}

    @torch.no_grad()
    def forward(self, params: dict[str, np.ndarray], genders: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Vertices (N, 6890, 3), joints (N, 45, 3), pelvis (N, 3), float64, camera frame; ``genders`` indexes
        :data:`pmmd.record.GENDERS` (None: neutral)."""
        n = len(params["betas"])
        g = np.zeros(n, np.int64) if genders is None else np.asarray(genders, np.int64)
        out = {"vertices": np.zeros((n, 6890, 3)), "joints": np.zeros((n, 45, 3)), "pelvis": np.zeros((n, 3))}
        for gender, sel in by_gender(g):
            res = self.model(gender)(
                betas=np.asarray(params["betas"], np.float32)[sel],
                global_orient=np.asarray(params["global_orient"], np.float32)[sel],
                body_pose=np.asarray(params["body_pose"], np.float32)[sel],
                transl=np.asarray(params["transl"], np.float32)[sel])
            for k in out:
                out[k][sel] = res[k].double().numpy()
        return out
