"""``pmmd-prepare lsp``: Leeds Sports Pose (``images/im%04d.jpg`` + ``joints.mat``, the 1000 / 1000 train / test
split) -> shards; one person per image, 14 joints (MATLAB 1-based, corrected), EFT fits where given (matched to the
image's person by the nearest-centre rule). Person kinds, camera and self-check as ``pmmd-prepare coco``
(pmmd/converters/wild.py); a 2D-only person's box is its joints' box grown by 10 %. ``pmmd-prepare lspet``
(pmmd/converters/lspet) is this converter with HR-LSPET's layout. See datasets/lsp.md.
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pmmd.body import standin_dir
from pmmd.converters import wild
from pmmd.converters.arguments import DEFAULT_MAX_LONG_SIDE, DEFAULT_REJECTED_PERSONS
from pmmd.converters.files import input_folder
from pmmd.converters.lsp import reader
from pmmd.converters.options import require_root_and_split
from pmmd.converters.pseudo_gt import Persons, choose_fits
from pmmd.converters.summary import print_summary
from pmmd.shards import Reject, ShardSpec

DATASET = "lsp"
LAYOUT = reader.LSP


@dataclass(frozen=True)
class Options:
    root: str
    split: str
    layout: reader.Layout
    smpl_dir: str | None
    eft: tuple[str, ...] = ()
    max_reproj_box: float = 0.08
    max_long_side: int | None = DEFAULT_MAX_LONG_SIDE
    renderer: str = "zbuffer"
    rejected_persons: str = DEFAULT_REJECTED_PERSONS


@dataclass
class Prepared:
    joints: np.ndarray  # (N, 14, 3) MATLAB
    items: list[int]  # the split's 0-based image indices
    fits: dict
    chosen: dict
    summary: dict


@functools.lru_cache(maxsize=2)  # once per process and options
def prepare(opts: Options) -> Prepared:
    j = reader.load_joints(Path(opts.root) / "joints.mat", opts.layout)
    idx = list(reader.split_range(opts.layout, opts.split, len(j)))
    # SPIN's centre over all 14 entries (HR-LSPET's placeholders too), as the EFT fits' centres were made: it only
    # matches fits to images; keypoints and boxes use the annotated joints alone (reader.joints2d)
    centre = lambda m: (m[:, :2].min(0) + m[:, :2].max(0)) / 2  # noqa: E731
    persons = Persons.build([(i, Path(reader.image_path(opts.layout, i)).name, centre(j[i]), False) for i in idx])
    fits = reader.load_fits(opts.eft)
    chosen, files = choose_fits(persons, fits)
    summary = {"priority": "eft (in --eft order) > 2D only", "files": files,
               "annotations": {"images_in_file": len(j), "images_in_split": len(idx)}}
    return Prepared(j, idx, fits, chosen, summary)


def image_items(o: Options, prep: Prepared, i: int) -> Iterator[dict[str, Any] | Reject]:
    """The record of image ``i`` (0-based): its one person, meshed (EFT fit) or 2D-only."""
    src = reader.image_path(o.layout, i)
    got = wild.open_image(o.root, src, o.max_long_side, 1)
    if isinstance(got, Reject):
        yield got
        return
    image, h0, w0 = got
    h, w = image.shape[:2]
    sx, sy = w / w0, h / h0
    j2 = reader.joints2d(prep.joints[i], o.layout)
    j2[:, 0] *= sx
    j2[:, 1] *= sy
    p = wild.WildPerson(i, j2, wild.joint_box(j2), "joints2d", "fit" if i in prep.chosen else "2d")
    if p.kind == "2d" and not (j2[:, 2] > 0).any():  # every joint missing (HR-LSPET flag 0): nothing locates it
        p.kind, p.message = "no_keypoints", "no annotated joint and no fit"
    K = wild.camera(w0, h0, sx, sy, [p], prep.chosen, prep.fits)
    bodies = wild.fit_bodies([p] if p.kind == "fit" else [], prep.chosen, prep.fits, K, sx, sy,
                          np.full(2, reader.MATLAB_TO_PMMD))
    scene = wild.Scene(o.layout.name, o.split, src, o.smpl_dir, o.renderer, o.max_reproj_box, reader.SMPL45_TO_LSP14,
                    o.rejected_persons)
    yield from wild.wild_record(image, K, [p], bodies, scene)


SELFCHECK: dict[str, Any] = {
    "reproj_error_px": dict(what="per meshed person: mean over the 12 limb joints of |projected SMPL joint - joint| "
                                 "(stored pixels)"),
    "reproj_error_box": dict(what="the same over the long side of the joints' box (grown by 10 %); above max: "
                                  "rejected ('reprojection')"),
}


def make_spec(opts: Options, args: argparse.Namespace, prep: Prepared) -> ShardSpec:
    return wild.wild_spec(opts.layout.name, "lsp14", 14, opts, args, SELFCHECK, {
        "pseudo_gt": prep.summary,
        "split_rule": {k: [a, b] for k, a, b in opts.layout.splits},
        "pixels": "joints.mat is MATLAB 1-based: pmmd x = x - 1 + 0.5; confidence 1 for every joint (SPIN)",
        "camera": "K = [[f, 0, W // 2], [0, f, H // 2]], f = sqrt(W^2 + H^2) (CLIFF's focal; EFT's assumed)",
        "unmeshed": "2D-only persons: bbox_body = the joints' box grown by 10 % (box_source joints2d), its "
                    "background pixels 255 in the instance map",
    })


def convert(args: argparse.Namespace, layout: reader.Layout = LAYOUT) -> dict[str, Any] | None:
    wild.check_arguments(args)
    root = input_folder(args.root)
    opts = Options(root=root, split=args.split, layout=layout, **wild.option_values(args))
    prep = prepare(opts)
    if not prep.items:
        raise ValueError(f"{Path(root) / 'joints.mat'} holds {len(prep.joints)} images: none in split {args.split}")
    spec = make_spec(opts, args, prep)
    return wild.convert_items(opts, prepare, image_items, args, spec, [Path(root) / "joints.mat"] + wild.fit_files(opts))


def run(args: argparse.Namespace, layout: reader.Layout = LAYOUT) -> int:
    if args.sample:
        from pmmd.converters.lsp.sample import write_sample

        paths = write_sample(Path(args.out) / f"{layout.name}_sample_data", layout)
        args.root, args.split = str(paths["root"]), args.split or "train"
        args.eft = args.eft or ([str(paths["eft"])] if paths["eft"] else [])
        args.smpl_dir = str(standin_dir())
    require_root_and_split(args)
    manifest = convert(args, layout)  # errors: one line and the exit status from pmmd.cli.prepare
    if manifest is None:
        return 0
    r = manifest["selfcheck"]["reproj_error_px"]
    line = f"fit reprojection px median {r['median']:.2f} p90 {r['p90']:.2f}" if r["count"] else None
    return print_summary(manifest, args.out, f"{layout.name}/{args.split}", line)
