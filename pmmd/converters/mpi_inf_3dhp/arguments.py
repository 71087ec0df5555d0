"""``pmmd-prepare mpi-inf-3dhp`` options: the command line of :mod:`pmmd.converters.mpi_inf_3dhp.command` and
its defaults."""

from __future__ import annotations

import argparse

from pmmd.converters.arguments import JOINTS_BOX_MARGIN, add_output_arguments
from pmmd.converters.mpi_inf_3dhp import reader

HELP = "MPI-INF-3DHP (S*/Seq* annot.mat + AVI videos, test set MAT v7.3) -> shards, 3D joints (+ SMPL from SPIN fits)"
SPLITS = ("train", "test")
DEFAULT_FRAME_STEP = {"train": 10, "test": 1}
DEFAULT_FRAMES_PER_UNIT = 500
DEFAULT_MAX_FIT_ERROR = 0.10  # metres, mean over the mapped joints after the transl solve


def _cameras(text: str) -> tuple[int, ...]:
    try:
        cams = tuple(sorted({int(v) for v in str(text).split(",") if v.strip()}))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--cameras takes camera numbers like 0,1,2, got {text!r}") from None
    if not cams or any(c < 0 or c >= reader.NUM_CAMERAS for c in cams):
        raise argparse.ArgumentTypeError(f"--cameras must name cameras 0..{reader.NUM_CAMERAS - 1}, got {text!r}")
    return cams


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", help="MPI-INF-3DHP folder holding S1..S8 (train) and mpi_inf_3dhp_test_set (test)")
    p.add_argument("--split", choices=SPLITS, help="train (S*/Seq* videos) or test (TS1..TS6)")
    p.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    p.add_argument("--smpl-fits", help="SPIN's fits NPZ (pose, shape, has_smpl; imgname in it or in "
                                       "--smpl-fits-names); without it: joints only (has_smpl 0)")
    p.add_argument("--smpl-fits-names", help="SPIN's mpi_inf_3dhp_train.npz, whose imgname rows name the rows of a "
                                             "fits NPZ without imgname (static_fits/mpi-inf-3dhp_mview_fits.npz)")
    p.add_argument("--smpl-dir", help="SMPL folder with the neutral model (for --smpl-fits; default $PMMD_SMPL_DIR)")
    p.add_argument("--cameras", type=_cameras, default=reader.TRAIN_CAMERAS, metavar="C,C,...",
                   help="training cameras (default 0,1,2,4,5,6,7,8; 11-13 look down from the ceiling)")
    p.add_argument("--frame-step", type=int, default=None,
                   help="keep frames k with k %% step == 0 (default 10 for train, 1 for test)")
    p.add_argument("--select", choices=("auto", "step", "fits"), default="auto",
                   help="train frames: every --frame-step-th, or exactly those the fits name (auto: fits when "
                        "--smpl-fits is given)")
    p.add_argument("--outside-joints", choices=("auto", "skip", "keep"), default="auto",
                   help="frames with a joint outside the image: skip (reject 'joints_outside_image') or keep "
                        "(auto: skip for train as the field does, keep for test, whose valid frames are evaluated)")
    p.add_argument("--max-fit-error", type=float, default=DEFAULT_MAX_FIT_ERROR,
                   help="reject a SPIN fit whose joints are further than this (m, mean) from annot3 after the "
                        "transl solve (default %(default)s)")
    p.add_argument("--test-joints3d", choices=("univ_annot3", "annot3"), default="univ_annot3",
                   help="test joints3d: univ_annot3 (default; what the official evaluation uses) or annot3")
    p.add_argument("--test-frames", choices=("valid", "all"), default="valid",
                   help="test frames: valid_frame only (default, the evaluated 2,929) or all")
    p.add_argument("--test-intrinsics", choices=("fitted", "nominal"), default="fitted",
                   help="test K: fitted per sequence to its own annot3 -> annot2 (default) or ROMP's nominal focal "
                        "with the principal point at the image centre")
    p.add_argument("--box-margin", type=float, default=JOINTS_BOX_MARGIN,
                   help="joint box growth per side, share of its size (default %(default)s)")
    p.add_argument("--frames-per-unit", type=int, default=DEFAULT_FRAMES_PER_UNIT,
                   help="test frames per shard / work unit (train: one unit per video; default %(default)s)")
    add_output_arguments(p, "MPI-INF-3DHP", "its train split with its fits")
