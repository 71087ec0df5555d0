"""``pmmd-prepare coco``: COCO person keypoints -> shards, every annotated person kept, EFT / CLIFF pseudo-GT meshes
with camera-frame translations.

Per image, each person annotation becomes (datasets/coco.md):

* a **meshed person** with its CLIFF fit (``global_t`` as smplx ``transl``, focal ``focal_l``, principal point
  (W // 2, H // 2); ``has_transl``) or else its EFT fit (weak-perspective crop camera turned into a full-image
  ``transl`` with CLIFF's crop-to-full formula under the image's CLIFF focal sqrt(W^2 + H^2); ``has_transl`` False:
  the depth holds only under that assumed focal), ``pseudo_gt`` naming the fit, the fit's reprojection onto COCO's
  keypoints as self-check (px and box units, a threshold rejects);
* else a **2D-only person** (``has_smpl`` 0, COCO keypoints, ``bbox_body`` = COCO's box, ``box_source`` annotation);
* else (a crowd, fewer than ``--min-keypoints`` labelled keypoints, or a fit that failed) a person reject in the
  ledger and an **ignore region** (``ignore_boxes``) of its COCO box.

Depth / instance maps come from the meshes; the boxes of persons without a mesh (2D-only and ignore regions) are
marked 255 (a body present, not a target) on the background pixels they cover, so depth losses skip them.
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pmmd.body import standin_dir
from pmmd.converters import pseudo_gt, wild
from pmmd.converters.arguments import DEFAULT_MAX_LONG_SIDE, DEFAULT_REJECTED_PERSONS
from pmmd.converters.coco import reader
from pmmd.converters.coco.arguments import DEFAULT_MAX_REPROJ_BOX, DEFAULT_MIN_KEYPOINTS
from pmmd.converters.files import input_folder
from pmmd.converters.options import require_root_and_split
from pmmd.converters.pseudo_gt import choose_fits
from pmmd.converters.summary import print_summary
from pmmd.shards import Reject, ShardSpec

DATASET = "coco"


@dataclass(frozen=True)
class Options:
    """Everything a worker needs; picklable, small (the annotations are read once per process)."""

    root: str
    split: str
    smpl_dir: str | None
    eft: tuple[str, ...] = ()
    cliff: str | None = None
    min_keypoints: int = DEFAULT_MIN_KEYPOINTS
    max_reproj_box: float = DEFAULT_MAX_REPROJ_BOX
    max_long_side: int | None = DEFAULT_MAX_LONG_SIDE
    renderer: str = "zbuffer"
    rejected_persons: str = DEFAULT_REJECTED_PERSONS


@dataclass
class Prepared:
    """The annotation index, the images to convert and the fit chosen per annotation."""

    coco: Any
    items: list[int]  # ids of the images with at least one person annotation
    fits: dict[str, "list[pseudo_gt.Fits]"]
    chosen: dict[int, tuple[str, int, int]]  # annotation id -> (source, file index, row)
    summary: dict[str, Any]


@functools.lru_cache(maxsize=2)  # once per process and options
def prepare(opts: Options) -> Prepared:
    """Read and match everything once per process (the main process for the spec, each worker for its units)."""
    coco = reader.load_coco(reader.annotation_file(opts.root, opts.split))
    fits = reader.load_fits(opts.cliff, opts.eft)
    chosen, files = choose_fits(reader.persons(coco), fits)
    summary: dict[str, Any] = {"priority": "cliff > eft (in --eft order) > 2D only", "files": files}
    anns = coco.dataset["annotations"]
    ids = sorted(int(i) for i in coco.imgs if coco.imgToAnns.get(i))
    summary["json"] = {
        "images": len(coco.imgs), "images_with_persons": len(ids), "images_without_persons": len(coco.imgs) - len(ids),
        "annotations": len(anns), "crowd_annotations": sum(1 for a in anns if a["iscrowd"]),
    }
    return Prepared(coco, ids, fits, chosen, summary)


def _stored_keypoints(ann: dict, sx: float, sy: float) -> np.ndarray:
    kp = reader.keypoints(ann)
    kp[:, 0] *= sx
    kp[:, 1] *= sy
    return kp


def image_items(o: Options, prep: Prepared, iid: int) -> Iterator[dict[str, Any] | Reject]:
    """The record and rejects of COCO image ``iid``: every annotation a meshed, 2D-only or ignore person."""
    info = prep.coco.imgs[iid]
    anns = sorted(prep.coco.imgToAnns[iid], key=lambda a: a["id"])
    src = reader.image_path(o.split, info["file_name"])
    got = wild.open_image(o.root, src, o.max_long_side, len(anns))
    if isinstance(got, Reject):
        yield got
        return
    image, h0, w0 = got
    if (h0, w0) != (int(info["height"]), int(info["width"])):
        yield Reject(src, "image_size_mismatch", f"image is {w0}x{h0}, the JSON says {info['width']}x"
                     f"{info['height']}", num_persons=len(anns))
        return
    h, w = image.shape[:2]
    sx, sy = w / w0, h / h0
    persons = []
    for a in anns:
        kp = _stored_keypoints(a, sx, sy)
        p = wild.WildPerson(int(a["id"]), kp, reader.bbox_xyxy(a) * np.array([sx, sy, sx, sy]), "annotation", "2d")
        n_kp = int((kp[:, 2] > 0).sum())
        if a["iscrowd"]:
            p.kind, p.message = "crowd", "crowd annotation: an ignore region"
        elif p.pid in prep.chosen:
            p.kind = "fit"
        elif n_kp < o.min_keypoints:
            p.kind, p.message = "few_keypoints", (f"{n_kp} labelled keypoints (< {o.min_keypoints}) and no fit: "
                                                  "an ignore region")
        persons.append(p)
    K = wild.camera(w0, h0, sx, sy, persons, prep.chosen, prep.fits)
    meshed = [p for p in persons if p.kind == "fit"]
    bodies = wild.fit_bodies(meshed, prep.chosen, prep.fits, K, sx, sy, np.zeros(2))
    scene = wild.Scene(DATASET, o.split, src, o.smpl_dir, o.renderer, o.max_reproj_box, reader.SMPL45_TO_COCO17,
                    o.rejected_persons)
    yield from wild.wild_record(image, K, persons, bodies, scene)


SELFCHECK: dict[str, Any] = {  # ShardSpec.selfcheck (datasets/coco.md, "Self-check")
    "reproj_error_px": dict(what="per meshed person: mean over COCO's labelled keypoints of |projected model joint - "
                                 "keypoint| (stored pixels); model joints = smplx landmarks (face) and SMPL joints "
                                 "(body), which differ from COCO's by definition (hips most)"),
    "reproj_error_box": dict(what="the same over the long side of COCO's box; persons above max are rejected "
                                  "('reprojection')"),
}


def make_spec(opts: Options, args: argparse.Namespace, prep: Prepared) -> ShardSpec:
    return wild.wild_spec(DATASET, "coco17", 17, opts, args, SELFCHECK, {
        "min_keypoints": opts.min_keypoints,
        "pseudo_gt": prep.summary,
        "camera": "K = [[f, 0, W // 2], [0, f, H // 2]]: CLIFF's focal_l (sqrt(W^2 + H^2) where no CLIFF fit) and "
                  "principal point as CLIFF renders them",
        "cliff": "pose[:3] global_orient, pose[3:] body_pose, shape betas[:10], global_t smplx transl; has_transl",
        "eft": "parm_pose rotation matrices -> axis-angle; transl = CLIFF cam_crop2full(parm_cam, bbox_center, "
               "200 bbox_scale) under K; has_transl False (depth valid only under the assumed focal)",
        "keypoints": "COCO (x, y) + 0.5 (pixel indices -> pmmd pixels), confidence 1 where v > 0 (SPIN), else 0",
        "unmeshed": "2D-only persons: bbox_body = COCO bbox (box_source annotation); their and the ignore "
                    "regions' background pixels are 255 in the instance map",
    })


def convert(args: argparse.Namespace) -> dict[str, Any] | None:
    """Run the conversion described by parsed arguments; returns the manifest once every unit is done."""
    wild.check_arguments(args)
    opts = Options(root=input_folder(args.root), split=args.split, **wild.option_values(args))
    prep = prepare(opts)
    if not prep.items:
        raise ValueError(f"{reader.annotation_file(opts.root, opts.split)} has no image with a person annotation")
    if not (Path(opts.root) / opts.split).is_dir():
        raise FileNotFoundError(f"no image folder {Path(opts.root) / opts.split}")
    spec = make_spec(opts, args, prep)
    files = [reader.annotation_file(opts.root, opts.split)] + wild.fit_files(opts)
    return wild.convert_items(opts, prepare, image_items, args, spec, files)


def run(args: argparse.Namespace) -> int:
    if args.sample:
        from pmmd.converters.coco.sample import write_sample

        data = Path(args.out) / "coco_sample_data"
        paths = write_sample(data)
        args.root, args.split = str(data), args.split or "train2014"
        args.eft, args.cliff = args.eft or [str(paths["eft"])], args.cliff or str(paths["cliff"])
        args.smpl_dir = str(standin_dir())  # the sample's bodies are the stand-in's
    require_root_and_split(args)
    manifest = convert(args)  # errors: one line and the exit status from pmmd.cli.prepare
    if manifest is None:
        return 0
    sc = manifest["selfcheck"]
    r, rb = sc["reproj_error_px"], sc["reproj_error_box"]
    line = (f"fit reprojection px median {r['median']:.2f} p90 {r['p90']:.2f}; box units median {rb['median']:.3f} "
            f"(max {args.max_reproj_box})" if r["count"] else None)
    for f in manifest["options"]["pseudo_gt"]["files"]:

        if f["unmatched"]:
            print(f"{f['source']} {Path(f['file']).name}: {f['entries']} entries, {f['used']} used, unmatched "
                  f"{f['unmatched']}")
    return print_summary(manifest, args.out, f"coco/{args.split}", line)
