"""The rejected-persons rule: every person of a written image is a labelled person or a marked region
(docs/shard-format.md, "Rejected persons").

A rejected person that is in the image gets an ignore box from whatever locates it (the union of its mesh's box
where it can be posed, its confident 2D joints' box and the dataset's own box) and unlabelled pixels (instance 255):
its rendered silhouette where its mesh is trusted, else the background pixels of its ignore box. A person that is in
the image but cannot be located makes the image a reject; ``--rejected-persons drop-image`` rejects every image
holding a rejected person instead of marking it. :func:`marked_reject` decides a person's mark, :func:`apply_marks`
writes the marks into the record, :func:`finish_image` makes what a converter yields for the image.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from pmmd.converters.arguments import DEFAULT_REJECTED_PERSONS
from pmmd.geometry.projection import on_canvas
from pmmd.record import INSTANCE_UNLABELLED, ignore_boxes, num_persons
from pmmd.shards import Reject
from pmmd.shards.ledger import REJECTED_PERSONS


def label_options(policy: str) -> dict[str, Any]:
    """The manifest's record of the rejected-persons rule (``ShardSpec.options``; ``pmmd-inspect --verify`` reads
    ``rejected_persons``)."""
    if policy not in REJECTED_PERSONS:
        raise ValueError(f"--rejected-persons must be one of {', '.join(REJECTED_PERSONS)}, got {policy!r}")
    return dict(rejected_persons=policy, rejected_persons_rule=(
        "a rejected person in a written image is an ignore box (union of its mesh box, confident 2D joints' box "
        "and dataset box) with unlabelled pixels (its silhouette where its mesh is trusted, else its box's "
        "background); an unlocatable one rejects the image" if policy == "ignore" else
        "an image holding a rejected person that is in the image is rejected ('rejected_person')"))


def union_box(*boxes: np.ndarray | None) -> np.ndarray | None:
    """float32 xyxy box around every finite box of ``boxes`` ((4,) each, None / NaN rows left out), or None."""
    ok = [np.asarray(b, np.float64) for b in boxes if b is not None and np.isfinite(b).all()]
    if not ok:
        return None
    b = np.stack(ok)
    return np.concatenate([b[:, :2].min(0), b[:, 2:].max(0)]).astype(np.float32)


def marked_reject(source: str, person_id: int, reason: tuple[str, str], box: np.ndarray | None,
                  image_size: tuple[int, int], seen_outside: bool = False) -> Reject:
    """The Reject of a person, with its mark: 'ignore_box' with ``box`` (the region :func:`apply_marks` adds to the
    image's ``ignore_boxes``) where ``box`` covers part of the image; 'not_in_image' where it misses the closed image
    rectangle, or where there is no box and ``seen_outside`` (its body was posed and no pixel of the image sees it);
    else 'unlocated' (no box, or a box of no area in the image, e.g. one 2D joint: nothing to mark it by)."""
    code, message = reason
    b = None if box is None or not np.isfinite(box).all() else np.asarray(box, np.float32)
    h, w = image_size
    if b is None:
        mark = "not_in_image" if seen_outside else "unlocated"
    elif on_canvas(b, image_size)[0]:
        mark = "ignore_box"
    elif b[0] <= w and b[2] >= 0 and b[1] <= h and b[3] >= 0 and (b[2] <= b[0] or b[3] <= b[1]):
        mark = "unlocated"  # a point or a line in the image: a person is there, but the box covers no pixel
    else:
        mark = "not_in_image"
    return Reject(source, code, message, person_id=int(person_id), mark=mark,
                  box=None if b is None else tuple(float(v) for v in b))


def mark_unlabelled(instance: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Background pixels whose centres lie in any of ``boxes`` (xyxy) set to INSTANCE_UNLABELLED."""
    h, w = instance.shape
    out = instance.copy()
    for x0, y0, x1, y1 in np.asarray(boxes, float).reshape(-1, 4):
        c0, c1 = max(0, int(np.ceil(x0 - 0.5))), min(w, int(np.ceil(x1 - 0.5)))
        r0, r1 = max(0, int(np.ceil(y0 - 0.5))), min(h, int(np.ceil(y1 - 0.5)))
        if c1 > c0 and r1 > r0:
            win = out[r0:r1, c0:c1]
            win[win == 0] = INSTANCE_UNLABELLED
    return out


def apply_marks(record: dict[str, Any], rejects: list[Reject], fill: list[bool]) -> None:
    """Add the ignore box of every 'ignore_box' reject of ``rejects`` to ``record['ignore_boxes']`` and, where
    ``fill`` says so (no trusted silhouette of the person was rendered), set its box's background pixels to
    INSTANCE_UNLABELLED."""
    marked = [(r, f) for r, f in zip(rejects, fill) if r.mark == "ignore_box"]
    if not marked:
        return
    boxes = np.array([r.box for r, _ in marked], np.float32).reshape(-1, 4)
    record["ignore_boxes"] = np.concatenate([ignore_boxes(record), boxes])
    filled = boxes[[f for _, f in marked]]
    if len(filled):
        record["instance"] = mark_unlabelled(record["instance"], filled)


def finish_image(record: dict[str, Any], rejects: list[Reject], policy: str = DEFAULT_REJECTED_PERSONS
                 ) -> list[dict[str, Any] | Reject]:
    """What a converter yields for one image: ``[record, *rejects]``, or, where a rejected person of it is in the
    image but 'unlocated', or is marked and ``policy`` is 'drop-image', the image's Reject ('unlocated_person' /
    'rejected_person', counting the record's persons) and the person rejects (their ignore marks turned into
    'image_rejected')."""
    inside = [r for r in rejects if r.mark in ("ignore_box", "unlocated")]
    lost = [r for r in inside if r.mark == "unlocated"]
    if not lost and not (policy == "drop-image" and inside):
        return [record, *rejects]
    first = (lost or inside)[0]
    code, why = (("unlocated_person", "is in the image but has no 2D joints, box or posable body to mark it by")
                 if lost else ("rejected_person", "is in the image and --rejected-persons is drop-image"))
    image_reject = Reject(record["source"], code, f"person {first.person_id} ({first.reason}) {why}",
                          num_persons=num_persons(record))
    return [image_reject, *(replace(r, mark="image_rejected", box=None) if r.mark == "ignore_box" else r
                            for r in rejects)]
