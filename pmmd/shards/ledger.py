"""Rejects: what a converter did not write, and why. Merged into ``rejects.jsonl`` beside the shards."""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np


# How a rejected person stands in its image. 'ignore_box': in a written image, marked by an ignore region (and by
# unlabelled pixels where its body was rendered); 'not_in_image': no part of it is in the image, nothing to mark;
# 'image_rejected': its image was not written; 'unlocated': in the image but nowhere to mark (the converter rejects
# the image; never in a written one).
MARKS = ("ignore_box", "not_in_image", "image_rejected", "unlocated")
# What a converter does with an image holding a rejected person that is in it (``--rejected-persons``, recorded as
# the shard options' ``rejected_persons``): mark the person, or reject the image.
REJECTED_PERSONS = ("ignore", "drop-image")


@dataclass(frozen=True)
class Reject:
    """A source image (``person_id is None``) or one person of it that was not written.

    ``reason`` is a short code ('missing_image', 'reprojection', 'behind_camera', ...), ``message`` the details.
    For a rejected image, ``num_persons`` is how many persons it had that were not already rejected one by one,
    so that person totals reconcile (see docs/shard-format.md, "Counting rule").

    A person reject says how the person stands in its image (docs/shard-format.md, "Rejected persons"): ``mark``
    is one of :data:`MARKS` and ``box`` (xyxy, stored pixels) the ignore region it was given (``mark`` 'ignore_box':
    the written image's ``ignore_boxes`` hold exactly this box) or the box that locates it. An image reject has
    neither.
    """

    source: str
    reason: str
    message: str
    person_id: int | None = None
    num_persons: int = 0
    mark: str | None = None
    box: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.source, str) or not self.source:
            raise ValueError("Reject.source must be a non-empty str")
        if not isinstance(self.reason, str) or not self.reason or any(c.isspace() for c in self.reason):
            raise ValueError(f"Reject.reason must be a short code without spaces, got {self.reason!r}")
        if self.person_id is not None and self.num_persons != 0:
            raise ValueError("a person reject has num_persons = 0")
        if self.num_persons < 0:
            raise ValueError("Reject.num_persons must be >= 0")
        if self.mark is not None and (self.person_id is None or self.mark not in MARKS):
            raise ValueError(f"Reject.mark is for person rejects and one of {MARKS}, got {self.mark!r}")
        if self.box is not None:
            box = tuple(float(v) for v in self.box)
            if len(box) != 4 or not all(math.isfinite(v) for v in box):
                raise ValueError(f"Reject.box must be 4 finite numbers (xyxy), got {self.box!r}")
            object.__setattr__(self, "box", box)

    def to_dict(self) -> dict[str, Any]:
        """The ledger row: the fields above; ``mark`` and ``box`` only where set (person rejects)."""
        d = asdict(self)
        d["person_id"] = None if self.person_id is None else int(self.person_id)
        d["num_persons"] = int(self.num_persons)
        for k in ("mark", "box"):
            if d[k] is None:
                del d[k]
        if self.box is not None:
            d["box"] = list(self.box)
        return d


def input_folders(sources: dict[str, Any] | None) -> tuple[tuple[str, str], ...]:
    """(folder, label) of every input folder ``sources`` (:func:`pmmd.shards.describe_sources`) names: the dataset
    root ('--root') first, then each named folder list's ('the fits folder', ...)."""
    if not sources:
        return ()
    out = [(str(sources["root"]), "--root")] if sources.get("root") else []
    for name, folders in sorted((sources.get("folders") or {}).items()):
        out += [(str(f), f"the {name} folder") for f in folders]
    return tuple(out)


def relative_message(message: str, folders: Sequence[tuple[str, str]]) -> str:
    """``message`` with every path below one of ``folders`` ((folder, label) pairs, the root first: see
    :func:`input_folders`) written relative to that folder, and a folder named by itself replaced by its label.
    Readers name the files they were given (absolute: helpful in a one-line terminal error); a reject's message goes
    into the shards and the ledger, which must read the same wherever the dataset lies."""
    for folder, label in folders:
        folder = folder.rstrip(os.sep)
        if not folder:  # the file system's root: every absolute path would be rewritten
            continue
        # the folder where a path starts, then a separator (a path below it) or no further name character
        path = re.compile(rf"(?<![\w.~/\\-]){re.escape(folder)}(?:(?P<below>{re.escape(os.sep)})|(?!\w|[.-][\w.-]))")
        message = path.sub(lambda m: "" if m["below"] else label, message)
    return message


def ledger_line(row: dict[str, Any]) -> str:
    """One row of ``rejects.jsonl`` as written (the manifest's ``ledger_sha256`` is over these lines)."""
    return json.dumps(row, sort_keys=True, ensure_ascii=False) + "\n"


def write_ledger(path: str | Path, rows: Iterable[dict[str, Any]]) -> int:
    """Write ledger rows as JSON lines (``path`` is written whole; callers make it atomic). Returns the row count."""
    n = 0
    with open(path, "w", encoding="utf-8") as f:
        for row in rows:
            f.write(ledger_line(row))
            n += 1
    return n


def read_ledger(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a ``rejects.jsonl``: unit, source, person_id (None for a whole image), reason, message, num_persons."""
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def unmarked_persons(rows: Iterable[dict[str, Any]], written: Mapping[str, np.ndarray]) -> list[str]:
    """The rejected-persons rule over ledger rows (docs/shard-format.md, "Rejected persons"): one line per person
    reject of a written image (``written``: its source -> its (N, 4) ``ignore_boxes``) that is neither
    'not_in_image' nor an 'ignore_box' whose box the image's ignore regions hold."""
    out = []
    for r in rows:
        src, mark = r.get("source"), r.get("mark")
        if r.get("person_id") is None or src not in written or mark == "not_in_image":
            continue
        if mark == "ignore_box" and r.get("box") is not None:
            box = np.asarray(r["box"], np.float32).reshape(1, 4)
            if (np.asarray(written[src], np.float32).reshape(-1, 4) == box).all(1).any():
                continue
            out.append(f"{src}: person {r['person_id']} ({r.get('reason')}): its ignore box {list(r['box'])} is not "
                       "among the image's ignore_boxes")
        else:
            out.append(f"{src}: person {r['person_id']} ({r.get('reason')}) is rejected in a written image "
                       f"without a mark ({'mark ' + repr(mark) if mark else 'no mark recorded'})")
    return out
