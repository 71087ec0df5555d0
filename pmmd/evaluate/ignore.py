"""Ignore regions: detections no GT person took that lie on a person who is in the image but has no usable label.

COCO's crowd rule (pycocotools ``cocoeval.py`` ``COCOeval.computeIoU`` / ``evaluateImg`` with ``mask.py`` ``iou``
and its ``iscrowd`` flag): a detection is compared with a crowd region by the area of their intersection over
the *detection's* area, and a detection that lands on such a region is ignored, neither a true nor a false
positive. pmmd applies that rule after either matcher has run, to the detections it left unmatched:

* regions of an image (stored pixels, xyxy, unclipped): the record's ``ignore_boxes`` (crowds, persons without a
  usable label, persons a converter rejected), the whole-body boxes of GT persons the protocol does not count
  (no SMPL or translation GT, or not ``is_valid``), and the unlabelled pixels (instance id 255: bodies in the
  image that are not among the written persons);
* coverage of a detection box by a box region = area(detection box & region) / area(detection box); by the
  unlabelled pixels = the same with the region taken as the tight box of the unlabelled pixels that overlap the
  detection box (pixel (r, c) covers [c, c+1) x [r, r+1)), so a body cut in two by an occluder is one region;
  pixels speak only for the image, so there the detection box is first clipped to the image;
* a detection is ignored where its largest coverage is >= the threshold (default 0.5, the loosest IoU threshold
  of COCO's AP); any number of detections may be ignored on one region, as on COCO's crowds. Areas are
  continuous (no "+1 pixel"); a detection box that is not finite (a point behind the camera) or has no area is
  never ignored.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pmmd.record import INSTANCE_UNLABELLED, ignore_boxes

IGNORE_THRESH = 0.5


def box_area(boxes: np.ndarray) -> np.ndarray:
    """(N,) continuous areas of (N, 4) xyxy boxes; 0 for an empty or non-finite box."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    area = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    return np.where(np.isfinite(area), area, 0.0)


def coverage(det: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """(D, R) area of (D, 4) detection boxes inside (R, 4) region boxes over the detection's area (COCO's
    ``iscrowd`` IoU); 0 where the detection box has no area or is not finite."""
    d = np.asarray(det, np.float64).reshape(-1, 1, 4)
    g = np.asarray(regions, np.float64).reshape(1, -1, 4)
    lo, hi = np.maximum(d[..., :2], g[..., :2]), np.minimum(d[..., 2:], g[..., 2:])
    inter = np.clip(hi - lo, 0, None).prod(-1)
    area = box_area(d.reshape(-1, 4))[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(area > 0, inter / np.where(area > 0, area, 1.0), 0.0)
    return np.where(np.isfinite(out), out, 0.0)


def unlabelled_box(det: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(4,) xyxy tight box of the ``mask`` (H, W) pixels that overlap the detection box ``det`` (4,); NaN if none."""
    d = np.asarray(det, np.float64)
    h, w = mask.shape
    if not np.isfinite(d).all():
        return np.full(4, np.nan)
    c0, r0 = max(int(np.floor(d[0])), 0), max(int(np.floor(d[1])), 0)
    c1, r1 = min(int(np.ceil(d[2])), w), min(int(np.ceil(d[3])), h)
    sub = mask[r0:r1, c0:c1] if c1 > c0 and r1 > r0 else np.zeros((0, 0), bool)
    rows, cols = np.flatnonzero(sub.any(1)), np.flatnonzero(sub.any(0))
    if not len(rows):
        return np.full(4, np.nan)
    return np.array([c0 + cols[0], r0 + rows[0], c0 + cols[-1] + 1, r0 + rows[-1] + 1], np.float64)


def ignore_regions(rec: dict[str, Any], counted: np.ndarray) -> np.ndarray:
    """(R, 4) float64 box regions of one record: its ``ignore_boxes`` and the finite ``bbox_body`` of the GT
    persons not ``counted`` (P,) bool."""
    own = ignore_boxes(rec).astype(np.float64)
    if "bbox_body" not in rec:
        return own
    body = np.asarray(rec["bbox_body"], np.float64).reshape(-1, 4)[~np.asarray(counted, bool)]
    return np.concatenate([own, body[np.isfinite(body).all(1)]])


def unlabelled_mask(rec: dict[str, Any]) -> np.ndarray | None:
    """(H, W) bool of the record's instance id 255, None where it has none; the maps of a ``maps="lazy"`` record
    are decoded only if ``unlabelled_pixels`` does not say 0 (-1: an older shard, unknown)."""
    if int(rec.get("unlabelled_pixels", -1)) == 0:
        return None
    if "instance" in rec:
        instance = rec["instance"]
    elif "read_maps" in rec:
        instance = rec["read_maps"]()[1]
    else:
        return None
    mask = np.asarray(instance) == INSTANCE_UNLABELLED
    return mask if mask.any() else None


def unlabelled_coverage(det: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(D,) coverage of detection boxes (D, 4) by the unlabelled pixels ``mask`` (H, W): each box clipped to the
    image (pixels speak only for the image) and compared with :func:`unlabelled_box` as a region."""
    h, w = mask.shape
    det = np.asarray(det, np.float64).reshape(-1, 4)
    inside = np.clip(det, 0, [w, h, w, h])
    return np.array([coverage(d, unlabelled_box(d, mask))[0, 0] for d in inside]).reshape(-1)


def on_ignore_region(det: np.ndarray, regions: np.ndarray, mask: np.ndarray | None,
                     thresh: float = IGNORE_THRESH) -> np.ndarray:
    """(D,) bool: detection boxes (D, 4) whose coverage by a box region (R, 4) or by the unlabelled pixels
    ``mask`` (H, W) (None: none) is >= ``thresh``."""
    det = np.asarray(det, np.float64).reshape(-1, 4)
    best = coverage(det, regions).max(1, initial=0.0)
    if mask is not None:
        best = np.maximum(best, unlabelled_coverage(det, mask))
    return best >= thresh
