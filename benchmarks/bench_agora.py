"""Speed of ``pmmd-prepare agora`` on 1280x720 input against decoding the same PNGs (docs/performance.md).

Run: ``.venv/bin/python benchmarks/bench_agora.py [--images 96] [--reps 3] [--keep DIR] [--renderer zbuffer|raycast]``.
The input is the built-in sample's writer with more images (stand-in bodies, 5-9 persons per image, every camera
type; written once into ``--keep``), ``--images-per-unit`` 8 (the default is 64) so that each of 2 workers runs six
units. Each repetition times, in this order:

- PNG decode alone (``cv2.imread``, one thread): the bound every ratio is taken against, measured in the same rep;
- ``--workers 1`` (in-process, one thread, the default), ``--workers 1 --threads 2``, and ``--workers 2`` (a pool
  started from the forkserver, one thread per worker).

Steady state (``pmmd.shards.runner.RUN_TIMES``, benchmarks/timing.py): per worker, the images of its units after
its first over the time from the end of its first unit to the end of its last, summed over workers; so neither
the pool's start-up nor each worker's first unit (body model load, numba cache) nor the merge is in it. Pool
start-up is printed on its own: the first pool of the process (forkserver start + preloaded imports, paid once
per process), the later ones (a fork per worker), and a ``spawn`` pool for comparison. End-to-end figures include
everything. Lines end with "min / median" over the reps. The machine is shared: the load average is printed with
each rep; compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as pmmd/__init__.py sets it (see there); before torch loads

import cv2  # noqa: E402
from timing import compare_workers, time_shard_writer  # noqa: E402  (benchmarks/timing.py)

from pmmd.body.standin import standin_dir  # noqa: E402
from pmmd.cli.prepare import parse_args  # noqa: E402
from pmmd.converters.timers import TIMES
from pmmd.converters.agora import command as agora  # noqa: E402
from pmmd.converters.agora.sample import write_sample  # noqa: E402


def _args(root: Path, out: Path, workers: int, threads: int, per_unit: int, renderer: str, context: str):
    return parse_args(["agora", "--root", str(root), "--smpl-dir", str(standin_dir()), "--out", str(out),
                       "--workers", str(workers), "--threads", str(threads), "--images-per-unit", str(per_unit),
                       "--no-progress", "--renderer", renderer, "--mp-context", context])


def _convert(args) -> None:
    shutil.rmtree(args.out, ignore_errors=True)
    m = agora.convert(args)
    assert m is not None and m["selfcheck"]["reproj_error_px"]["max"] < 0.01


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=96)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--images-per-unit", type=int, default=8)
    ap.add_argument("--keep", help="folder to keep the synthetic input in (default: a temp folder)")
    ap.add_argument("--renderer", default="zbuffer", choices=("zbuffer", "raycast"))
    ap.add_argument("--no-spawn", action="store_true", help="skip the spawn pool start-up comparison")
    a = ap.parse_args()
    tmp = Path(a.keep or tempfile.mkdtemp(prefix="bench-agora-"))
    root = tmp / f"data{a.images}"
    t0 = time.perf_counter()
    if not (root / "images").is_dir():
        write_sample(root, num_images=a.images, images_per_dataframe=8)
    pngs = sorted(glob.glob(str(root / "images" / "train" / "*.png")))
    print(f"input: {len(pngs)} images 1280x720 ready in {time.perf_counter() - t0:.1f} s under {root}; "
          f"renderer {a.renderer}; {a.images_per_unit} images per unit; {os.cpu_count()} cores")
    cv2.setNumThreads(1)
    args = lambda w, t, ctx: _args(root, tmp / "out", w, t, a.images_per_unit, a.renderer, ctx)  # noqa: E731
    job, _, _ = agora.build_job(args(1, 1, "spawn"))
    units = agora.make_units(job, a.images_per_unit)

    def images_of(i: int) -> int:
        _, s, e = units[i].rsplit(":", 2)
        return int(e) - int(s)

    def decode_ms() -> float:
        t = time.perf_counter()
        for p in pngs:
            cv2.imread(p, cv2.IMREAD_COLOR)
        return 1000 * (time.perf_counter() - t) / len(pngs)

    _convert(args(1, 1, "spawn"))  # warm-up: imports, numba cache, body model of this process
    compare_workers(lambda w, t, ctx: _convert(args(w, t, ctx)), images_of, decode_ms, a.reps, "image",
                    spawn=not a.no_spawn)
    time_shard_writer()
    TIMES.clear()
    t0 = time.perf_counter()
    _convert(args(1, 1, "spawn"))
    total = time.perf_counter() - t0
    n = len(pngs)
    print("per-stage breakdown, 1 worker, one more run (ms per image):")
    for k, v in sorted(TIMES.items(), key=lambda kv: -kv[1]):
        print(f"  {k:16s} {1000 * v / n:7.1f}")
    print(f"  {'other':16s} {1000 * (total - sum(TIMES.values())) / n:7.1f}   (fit-to-camera math, records, "
          f"self-checks, merge)")
    if not a.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
