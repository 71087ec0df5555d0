"""The command-line options every converter shares and their defaults.

Each converter's own options are in ``pmmd/converters/<dataset>/arguments.py``, beside the option defaults and
choices its command uses. These modules import argparse and a few constants only (no OpenCV, h5py, pandas or
scipy), so ``pmmd-prepare DATASET --help`` and a usage error answer before any converter is loaded; the option
values are checked by :mod:`pmmd.converters.options`.
"""

from __future__ import annotations

import argparse

from pmmd.shards.arguments import add_runner_arguments
from pmmd.shards.ledger import REJECTED_PERSONS
from pmmd.shards.schema import DEFAULT_JPEG_QUALITY

DEFAULT_MAX_LONG_SIDE = 1280  # stored long side of a converted image, pixels
DEFAULT_REJECTED_PERSONS = "ignore"  # of pmmd.shards.ledger.REJECTED_PERSONS
# Whole-body box from 2D joints: the tight box of the confident joints grown by this share of its width (height)
# on the left and right (top and bottom), i.e. 1.2x the tight box, SPIN's crop scale. Joints sit inside the body
# (ankles above the soles, wrists before the finger tips, head top on the skin), so the tight joint box is smaller
# than the mesh box. Measured on the stand-in H36M sample (24 frames): with 0.1 the joint box has 0.96x the mesh
# box's area on average (0.74-1.09), IoU 0.88 (datasets/h36m.md, "Boxes without a mesh").
JOINTS_BOX_MARGIN = 0.1


def add_label_arguments(p: argparse.ArgumentParser) -> None:
    """``--rejected-persons``: what a converter does with an image holding a person it cannot label."""
    p.add_argument("--rejected-persons", choices=REJECTED_PERSONS, default=DEFAULT_REJECTED_PERSONS,
                   help="a person that is in an image but cannot be labelled exactly: 'ignore' writes the image with "
                        "the person as an ignore region and unlabelled pixels, 'drop-image' rejects the image "
                        "(default %(default)s; recorded in the manifest)")


def add_output_arguments(p: argparse.ArgumentParser, sample_format: str, converts: str = "it") -> None:
    """The options every converter shares: stored long side, JPEG quality, ``--sample`` (pmmd's sample in
    ``sample_format``, then converting ``converts``), ``--no-progress``, ``--rejected-persons`` and the runner's
    (workers, threads, part, start method, renderer)."""
    sample_help = (f"write pmmd's {sample_format}-format sample (stand-in bodies, NOT SMPL) under --out and convert "
                   f"{converts}")
    p.add_argument("--max-long-side", type=int, default=DEFAULT_MAX_LONG_SIDE,
                   help="stored long side; larger images are downscaled (default %(default)s)")
    p.add_argument("--jpeg-quality", type=int, default=DEFAULT_JPEG_QUALITY,
                   help="JPEG quality of re-encoded images (default %(default)s: docs/shard-format.md)")
    p.add_argument("--sample", action="store_true", help=sample_help)
    p.add_argument("--no-progress", action="store_true")
    add_label_arguments(p)
    add_runner_arguments(p)
