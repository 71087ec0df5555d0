"""``pmmd-prepare agora`` options: the command line of :mod:`pmmd.converters.agora.command`, its defaults
(documented in datasets/agora.md and pipelines/prepare_agora.yaml) and the splits it chooses from."""

from __future__ import annotations

import argparse
from typing import Any

from pmmd.converters.agora import reader
from pmmd.converters.arguments import DEFAULT_MAX_LONG_SIDE, add_label_arguments
from pmmd.shards.arguments import add_runner_arguments, whole_number
from pmmd.shards.schema import DEFAULT_JPEG_QUALITY

HELP = "AGORA (SMPL camera dataframes, SMPL fits, 1280x720 or 3840x2160 PNGs); --sample for the built-in sample"
SPLITS = ("train", "validation")
DEFAULTS: dict[str, Any] = dict(
    split="train", image_res="1280x720", max_long_side=DEFAULT_MAX_LONG_SIDE, jpeg_quality=DEFAULT_JPEG_QUALITY,
    images_per_unit=64, reproj_threshold=2.0, require_valid=True, min_occlusion=0.0, max_occlusion=90.0,
    min_joints_in_image=8, count_joints=25, workers=1,
)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    d = DEFAULTS
    ap.add_argument("--root", help="AGORA folder (layout: datasets/agora.md)")
    ap.add_argument("--split", choices=SPLITS, default=d["split"])
    ap.add_argument("--smpl-dir", help="folder with SMPL_NEUTRAL.pkl (default $PMMD_SMPL_DIR)")
    ap.add_argument("--out", required=True, help="output folder for shards, manifest.json and rejects.jsonl")
    ap.add_argument("--image-res", choices=tuple(reader.IMAGE_RES), default=d["image_res"],
                    help="which release images to read (default %(default)s)")
    ap.add_argument("--max-long-side", type=int, default=d["max_long_side"],
                    help="stored long side; larger images are downscaled (default %(default)s)")
    ap.add_argument("--jpeg-quality", type=int, default=d["jpeg_quality"],
                    help="JPEG quality of the stored images (docs/shard-format.md, 'JPEG quality')")
    ap.add_argument("--images-per-unit", type=int, default=d["images_per_unit"],
                    help="images per shard / work unit (default %(default)s)")
    ap.add_argument("--reproj-threshold", type=float, default=d["reproj_threshold"],
                    help="self-check: reject persons whose joints are farther than this from gt_joints_2d, in pixels "
                         "at 1280x720, scaled with the stored width (default %(default)s)")
    ap.add_argument("--require-valid", action=argparse.BooleanOptionalAction, default=d["require_valid"],
                    help="reject persons with isValid False (default: yes)")
    ap.add_argument("--min-occlusion", type=float, default=d["min_occlusion"], help="percent (default %(default)s)")
    ap.add_argument("--max-occlusion", type=float, default=d["max_occlusion"],
                    help="reject persons whose dataframe occlusion exceeds this, percent (default %(default)s)")
    ap.add_argument("--min-joints-in-image", type=int, default=d["min_joints_in_image"],
                    help="reject persons with fewer of the first --count-joints projected joints inside the image "
                         "(default %(default)s, the official training value)")
    ap.add_argument("--count-joints", type=int, default=d["count_joints"], help="(default %(default)s)")
    ap.add_argument("--dataframe-dir", help="folder of the {split}_*_withjv.pkl files (default: searched)")
    ap.add_argument("--image-dir", help="folder holding the images, searched recursively (default: searched)")
    ap.add_argument("--fits-dir", help="folder the gt_path_smpl paths are relative to (default: --root)")
    ap.add_argument("--kid-template", help="smpl_kid_template.npy (default: searched in --root and --smpl-dir)")
    ap.add_argument("--sample", action="store_true",
                    help="write the built-in sample (stand-in bodies, NOT SMPL) under --out and convert it")
    ap.add_argument("--images", type=whole_number(1), default=None, metavar="N",
                    help="with --sample: generate N images of scenes drawn from --seed instead of the 8 hand-made "
                         "ones (datasets/agora.md, 'The built-in sample')")
    ap.add_argument("--seed", type=whole_number(0), default=None, metavar="S",
                    help="with --sample --images: the seed the scenes are drawn from (default 0); the same N and S "
                         "give the same files")
    ap.add_argument("--no-progress", action="store_true")
    add_label_arguments(ap)
    add_runner_arguments(ap)
