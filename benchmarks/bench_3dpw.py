"""Speed of ``pmmd-prepare 3dpw`` against decoding the same JPEGs, on a synthetic 3DPW-format set (stand-in bodies,
NOT SMPL); recorded figures: docs/performance.md.

Run: ``.venv/bin/python benchmarks/bench_3dpw.py [--frames 192] [--size 1920x1080] [--reps 3] [--keep DIR]``. Writes 2
sequences x ``--frames`` frames (two actors each, 3DPW's portrait size by default, stored at long side 1280),
``--frames-per-unit`` 64 (6 units: each of 2 workers runs 3, and its steady state is its last 2 = 128 frames; a
unit's fixed costs, closing its shard and reading its sequence file, are spread over its frames as in a real
conversion, whose default unit is 500 frames), and times, per rep, JPEG decode alone (``cv2.imread``, one thread:
the bound), then ``--workers 1`` (in-process, one thread, the default), ``--workers 1 --threads 2`` and
``--workers 2`` (forkserver pool, one thread per worker). Targets: ``--workers 1`` at most 3.0x the decode time,
``--workers 2`` at least 1.8x ``--workers 1``.
Steady state, pool start-up and worker warm-up as in bench_agora.py (benchmarks/timing.py); lines end with
"min / median" over the reps. The machine is shared: the load average is printed with each rep.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as pmmd/__init__.py sets it (see there); before torch loads

import cv2  # noqa: E402
from timing import compare_workers, time_shard_writer  # noqa: E402  (benchmarks/timing.py)

from pmmd.body import standin_dir  # noqa: E402
from pmmd.converters.arguments import DEFAULT_MAX_LONG_SIDE
from pmmd.converters.timers import TIMES
from pmmd.converters.pw3d.arguments import add_arguments
from pmmd.converters.pw3d import command as pw3d  # noqa: E402
from pmmd.converters.pw3d.sample import SampleSequence, write_sample  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=192, help="frames per sequence (2 sequences)")
    ap.add_argument("--size", default="1920x1080", help="image H x W (default: 3DPW's portrait 1920x1080)")
    ap.add_argument("--frames-per-unit", type=int, default=64,
                    help="frames per work unit (the converter's default is 500; 64 leaves each of 2 workers 3 units, "
                         "the first of which is its warm-up)")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--keep", help="folder to keep the synthetic input in (default: a temp folder)")
    ap.add_argument("--no-spawn", action="store_true", help="skip the spawn pool start-up comparison")
    a = ap.parse_args()
    h, w = (int(v) for v in a.size.lower().split("x"))
    tmp = Path(a.keep or tempfile.mkdtemp(prefix="bench3dpw-"))
    root = tmp / f"data{a.frames}-{h}x{w}"
    seqs = tuple(SampleSequence("train", f"bench_sequence_{i:02d}", (h, w), a.frames, ("m", "f"),
                                campose_invalid=((1, 3),)) for i in range(2))
    t0 = time.perf_counter()
    if not (root / "imageFiles").is_dir():
        write_sample(root, sequences=seqs)
    jpegs = sorted(str(p) for p in (root / "imageFiles").rglob("*.jpg"))
    print(f"input: 2 sequences x {a.frames} frames, {h}x{w}, 2 actors, ready in {time.perf_counter() - t0:.1f} s; "
          f"stored at long side {DEFAULT_MAX_LONG_SIDE}; {a.frames_per_unit} frames per unit; {os.cpu_count()} cores")
    cv2.setNumThreads(1)

    def args(workers: int, threads: int, context: str) -> argparse.Namespace:
        p = argparse.ArgumentParser()
        add_arguments(p)
        return p.parse_args(["--root", str(root), "--split", "train", "--out", str(tmp / "out"), "--smpl-dir",
                             str(standin_dir()), "--workers", str(workers), "--threads", str(threads),
                             "--frames-per-unit", str(a.frames_per_unit), "--no-progress", "--mp-context", context])

    def convert(workers: int, threads: int, context: str) -> None:
        shutil.rmtree(tmp / "out", ignore_errors=True)
        assert pw3d.convert(args(workers, threads, context)) is not None

    units = pw3d.list_units(root, "train", a.frames_per_unit)

    def decode_ms() -> float:
        t = time.perf_counter()
        for p in jpegs:
            cv2.imread(p, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        return 1000 * (time.perf_counter() - t) / len(jpegs)

    convert(1, 1, "spawn")  # warm-up: imports, numba cache, body models of this process
    compare_workers(convert, lambda i: units[i][2] - units[i][1], decode_ms, a.reps, "frame", spawn=not a.no_spawn)
    time_shard_writer()
    TIMES.clear()
    t0 = time.perf_counter()
    convert(1, 1, "spawn")
    total, n = time.perf_counter() - t0, len(jpegs)
    stages = ", ".join(f"{k} {v / n * 1000:.1f}" for k, v in sorted(TIMES.items(), key=lambda kv: -kv[1]))
    other = (total - sum(TIMES.values())) / n * 1000
    print(f"per-stage breakdown, 1 worker, ms per frame: {stages}; other {other:.1f}")
    if not a.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
