"""Pseudo-GT fits -> COCO annotations: by annotation id where the fit names one, else the nearest-centre rule.

Nearest-centre rule (ROMP's association, made one-to-one and bounded): a fit without an annotation id goes to the
non-crowd annotation of its image whose keypoint centre (mean of the labelled keypoints; the bbox centre where none
is labelled) is nearest to the fit's ``center``, if that distance is below ``CENTRE_MAX_BOX`` x the fit's box side;
when two fits claim one annotation the nearer wins. Every fit not used is counted by reason in the manifest
(``options.pseudo_gt``): ``no_such_annotation``, ``no_such_image``, ``image_mismatch`` (its annotation lies in another
image than its name says), ``crowd_annotation``, ``duplicate``, ``no_annotation_near``, ``nan_params``.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from typing import Any

import numpy as np

from pmmd.converters.coco.reader import Fits, bbox_xyxy, keypoints

CENTRE_MAX_BOX = 0.5
EXAMPLES = 5  # entries named per reason in the manifest


def keypoint_centre(ann: dict[str, Any]) -> np.ndarray:
    kp = keypoints(ann)
    lab = kp[:, 2] > 0
    if lab.any():
        return kp[lab, :2].mean(0)
    b = bbox_xyxy(ann)
    return (b[:2] + b[2:]) / 2


def match_fits(coco, fits: Fits) -> tuple[dict[int, int], dict[str, Any]]:
    """({annotation id: fit row}, summary) for one pseudo-GT source over the annotations of ``coco``."""
    anns, imgs = coco.anns, coco.imgs
    why: dict[int, str] = {}
    claims: dict[int, list[tuple[float, int]]] = defaultdict(list)
    ok = fits.finite()
    for i in range(len(fits)):
        if not ok[i]:
            why[i] = "nan_params"
            continue
        aid = int(fits.annot_id[i])
        if aid >= 0:
            a = anns.get(aid)
            if a is None:
                why[i] = "no_such_annotation"
            elif fits.image_id[i] >= 0 and int(fits.image_id[i]) != int(a["image_id"]):
                why[i] = "image_mismatch"
            elif a["iscrowd"]:
                why[i] = "crowd_annotation"
            else:
                claims[aid].append((0.0, i))
            continue
        iid = int(fits.image_id[i])
        if iid not in imgs:
            why[i] = "no_such_image"
            continue
        cands = [a for a in coco.imgToAnns.get(iid, []) if not a["iscrowd"]]
        d = [float(np.linalg.norm(keypoint_centre(a) - fits.center[i])) for a in cands]
        if not d or min(d) > CENTRE_MAX_BOX * fits.box[i]:
            why[i] = "no_annotation_near"
            continue
        claims[int(cands[int(np.argmin(d))]["id"])].append((min(d), i))
    matched: dict[int, int] = {}
    for aid, cs in claims.items():
        cs.sort()
        matched[aid] = cs[0][1]
        for _, i in cs[1:]:
            why[i] = "duplicate"
    used = set(matched.values())
    summary = {
        "file": fits.file, "entries": len(fits), "matched": len(matched),
        "matched_by_annot_id": sum(1 for i in used if fits.annot_id[i] >= 0),
        "matched_by_centre": sum(1 for i in used if fits.annot_id[i] < 0),
        "unmatched": dict(sorted(Counter(why.values()).items())),
        "unmatched_examples": {r: [_name(fits, i) for i in sorted(k for k, v in why.items() if v == r)[:EXAMPLES]]
                               for r in sorted(set(why.values()))},
    }
    return matched, summary


def _name(fits: Fits, i: int) -> str:
    aid = f" annot {int(fits.annot_id[i])}" if fits.annot_id[i] >= 0 else ""
    return f"row {i}: {fits.imgname[i]}{aid}"
