"""``pmmd-prepare mpii`` options: the command line of :mod:`pmmd.converters.mpii.command` and its defaults."""

from __future__ import annotations

import argparse

from pmmd.converters.arguments import add_output_arguments
from pmmd.converters.mpii import reader

HELP = "MPII Human Pose (images + train.h5, + EFT / CLIFF pseudo-GT) -> shards, every annotated person"
DEFAULT_IMAGES_PER_UNIT = 1000
DEFAULT_MIN_KEYPOINTS = 6


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", help="MPII folder holding images/ (and annot/<split>.h5)")
    p.add_argument("--split", choices=reader.SPLITS, help="pose-hg-train's split (train.h5 / valid.h5)")
    p.add_argument("--annot", help="the split's h5 (default ROOT/annot/SPLIT.h5)")
    p.add_argument("--eft", nargs="+", default=[], metavar="EFT_JSON", help="EFT fits, e.g. MPII_ver01.json")
    p.add_argument("--cliff", metavar="CLIFF_NPZ", help="CLIFF pseudo-GT, cliffGT_v1/mpii_cliffGT.npz")
    p.add_argument("--smpl-dir", help="folder of the neutral SMPL model (default $PMMD_SMPL_DIR)")
    p.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    p.add_argument("--min-keypoints", type=int, default=DEFAULT_MIN_KEYPOINTS,
                   help="annotated joints a person without a fit needs to be a 2D-only person (default %(default)s)")
    p.add_argument("--max-reproj-box", type=float, default=0.08,
                   help="reject a fit whose mean joint residual exceeds this share of the box's long side")
    p.add_argument("--images-per-unit", type=int, default=DEFAULT_IMAGES_PER_UNIT)
    add_output_arguments(p, "MPII")
