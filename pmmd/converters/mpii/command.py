"""``pmmd-prepare mpii``: MPII Human Pose (images + pose-hg-train's ``train.h5`` / ``valid.h5``) -> shards, every
annotated person kept, EFT / CLIFF pseudo-GT meshes matched by the nearest-centre rule (MPII fits carry no
annotation id). The same person kinds, camera and self-check as ``pmmd-prepare coco`` (pmmd/converters/wild.py):
meshed (CLIFF, else EFT), 2D-only (box = its joints' box grown by 10 %, ``box_source`` joints2d) or an ignore region
(fewer than ``--min-keypoints`` annotated joints). Coordinates are MATLAB's 1-based ones, turned into pmmd pixels
(x - 0.5). See datasets/mpii.md.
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
from pmmd.converters.mpii import reader
from pmmd.converters.mpii.arguments import DEFAULT_MIN_KEYPOINTS
from pmmd.converters.options import require_root_and_split
from pmmd.converters.pseudo_gt import Persons, choose_fits
from pmmd.converters.rejected import union_box
from pmmd.converters.summary import print_summary
from pmmd.shards import Reject, ShardSpec

DATASET = "mpii"


@dataclass(frozen=True)
class Options:
    root: str
    split: str
    annot: str
    smpl_dir: str | None
    eft: tuple[str, ...] = ()
    cliff: str | None = None
    min_keypoints: int = DEFAULT_MIN_KEYPOINTS
    max_reproj_box: float = 0.08
    max_long_side: int | None = DEFAULT_MAX_LONG_SIDE
    renderer: str = "zbuffer"
    rejected_persons: str = DEFAULT_REJECTED_PERSONS


@dataclass
class Prepared:
    annot: dict[str, np.ndarray]
    items: list[str]  # image basenames, sorted
    rows: dict[str, list[int]]  # basename -> h5 rows (= person ids)
    fits: dict
    chosen: dict
    summary: dict


@functools.lru_cache(maxsize=2)  # once per process and options
def prepare(opts: Options) -> Prepared:
    annot = reader.load_annotations(opts.annot)
    rows: dict[str, list[int]] = {}
    for i, name in enumerate(annot["imgname"].tolist()):
        rows.setdefault(name, []).append(i)
    # fits' centres are in the h5's (1-based) pixels, as SPIN's preprocessing passed them on
    persons = Persons.build([(i, name, annot["center"][i], False) for i, name in enumerate(annot["imgname"])])
    fits = reader.load_fits(opts.cliff, opts.eft)
    chosen, files = choose_fits(persons, fits)
    summary = {"priority": "cliff > eft (in --eft order) > 2D only", "files": files,
               "annotations": {"rows": len(annot["imgname"]), "images": len(rows)}}
    return Prepared(annot, sorted(rows), rows, fits, chosen, summary)


def scale_box(center: np.ndarray, scale: float, sx: float, sy: float) -> np.ndarray:
    """The square of side 200 x ``scale`` (the person's height) about the h5's MATLAB ``center``, in stored pmmd
    pixels: the region that marks a person without annotated joints (NaN if the h5's values are not usable)."""
    c = np.asarray(center, np.float64) + reader.MATLAB_TO_PMMD
    half = 100.0 * float(scale)
    if not (np.isfinite(c).all() and np.isfinite(half) and half > 0):
        return np.full(4, np.nan)
    return np.concatenate([c - half, c + half]) * np.array([sx, sy, sx, sy])


def image_items(o: Options, prep: Prepared, name: str) -> Iterator[dict[str, Any] | Reject]:
    """The record and rejects of MPII image ``name``: every h5 row of it a meshed, 2D-only or ignore person."""
    rows = prep.rows[name]
    src = reader.image_path(name)
    got = wild.open_image(o.root, src, o.max_long_side, len(rows))
    if isinstance(got, Reject):
        yield got
        return
    image, h0, w0 = got
    h, w = image.shape[:2]
    sx, sy = w / w0, h / h0
    persons = []
    for i in rows:
        j2 = reader.joints2d(prep.annot["part"][i])
        j2[:, 0] *= sx
        j2[:, 1] *= sy
        p = wild.WildPerson(int(i), j2, wild.joint_box(j2), "joints2d", "2d")
        n = int((j2[:, 2] > 0).sum())
        jb = p.box
        if n == 0 or not (jb[2] > jb[0] and jb[3] > jb[1]):  # no annotated joint, or one point (a box of no area,
            # which would mark nothing): the h5's centre and scale (person height / 200) still locate the person
            u = union_box(jb, scale_box(prep.annot["center"][i], prep.annot["scale"][i], sx, sy))
            p.box = np.full(4, np.nan) if u is None else u.astype(np.float64)
            p.box_source = "annotation"
        if i in prep.chosen:
            p.kind = "fit"
        elif n < o.min_keypoints:
            p.kind, p.message = "few_keypoints", f"{n} annotated joints (< {o.min_keypoints}) and no fit"
        persons.append(p)
    K = wild.camera(w0, h0, sx, sy, persons, prep.chosen, prep.fits)
    meshed = [p for p in persons if p.kind == "fit"]
    bodies = wild.fit_bodies(meshed, prep.chosen, prep.fits, K, sx, sy, np.full(2, reader.MATLAB_TO_PMMD))
    scene = wild.Scene(DATASET, o.split, src, o.smpl_dir, o.renderer, o.max_reproj_box, reader.SMPL45_TO_MPII16,
                    o.rejected_persons)
    yield from wild.wild_record(image, K, persons, bodies, scene)


SELFCHECK: dict[str, Any] = {
    "reproj_error_px": dict(what="per meshed person: mean over MPII's annotated ankles, knees, hips, wrists, elbows, "
                                 "shoulders of |projected SMPL joint - joint| (stored pixels)"),
    "reproj_error_box": dict(what="the same over the long side of the joints' box (grown by 10 %); persons above "
                                  "max are rejected ('reprojection')"),
}


def make_spec(opts: Options, args: argparse.Namespace, prep: Prepared) -> ShardSpec:
    return wild.wild_spec(DATASET, "mpii16", 16, opts, args, SELFCHECK, {
        "min_keypoints": opts.min_keypoints, "pseudo_gt": prep.summary,
        "annotation": Path(opts.annot).name,
        "pixels": "train.h5 part / center are MATLAB 1-based: pmmd x = x - 1 + 0.5; (0, 0) = not annotated",
        "camera": "K = [[f, 0, W // 2], [0, f, H // 2]] with CLIFF's focal_l (sqrt(W^2 + H^2) where no CLIFF fit)",
        "unmeshed": "2D-only persons: bbox_body = the joints' box grown by 10 % of its long side (box_source "
                    "joints2d); their and the ignore regions' background pixels are 255 in the instance map",
    })


def convert(args: argparse.Namespace) -> dict[str, Any] | None:
    wild.check_arguments(args)
    root = input_folder(args.root)
    opts = Options(root=root, split=args.split, annot=str(Path(args.annot or reader.annotation_file(root, args.split))),
                   **wild.option_values(args))
    prep = prepare(opts)
    if not prep.items:
        raise ValueError(f"{opts.annot} holds no person")
    if not (Path(root) / "images").is_dir():
        raise FileNotFoundError(f"no image folder {Path(root) / 'images'}")
    spec = make_spec(opts, args, prep)
    return wild.convert_items(opts, prepare, image_items, args, spec, [Path(opts.annot)] + wild.fit_files(opts))


def run(args: argparse.Namespace) -> int:
    if args.sample:
        from pmmd.converters.mpii.sample import write_sample

        paths = write_sample(Path(args.out) / "mpii_sample_data")
        args.root, args.split, args.annot = str(paths["root"]), args.split or "train", str(paths["annot"])
        args.eft, args.cliff = args.eft or [str(paths["eft"])], args.cliff or str(paths["cliff"])
        args.smpl_dir = str(standin_dir())
    require_root_and_split(args)
    manifest = convert(args)  # errors: one line and the exit status from pmmd.cli.prepare
    if manifest is None:
        return 0
    r, rb = manifest["selfcheck"]["reproj_error_px"], manifest["selfcheck"]["reproj_error_box"]
    line = (f"fit reprojection px median {r['median']:.2f} p90 {r['p90']:.2f}; box units median {rb['median']:.3f}"
            if r["count"] else None)
    for f in manifest["options"]["pseudo_gt"]["files"]:
        print(f"{f['source']} {Path(f['file']).name}: {f['entries']} entries, {f['used']} used, unmatched "
              f"{f['unmatched']}")
    return print_summary(manifest, args.out, f"mpii/{args.split}", line)
