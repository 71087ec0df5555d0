"""``pmmd-prepare h36m`` options: the command line of :mod:`pmmd.converters.h36m.command` and its defaults."""

from __future__ import annotations

import argparse

from pmmd.converters.arguments import add_output_arguments
from pmmd.converters.h36m import reader

HELP = "Human3.6M (Videos/*.mp4 + D3/D2 CDFs + metadata.xml) -> shards; SMPL from NeuralAnnot / MoSh fits"
FITS = ("neuralannot", "mosh", "none")
DEFAULT_FRAME_STEP = 5
DEFAULT_MAX_JOINTS3D_MM = 100.0
DEFAULT_MAX_REPROJ_PX = 40.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", help="Human3.6M folder holding metadata.xml and S1 ... S11")
    p.add_argument("--split", choices=reader.SPLITS,
                   help="train = S1 S5 S6 S7 S8; val and test = S9 S11 (the field's evaluation subjects)")
    p.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    p.add_argument("--smpl-fits", choices=FITS, default="neuralannot",
                   help="SMPL source: NeuralAnnot JSON (default), MoSh pickles, or none (joints only, has_smpl 0)")
    p.add_argument("--smpl-fits-dir", help="folder with Human36M_subject<k>_SMPL_NeuralAnnot.json + _camera.json "
                                           "(neuralannot) or <S>/<sequence>_cam<i>_aligned.pkl (mosh)")
    p.add_argument("--smpl-dir", help="SMPL folder with the neutral model (default $PMMD_SMPL_DIR)")
    p.add_argument("--frame-step", type=int, default=DEFAULT_FRAME_STEP, help="keep every n-th pose frame "
                                                                              "(default %(default)s)")
    p.add_argument("--protocol", type=int, choices=(1, 2), default=1,
                   help="cameras: 1 = all four (P1), 2 = 60457274 only (P2, SPIN's test protocol)")
    p.add_argument("--cameras", help="comma-separated camera ids instead of --protocol's")
    p.add_argument("--joint-regressor", help="(17, 6890) .npy H36M joint regressor (e.g. SPIN's "
                                             "J_regressor_h36m.npy) for the self-checks instead of mapped SMPL joints")
    p.add_argument("--max-joints3d-error-mm", type=float, default=DEFAULT_MAX_JOINTS3D_MM,
                   help="reject a fit whose mean 3D joint error exceeds this (default %(default)s mm)")
    p.add_argument("--max-reproj-px", type=float, default=DEFAULT_MAX_REPROJ_PX,
                   help="reject a person whose mean 2D joint error vs D2 exceeds this (default %(default)s px)")
    add_output_arguments(p, "Human3.6M")
