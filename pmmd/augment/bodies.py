"""Body models for the augmentation: which model the shards were made with, loaded lazily per process."""

from __future__ import annotations

import os
from typing import Any

import numpy as np


class BodyModels:
    """The shards' body models of each gender, from the process's registry (:func:`pmmd.body.registry.gendered_model`:
    loaded on first use in each process, never pickled).

    ``body_model``: the shard spec's ``body_model`` dict (``standin`` True selects pmmd's stand-in);
    ``smpl_dir``: where the licensed SMPL files are for real shards (None: ``PMMD_SMPL_DIR``).
    """

    def __init__(self, body_model: dict | None = None, smpl_dir: str | os.PathLike | None = None) -> None:
        self.body_model = dict(body_model or {"standin": True})
        self.smpl_dir = smpl_dir
        self.kid_sha256: str | None = None  # the kid template's sha256 where the converter recorded it

    def __getstate__(self) -> dict:
        return {"body_model": self.body_model, "smpl_dir": self.smpl_dir}

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state)

    @property
    def standin(self) -> bool:
        return bool(self.body_model.get("standin", False))

    def get(self, gender: str):
        """The :class:`pmmd.body.BodyModel` of ``gender``: with the kid template where one is beside the SMPL files
        (the stand-in has one), adults only otherwise."""
        from pmmd.body.registry import gendered_model

        return gendered_model(self.smpl_dir, gender, standin=self.standin)

    def expected_sha256(self) -> dict[str, str]:
        """{gender: sha256} of the model files the shards record (a 3DPW-style ``files`` table, or one file)."""
        files = self.body_model.get("files")
        if files:
            return {g: f["sha256"] for g, f in files.items()}
        return {self.body_model.get("gender", "neutral"): self.body_model["sha256"]}

    def check(self, allow_other_model: bool = False) -> None:
        """For shards made with real SMPL: find its files now (in the main process, not in a DataLoader worker)
        and compare each with the sha256 the shards recorded. A different file is an error, or with
        ``allow_other_model`` a warning. Stand-in shards need nothing."""
        if self.standin:
            return
        from pmmd.body.files import ENV_VAR, HOW_TO_GET, BodyModelError, find_model_file, smpl_dir_or_env
        from pmmd.shards.files import sha256_file

        def other_file(msg: str) -> None:
            if not allow_other_model:
                raise BodyModelError(msg + "; pass allow_other_model=True to use it anyway")
            import warnings

            warnings.warn(msg + "; used anyway (allow_other_model=True)", stacklevel=4)

        if self.smpl_dir is None and not smpl_dir_or_env(None):
            raise BodyModelError(
                f"these shards were made with {self.body_model.get('name', 'SMPL')}: pass smpl_dir= (the folder "
                f"holding the SMPL files) or set {ENV_VAR}. {HOW_TO_GET}")
        for gender, want in self.expected_sha256().items():
            path = find_model_file(self.smpl_dir, gender)
            got = sha256_file(path)
            if got != want:
                other_file(f"{path} (sha256 {got[:16]}...) is not the {gender} model these shards were made with "
                           f"(sha256 {want[:16]}...)")
        want = self.kid_sha256
        if want:  # the converter posed kids with this template (AGORA)
            from pmmd.body import find_kid_template

            kid = find_kid_template(self.smpl_dir)
            if kid is None:
                raise BodyModelError(f"these shards were made with a kid template (sha256 {want[:16]}...), and no "
                                     f"smpl_kid_template.npy is beside the SMPL files in "
                                     f"{smpl_dir_or_env(self.smpl_dir)}: put it there")
            if sha256_file(kid) != want:
                other_file(f"{kid} is not the kid template these shards were made with (sha256 {want[:16]}...)")

    def faces(self) -> np.ndarray:
        return self.get("neutral").faces

    def forward(self, rec: dict[str, Any], which: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Vertices (P', 6890, 3) and joints (P', 45, 3), float64, of the record's persons ``which`` (default all),
        posed on the CPU by :meth:`pmmd.body.BodyModel.pose` (its products under the fixed forward thread count,
        so that a sample is the same in the main process and in a DataLoader worker)."""
        from pmmd.body.registry import by_gender

        idx = np.arange(len(rec["global_orient"])) if which is None else np.asarray(which, int)
        verts = np.empty((len(idx), 6890, 3))  # every row is filled (one forward per gender)
        joints = np.empty((len(idx), 45, 3))
        for gender, sel in by_gender(np.asarray(rec["gender"])[idx]):
            k = idx[sel]
            out = self.get(gender).pose(rec["betas"][k], rec["global_orient"][k], rec["body_pose"][k],
                                        rec["transl"][k], pelvis=False)
            verts[sel] = out["vertices"]
            joints[sel] = out["joints"]
        return {"vertices": verts, "joints": joints}


def body_models_for(dataset, smpl_dir: str | os.PathLike | None = None, allow_other_model: bool = False
                    ) -> BodyModels:
    """The body models named by the first shard of a :class:`pmmd.shards.ShardDataset`, checked now
    (:meth:`BodyModels.check`: real SMPL shards need ``smpl_dir`` or ``PMMD_SMPL_DIR`` and the same files)."""
    spec = dataset.shard_attrs(0).get("spec", {}) if len(dataset.paths) else {}
    bodies = BodyModels(spec.get("body_model") or {"standin": True}, smpl_dir)
    kid = (spec.get("options") or {}).get("kid_template")
    bodies.kid_sha256 = kid.get("sha256") if isinstance(kid, dict) else None
    bodies.check(allow_other_model)
    return bodies
