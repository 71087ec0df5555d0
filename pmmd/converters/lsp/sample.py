"""Tiny LSP / HR-LSPET-format datasets made with pmmd's stand-in bodies (NOT SMPL).

``write_sample(root, layout)`` writes the images (LSP: ``images/im%04d.jpg``; HR-LSPET: ``im%05d.png``) and
``joints.mat`` with ``joints`` in the release's axis order (LSP (3, 14, N), HR-LSPET (14, 3, N)), MATLAB 1-based
coordinates (float64, as ``scipy.io.savemat`` writes them), and for HR-LSPET an EFT ``LSPet_train_ver10.json`` for
images 1 and 2 (image 3 has no fit: a 2D-only person). EFT released no fits for the original LSP.

The flags follow each release's polarity (pmmd/converters/lsp/reader.py): LSP writes 0 for a visible joint and 1
for an occluded one (image 1's left wrist and right knee); HR-LSPET writes 1 for an annotated joint and 0 for a
missing one, whose coordinates are placeholders at x <= 0 or y <= 0 (image 3's two ankles).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from pmmd.body import standin_body_model
from pmmd.converters import pseudo_gt
from pmmd.converters.coco.sample import _body, pose
from pmmd.converters.lsp import reader
from pmmd.converters.mpii.sample import _eft_row, _mpii_joints
from pmmd.converters.pw3d.sample import _image as shaded_image

MPII_TO_LSP = [0, 1, 2, 3, 4, 5, 10, 11, 12, 13, 14, 15, 8, 9]  # LSP's 14 joints in MPII's 16
LSP_OCCLUDED = {0: (11, 1)}  # image -> LSP joints flagged 1 (occluded, still annotated)
LSPET_MISSING = {2: {0: (0.0, 0.0), 5: (-1.0, 87.0)}}  # image -> HR-LSPET joint -> placeholder (MATLAB x, y), flag 0
SIZES = ((300, 200), (260, 180), (240, 240))  # (H, W): portrait sports photos


def write_sample(root: str | os.PathLike, layout: reader.Layout = reader.LSP, seed: int = 0) -> dict[str, Path | None]:
    """Write the sample under ``root``; returns the paths of root, joints.mat and the EFT JSON (None for LSP)."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    model = standin_body_model("neutral", kid=False)
    joints, eft = [], []
    for i, (h, w) in enumerate(SIZES):
        K = pseudo_gt.intrinsics(w, h, pseudo_gt.cliff_focal(w, h))
        b = _body(rng, 0.05, 4.2)
        v, j = pose(model, b)
        uv = _mpii_joints(j, v, K)[MPII_TO_LSP] + rng.normal(0, 0.7, (14, 2))
        mat = np.column_stack([uv - reader.MATLAB_TO_PMMD, np.zeros(14)])  # 1-based; LSP: flag 0 = visible
        if layout is reader.LSP:
            mat[list(LSP_OCCLUDED.get(i, ())), 2] = 1.0
        else:
            mat[:, 2] = 1.0
            for jj, xy in LSPET_MISSING.get(i, {}).items():
                mat[jj] = (*xy, 0.0)
        joints.append(mat)
        path = root / reader.image_path(layout, i)
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), shaded_image(rng, (h, w), [v], model.faces, K))
        if layout is reader.LSPET and i < 2:
            lo, hi = mat[:, :2].min(0), mat[:, :2].max(0)
            part = np.zeros((16, 2))
            part[MPII_TO_LSP] = mat[:, :2]
            keep = np.zeros(16, bool)
            keep[MPII_TO_LSP] = True
            eft.append(_eft_row(path.name, (lo + hi) / 2, 1.2 * float((hi - lo).max()) / 200, b, K, part, keep))
    arr = np.stack(joints)  # (N, 14, 3)
    arr = arr.transpose(2, 1, 0) if layout.axes == "xyz_joint_image" else arr.transpose(1, 2, 0)
    scipy.io.savemat(root / "joints.mat", {"joints": arr})
    eft_path = None
    if eft:
        eft_path = root / "eft" / "LSPet_train_ver10.json"
        eft_path.parent.mkdir(parents=True, exist_ok=True)
        eft_path.write_text(json.dumps({"ver": 1.0, "data": eft}), encoding="utf-8")
    (root / "README.txt").write_text(f"pmmd's {layout.name.upper()}-format sample: release layout, bodies from pmmd's "
                                     "stand-in body model (NOT SMPL).\n")
    return {"root": root, "joints": root / "joints.mat", "eft": eft_path}
