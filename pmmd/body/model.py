"""Batched SMPL forward on top of ``smplx``, with AGORA's kid template and the rest pelvis J0(betas)."""

from __future__ import annotations

import contextlib
import copy
import io
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse
import smplx
import torch

from . import standin
from .files import (BodyModelError, find_kid_template, find_model_file, model_identity, read_kid_template,
                    read_model_file)


def _to_tensor(x: Any, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x) if not torch.is_tensor(x) else x, dtype=like.dtype, device=like.device)


class BodyModel(torch.nn.Module):
    """SMPL of one gender, optionally with the SMIL kid template as 11th shape direction.

    With a kid template every body takes 11 betas: adults have ``betas[:, 10] = 0`` (which gives exactly
    the adult model), kids use all 11 exactly as smplx's ``age='kid'``. Without one, betas are 10 and
    an 11th value other than 0 is an error.
    """

    def __init__(self, arrays: dict[str, Any], gender: str, identity: dict[str, Any],
                 kid_template_path: str | os.PathLike | None = None) -> None:
        super().__init__()
        struct = {k: (v.toarray() if scipy.sparse.issparse(v) else v) for k, v in arrays.items()}
        kw: dict[str, Any] = {}
        if kid_template_path is not None:  # checked and read by pmmd; smplx gets it as an in-memory .npy
            kid = read_kid_template(kid_template_path, np.asarray(struct["v_template"]).shape[0])
            buf = io.BytesIO()
            np.save(buf, kid)
            buf.seek(0)
            kw = {"age": "kid", "kid_template_path": buf}
        with warnings.catch_warnings(), open(os.devnull, "w") as devnull:
            warnings.simplefilter("ignore")
            with contextlib.redirect_stdout(devnull):  # smplx prints a warning on every SMPL load
                self.smpl = smplx.SMPL(model_path="", data_struct=smplx.utils.Struct(**struct), gender=gender,
                                       num_betas=10, **kw)
        self.gender = gender
        self.identity = dict(identity, gender=gender, kid_template=Path(kid_template_path).name
                             if kid_template_path else None)
        self.has_kid = kid_template_path is not None
        self._tables = None  # pmmd.body.lbs.PoseTables, built on the first CPU pose
        self._devices: dict[torch.device, BodyModel] = {}  # copies for the torch forward on other devices (on())
        self.faces = np.asarray(self.smpl.faces, dtype=np.int64)
        # J0(betas) = a + B @ betas, exactly the pelvis smplx regresses from the shaped rest body
        jreg0 = self.smpl.J_regressor[0]
        self.register_buffer("_j0_template", jreg0 @ self.smpl.v_template)
        self.register_buffer("_j0_dirs", torch.einsum("v,vkb->kb", jreg0, self.smpl.shapedirs))

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()  # copies and pickles rebuild the CPU tables (an MKL-packed matrix is opaque)
        state["_tables"] = None
        state["_devices"] = {}
        return state

    def on(self, device: torch.device | str) -> BodyModel:
        """This model for the torch forward on ``device``: the model itself on the CPU (where it stays, for
        :meth:`pose`), else a copy of it on that device, made on the first call and kept on this object."""
        device = torch.device(device)
        if device.type == "cuda" and device.index is None:
            device = torch.device("cuda", torch.cuda.current_device())
        if device == self._j0_template.device:
            return self
        m = self._devices.get(device)
        if m is None:
            m = self._devices[device] = copy.deepcopy(self).to(device)
        return m

    def forget_devices(self) -> None:
        """Drop the copies :meth:`on` made (a forked child cannot use its parent's CUDA tensors)."""
        self._devices.clear()

    @property
    def num_betas(self) -> int:
        return 11 if self.has_kid else 10

    def _betas(self, betas: Any) -> torch.Tensor:
        b = _to_tensor(betas, self._j0_template)
        if b.ndim == 1:
            b = b[None]
        if b.shape[1] == self.num_betas:
            return b
        if b.shape[1] == 10 and self.has_kid:
            return torch.cat([b, b.new_zeros(b.shape[0], 1)], 1)
        if b.shape[1] == 11 and not self.has_kid:
            if torch.any(b[:, 10] != 0):
                raise BodyModelError("kid bodies (betas[10] != 0) need the kid template (smpl_kid_template.npy)")
            return b[:, :10]
        raise ValueError(f"betas must have 10 or 11 entries, got {b.shape[1]}")

    def rest_pelvis(self, betas: Any) -> torch.Tensor:
        """J0(betas): pelvis of the shaped body at zero pose and zero transl, (B, 3)."""
        b = self._betas(betas)
        return self._j0_template + b @ self._j0_dirs.T

    def forward(self, betas: Any, global_orient: Any, body_pose: Any, transl: Any = None) -> dict[str, torch.Tensor]:
        """Vertices (B, 6890, 3), joints (B, 45, 3: 24 SMPL + smplx's 21 landmarks), pelvis (B, 3)."""
        b = self._betas(betas)
        go = _to_tensor(global_orient, b).reshape(-1, 3)
        bp = _to_tensor(body_pose, b).reshape(-1, 69)
        tr = b.new_zeros(go.shape[0], 3) if transl is None else _to_tensor(transl, b).reshape(-1, 3)
        out = self.smpl(betas=b, global_orient=go, body_pose=bp, transl=tr)
        return {"vertices": out.vertices, "joints": out.joints, "pelvis": self.rest_pelvis(b) + tr}

    def pose(self, betas: Any, global_orient: Any, body_pose: Any, transl: Any = None, *, pelvis: bool = True
             ) -> dict[str, np.ndarray]:
        """:meth:`forward` on the CPU without autograd (:mod:`pmmd.body.lbs`, float32 rounding apart the same
        bodies), as numpy: vertices (B, 6890, 3) and joints (B, 45, 3) float32, pelvis (B, 3) float32 (left out
        with ``pelvis=False``). What the loaders, converters and the CPU training step pose with."""
        from . import lbs

        with torch.no_grad():
            b = self._betas(betas).cpu()
            if self._tables is None:
                self._tables = lbs.pose_tables(self.smpl)
            go = np.asarray(global_orient, np.float32).reshape(-1, 3)
            bp = np.asarray(body_pose, np.float32).reshape(-1, 69)
            tr = np.zeros((len(go), 3), np.float32) if transl is None else np.asarray(transl, np.float32).reshape(-1, 3)
            verts, joints = lbs.pose(self._tables, b.numpy(), np.concatenate([go, bp], 1), tr)
            out = {"vertices": verts, "joints": joints}
            if pelvis:
                out["pelvis"] = (self.rest_pelvis(b).cpu() + torch.from_numpy(tr)).numpy()
        return out


