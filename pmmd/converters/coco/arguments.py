"""``pmmd-prepare coco`` options: the command line of :mod:`pmmd.converters.coco.command` and its defaults."""

from __future__ import annotations

import argparse

from pmmd.converters.arguments import add_output_arguments
from pmmd.converters.coco import reader

HELP = "MS-COCO keypoints (+ EFT / CLIFF pseudo-GT) -> shards, every annotated person, ignore regions"
DEFAULT_IMAGES_PER_UNIT = 1000
DEFAULT_MAX_REPROJ_BOX = 0.08  # mean keypoint residual / box long side; a pelvis-for-transl mistake is ~0.13
DEFAULT_MIN_KEYPOINTS = 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", help="COCO folder holding annotations/ and <split>/ images")
    p.add_argument("--split", choices=reader.SPLITS,
                   help="release split (EFT and CLIFF name 2014 images; a 2017 split is matched to them by image and "
                        "annotation id)")
    p.add_argument("--eft", nargs="+", default=[], metavar="EFT_JSON",
                   help="EFT fitting JSON(s), e.g. COCO2014-All-ver01.json; earlier files win where two fit one person")
    p.add_argument("--cliff", metavar="CLIFF_NPZ", help="CLIFF pseudo-GT, cliffGT_v1/coco2014part_cliffGT.npz")
    p.add_argument("--smpl-dir", help="folder of the neutral SMPL model (default $PMMD_SMPL_DIR)")
    p.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    p.add_argument("--min-keypoints", type=int, default=DEFAULT_MIN_KEYPOINTS,
                   help="labelled keypoints a person without a fit needs to be a 2D-only person; fewer makes it an "
                        "ignore region (default %(default)s)")
    p.add_argument("--max-reproj-box", type=float, default=DEFAULT_MAX_REPROJ_BOX,
                   help="reject a fit whose mean keypoint residual exceeds this share of the box's long side "
                        "(default %(default)s)")
    p.add_argument("--images-per-unit", type=int, default=DEFAULT_IMAGES_PER_UNIT,
                   help="images per shard / work unit (default %(default)s)")
    add_output_arguments(p, "COCO / EFT / CLIFF")
