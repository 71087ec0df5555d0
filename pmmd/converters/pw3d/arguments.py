"""``pmmd-prepare 3dpw`` options: the command line of :mod:`pmmd.converters.pw3d.command` and its defaults."""

from __future__ import annotations

import argparse

from pmmd.converters.arguments import add_output_arguments
from pmmd.converters.pw3d import reader

HELP = "3DPW (sequenceFiles/*.pkl + imageFiles) -> shards, camera-frame SMPL with translation"
MODELS = ("gendered", "neutral")
VALIDITY = ("official", "campose", "all")
DEFAULT_FRAMES_PER_UNIT = 500


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", help="3DPW folder holding sequenceFiles/ and imageFiles/")
    p.add_argument("--split", choices=reader.SPLITS, help="release split (folder name; 'validation', not 'val')")
    p.add_argument("--smpl-dir", help="SMPL folder (male + female for --model gendered, neutral for --model "
                                      "neutral; default $PMMD_SMPL_DIR)")
    p.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    p.add_argument("--model", choices=MODELS, default="gendered",
                   help="body model of the ground truth: each actor's gendered SMPL (default; the official evaluation "
                        "and jointPositions use it) or neutral (J0 and joints then differ from jointPositions)")
    p.add_argument("--validity", choices=VALIDITY, default="official",
                   help="official (default, 3dpw-eval): write only person-frames with campose_valid and non-zero "
                        "poses2d, rejecting the others as 'campose_invalid' / 'no_poses2d'; campose (SPIN's test "
                        "set): reject only campose_invalid; all: write every person-frame. is_valid always holds "
                        "the official flag")
    p.add_argument("--frames-per-unit", type=int, default=DEFAULT_FRAMES_PER_UNIT,
                   help="frames per shard / work unit (default %(default)s)")
    add_output_arguments(p, "3DPW")
