"""Run logs: a JSON-lines file always (``log.jsonl``), TensorBoard scalars and images when ``tensorboard`` is
importable, and a tqdm progress bar with samples/s and ETA on the main rank."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    return v


def _ends_a_line(path: Path) -> bool:
    with open(path, "rb") as f:
        f.seek(-1, os.SEEK_END)
        return f.read(1) == b"\n"


class RunLogger:
    """Scalars to ``log.jsonl`` (+ TensorBoard), images to TensorBoard, progress to the terminal (main rank only).

    A write that fails (a full disk, an I/O error) raises nothing here: the first such error is kept in
    :attr:`failed` (the file and the OSError) and nothing more is written; the trainer stops on it at the next step
    boundary, every rank together.
    """

    def __init__(self, out_dir: str | os.PathLike, *, enabled: bool = True, tensorboard: bool = True,
                 progress: bool = True, total_steps: int = 0, initial_step: int = 0) -> None:
        self.enabled = enabled
        self.out_dir = Path(out_dir)
        self.jsonl = None
        self.writer = None
        self.bar = None
        self.failed: tuple[Path, OSError] | None = None
        if not enabled:
            return
        path = self.out_dir / "log.jsonl"
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.jsonl = open(path, "a", buffering=1)
            if self.jsonl.tell() and not _ends_a_line(path):  # a line cut short by a failed write stays apart
                self.jsonl.write("\n")
        except OSError as e:
            self.failed = (path, e)
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                print("pmmd-train: tensorboard is not installed; logging to log.jsonl only", file=sys.stderr)
            else:
                self.writer = SummaryWriter(str(self.out_dir / "tensorboard"), purge_step=initial_step or None)
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=total_steps, initial=initial_step, unit="step", dynamic_ncols=True,
                            file=sys.stderr)

    def _line(self, rec: dict[str, Any]) -> None:
        """One record to ``log.jsonl`` (line-buffered: written through at once), unless a write failed before."""
        if self.jsonl and not self.failed:
            try:
                self.jsonl.write(json.dumps(rec) + "\n")
            except OSError as e:
                self.failed = (self.out_dir / "log.jsonl", e)

    def _tensorboard(self, fn, *args: Any, **kw: Any) -> None:
        if self.writer and not self.failed:
            try:
                fn(*args, **kw)
            except OSError as e:
                self.failed = (self.out_dir / "tensorboard", e)

    def event(self, kind: str, **fields: Any) -> None:
        """A non-scalar record (start, resume, checkpoint, stop reason) in the JSON-lines log."""
        self._line({"event": kind, "time": time.time(), **{k: _jsonable(v) for k, v in fields.items()}})

    def scalars(self, step: int, values: dict[str, Any], prefix: str = "train") -> None:
        if not self.enabled:
            return
        self._line({"step": step, "time": time.time(), **{f"{prefix}/{k}": _jsonable(v) for k, v in values.items()}})
        if self.writer:
            for k, v in values.items():
                v = _jsonable(v)
                if isinstance(v, (int, float)):
                    self._tensorboard(self.writer.add_scalar, f"{prefix}/{k}", v, step)

    def image(self, tag: str, image: np.ndarray, step: int) -> None:
        """(H, W, 3) uint8 image to TensorBoard (nothing without it)."""
        if self.writer:
            self._tensorboard(self.writer.add_image, tag, np.ascontiguousarray(image), step, dataformats="HWC")

    def progress(self, n: int = 1, **postfix: Any) -> None:
        if self.bar:
            if postfix:
                self.bar.set_postfix({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in postfix.items()},
                                     refresh=False)
            self.bar.update(n)

    def status(self, text: str | None) -> None:
        """What the run does between steps (``validation 3/32``) in front of the bar; None clears it."""
        if self.bar:
            self.bar.set_description_str(text or "", refresh=True)

    def note(self, line: str) -> None:
        """One ``pmmd-train: ...`` line on the terminal (above the bar, or alone without one); main rank only."""
        if not self.enabled:
            return
        if self.bar:
            self.bar.write(f"pmmd-train: {line}", file=sys.stderr)
        else:
            print(f"pmmd-train: {line}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar:
            self.bar.close()
        for f, name in ((self.writer, "tensorboard"), (self.jsonl, "log.jsonl")):
            if f:
                try:
                    f.close()
                except OSError as e:
                    self.failed = self.failed or (self.out_dir / name, e)
        self.bar = self.writer = self.jsonl = None


def _number(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)  # log.jsonl holds non-finite values as text


def run_summary(out_dir: str | os.PathLike) -> list[str]:
    """The end-of-run lines of a run folder, from its ``log.jsonl`` (a resumed run's included): the steps, the best
    step with its validation metrics (``val/loss`` and the evaluation metrics, not each loss term), and where
    ``best.pt`` / ``final.pt`` are. A line cut short (by a full disk) is passed over."""
    out = Path(out_dir)
    recs = []
    for s in (out / "log.jsonl").read_text().splitlines():
        try:
            recs.append(json.loads(s))
        except ValueError:
            continue
    events = [r for r in recs if "event" in r]
    steps = next((e["step"] for e in reversed(events) if e["event"] == "finished"), None)
    best = next((e for e in reversed(events) if e["event"] == "best"), None)
    lines = [f"finished after {steps} steps"]
    ck = out / "checkpoints"
    if best is None:
        lines.append("no validation chose a best checkpoint (give --val NAME=SHARDS_DIR)")
        where = f"weights: {ck / 'final.pt'} (step {steps})"
    else:
        val = {}
        for r in recs:
            if r.get("step") == best["step"] and "event" not in r:
                val.update({k[4:]: v for k, v in r.items() if k.startswith("val/") and not k.startswith("val/loss_")})
        shown = ", ".join(f"{k} {_number(v)}" for k, v in val.items())
        lines.append(f"best step {best['step']} ({best['metric']} {_number(best['value'])}): {shown}")
        where = f"weights: {ck / 'best.pt'} (step {best['step']}), {ck / 'final.pt'} (step {steps})"
    lines.append(f"{where}; `pmmd-train export {out} --out WEIGHTS.pt` writes the best (else final) weights alone")
    return lines
