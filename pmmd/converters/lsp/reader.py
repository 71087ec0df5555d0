"""LSP (``images/im%04d.jpg`` + ``joints.mat`` ``joints`` (3, 14, 2000)) and HR-LSPET (``im%05d.png`` +
``joints.mat`` ``joints`` (14, 3, 10000)): one person per image, 14 joints, MATLAB 1-based pixel coordinates
(datasets/lsp.md).

Indexing as SPIN reads them: LSP ``joints[:2, :, i].T``, HR-LSPET ``joints[:, :2, i]`` [nkolot/SPIN:
datasets/preprocess/lsp_dataset_original.py, hr_lspet.py]. pmmd pixel = MATLAB x - 1 + 0.5.

The third row / column is a flag of opposite polarity in the two releases, as HMR's converter reads them
[akanazawa/hmr: src/datasets/lsp_to_tfrecords.py: ``visible = label[2]`` for LSP-extended,
``np.logical_not(label[2])`` for LSP]: in LSP 1 marks an *occluded* joint whose position was still annotated (a
keypoint, confidence 1, as COCO's v = 1); in HR-LSPET 0 marks a joint that is *missing* (not annotated: its
coordinates are placeholders at x <= 0 or y <= 0), which is no keypoint (confidence 0, x = y = 0).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmmd.converters.pseudo_gt import Fits, PseudoGtFormatError, load_eft

NUM_JOINTS = 14
MATLAB_TO_PMMD = -0.5
# smplx SMPL joints for LSP's 14: r/l ankle 8 / 7, knee 5 / 4, hip 2 / 1, wrist 21 / 20, elbow 19 / 18, shoulder
# 17 / 16; neck and head top have no model joint placed like the annotation (not compared).
SMPL45_TO_LSP14 = np.array([8, 5, 2, 1, 4, 7, 21, 19, 17, 16, 18, 20, -1, -1])


@dataclass(frozen=True)
class Layout:
    name: str
    image: str  # file name pattern of image i (1-based number)
    folder: str  # image folder relative to the root
    axes: str  # 'xyz_joint_image' (LSP: 3, 14, N) or 'joint_xyz_image' (HR-LSPET: 14, 3, N)
    flag: str  # the third row / column: 'occluded' (LSP: 1 = occluded, annotated) or 'present' (HR-LSPET: 0 = missing)
    splits: tuple  # (split, first, end): 0-based image range of each split (end None: to the last image)


LSP = Layout("lsp", "im{:04d}.jpg", "images", "xyz_joint_image", "occluded", (("train", 0, 1000), ("test", 1000, 2000)))
LSPET = Layout("lspet", "im{:05d}.png", "", "joint_xyz_image", "present", (("train", 0, None),))


def image_path(layout: Layout, i: int) -> str:
    """Image of 0-based index i, relative to the root."""
    name = layout.image.format(i + 1)
    return f"{layout.folder}/{name}" if layout.folder else name


def load_joints(path: str | os.PathLike, layout: Layout) -> np.ndarray:
    """(N, 14, 3) MATLAB x, y, visibility of every image, from ``joints.mat``."""
    import scipy.io

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{layout.name.upper()} joints file not found: {p}")
    with open(p, "rb") as f:
        head = f.read(128)
    if not head:
        raise PseudoGtFormatError(f"{p}: empty file (0 bytes), not {layout.name.upper()}'s joints.mat")
    if head.startswith(b"MATLAB 7.3"):
        raise PseudoGtFormatError(f"{p}: a MAT v7.3 (HDF5) file; {layout.name.upper()}'s joints.mat is MAT v5 "
                                  "(use the file of the release as it is)")
    try:
        m = scipy.io.loadmat(p)
    except (ValueError, OSError, TypeError, NotImplementedError, scipy.io.matlab.MatReadError) as e:
        raise PseudoGtFormatError(f"{p}: not a readable MATLAB file ({str(e)[:120]})") from None
    j = np.asarray(m.get("joints")) if "joints" in m else None
    if j is None or j.ndim != 3:
        raise PseudoGtFormatError(f"{p}: no 3-D variable 'joints' (has {sorted(k for k in m if not k.startswith('_'))})")
    want = (3, NUM_JOINTS) if layout.axes == "xyz_joint_image" else (NUM_JOINTS, 3)
    if j.shape[:2] != want:
        raise PseudoGtFormatError(f"{p}: 'joints' has shape {j.shape}, {layout.name.upper()} stores "
                                  f"{want + ('N',)}")
    j = j.astype(np.float64)
    return j.transpose(2, 1, 0) if layout.axes == "xyz_joint_image" else j.transpose(2, 0, 1)


def joints2d(mat: np.ndarray, layout: Layout) -> np.ndarray:
    """(14, 3) pmmd pixels and confidence from one image's (14, 3) MATLAB joints: confidence 1 for every annotated
    joint (LSP: all, occluded ones too; HR-LSPET: flag 1), 0 and x = y = 0 for HR-LSPET's missing joints (flag 0)
    and non-finite entries."""
    out = np.zeros((NUM_JOINTS, 3))
    ok = np.isfinite(mat[:, :2]).all(1)
    if layout.flag == "present":
        ok &= mat[:, 2] != 0
    out[ok, :2] = mat[ok, :2] + MATLAB_TO_PMMD
    out[ok, 2] = 1.0
    return out


def split_range(layout: Layout, split: str, n: int) -> range:
    first, end = next((a, b) for name, a, b in layout.splits if name == split)
    return range(first, min(n, end if end is not None else n))


def load_fits(eft: tuple[str, ...]) -> dict[str, list[Fits]]:
    """EFT fits (e.g. LSPet_train_ver10.json) keyed by image basename."""
    return {"cliff": [], "eft": [load_eft(p, lambda name: Path(str(name)).name) for p in eft]}