def kid_template_path(smpl_dir: str | os.PathLike | None, kid_template: str | os.PathLike | bool | None,
                      model_path: Path) -> Path | None:
    """The kid template file ``kid_template`` names: a path (it must exist), ``True`` (``smpl_kid_template.npy``
    beside the model files in ``smpl_dir``, error if absent), or ``None``/``False`` (none: adult-only).
    ``model_path``: the model file, named in the error where ``True`` finds no template."""
    if kid_template is True:
        kid_path = find_kid_template(smpl_dir)
        if kid_path is None:
            raise BodyModelError(f"kid bodies need smpl_kid_template.npy beside the SMPL files in {model_path.parent}")
        return kid_path
    if kid_template:
        kid_path = Path(kid_template)
        if not kid_path.is_file():
            raise BodyModelError(f"kid template {kid_path} not found")
        return kid_path
    return None


def read_model_bytes(path: Path) -> bytes:
    """The bytes of the model file ``path`` (BodyModelError, naming it, where it cannot be read)."""
    try:
        return path.read_bytes()
    except OSError as e:
        raise BodyModelError(f"cannot read SMPL model file {path}: {type(e).__name__}: {e}") from e


def load_body_model(smpl_dir: str | os.PathLike | None = None, gender: str = "neutral",
                    kid_template: str | os.PathLike | bool | None = None) -> BodyModel:
    """Load SMPL of ``gender`` from ``smpl_dir`` (or ``PMMD_SMPL_DIR``), a new object on every call (the models a
    process shares: :func:`pmmd.body.registry.body_model`).

    ``kid_template``: a path, ``True`` (find ``smpl_kid_template.npy`` beside the model, error if absent),
    or ``None``/``False`` (adult-only, 10 betas).
    """
    path = find_model_file(smpl_dir, gender)
    data = read_model_bytes(path)  # read once: decoded and hashed (model_identity) from memory
    arrays = read_model_file(path, data)
    kid_path = kid_template_path(smpl_dir, kid_template, path)
    return BodyModel(arrays, gender, model_identity(path, arrays, data), kid_path)


def standin_body_model(gender: str = "neutral", kid: bool = True) -> BodyModel:
    """pmmd's stand-in body model (NOT SMPL), for tests and the built-in sample."""
    return load_body_model(standin.standin_dir(), gender, kid_template=kid or None)
