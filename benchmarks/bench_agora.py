"""Speed of ``pmmd-prepare agora`` on 1280x720 input against decoding the same PNGs (issue 14, point 3).

Run: ``.venv/bin/python benchmarks/bench_agora.py [--images 48] [--reps 3] [--keep DIR] [--renderer zbuffer|raycast]``.
The input is the built-in sample's writer with more images (stand-in bodies, 5-9 persons per image, every camera
type), ``--images-per-unit`` 4 so that each worker runs several units. Each repetition times, in this order:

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
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as pmmd/__init__.py sets it (see there); before torch loads
sys.path.insert(0, str(Path(__file__).parent))

import cv2  # noqa: E402
from timing import conversion_times, min_median  # noqa: E402  (benchmarks/timing.py)

from pmmd.body.standin import standin_dir  # noqa: E402
from pmmd.cli.prepare import parse_args  # noqa: E402
from pmmd.converters import common as C  # noqa: E402
from pmmd.converters.agora import command as agora  # noqa: E402
from pmmd.converters.agora.sample import write_sample  # noqa: E402
from pmmd.shards import runner as R  # noqa: E402

CONFIGS = (("1 worker", 1, 1), ("1 worker, 2 threads", 1, 2), ("2 workers", 2, 1))


def _args(root: Path, out: Path, workers: int, threads: int, per_unit: int, renderer: str, context: str):
    return parse_args(["agora", "--root", str(root), "--smpl-dir", str(standin_dir()), "--out", str(out),
                       "--workers", str(workers), "--threads", str(threads), "--images-per-unit", str(per_unit),
                       "--no-progress", "--renderer", renderer, "--mp-context", context])


def _convert(args) -> tuple[float, float]:
    """(wall s, CPU s of this process) of one conversion into a fresh folder."""
    shutil.rmtree(args.out, ignore_errors=True)
    t0, c0 = time.perf_counter(), time.process_time()
    m = agora.convert(args)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    assert m is not None and m["selfcheck"]["reproj_error_px"]["max"] < 0.01
    return dt, dc


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--images-per-unit", type=int, default=4)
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
    units = {}

    def images_of(i: int) -> int:
        _, s, e = units[i].rsplit(":", 2)
        return int(e) - int(s)

    cv2.setNumThreads(1)
    warm = _args(root, tmp / "warm", 1, 1, a.images_per_unit, a.renderer, R.DEFAULT_MP_CONTEXT)
    job, _, _ = agora.build_job(warm)
    units.update(enumerate(agora.make_units(job, a.images_per_unit)))
    _convert(warm)  # imports, numba cache, body model of this process
    res: dict[str, dict[str, list]] = {name: {} for name, _, _ in CONFIGS}
    decode_ms, startups, stages = [], [], None
    for rep in range(a.reps):
        load0 = _load()
        t0 = time.perf_counter()
        for p in pngs:
            cv2.imread(p, cv2.IMREAD_COLOR)
        decode_ms.append(1000 * (time.perf_counter() - t0) / len(pngs))
        for name, workers, threads in CONFIGS:
            C.TIMES.clear()
            args = _args(root, tmp / "out", workers, threads, a.images_per_unit, a.renderer, R.DEFAULT_MP_CONTEXT)
            wall, cpu = _convert(args)
            ct = conversion_times(R.RUN_TIMES, images_of)
            r = res[name]
            for k, v in (("steady", ct["steady_per_s"]), ("wall", wall), ("cpu", cpu), ("startup", ct["startup_s"])):
                r.setdefault(k, []).append(v)
            if workers > 1:
                startups.append(ct["startup_s"])
            if rep == 0 and name == "1 worker":
                stages = dict(C.TIMES)
        s1 = res["1 worker"]["steady"][-1]
        print(f"rep {rep}: load {load0} -> {_load()}; PNG decode {decode_ms[-1]:.1f} ms; 1 worker "
              f"{1000 / s1:.1f} ms/image ({1000 / s1 / decode_ms[-1]:.2f}x decode); 1 worker 2 threads "
              f"{1000 / res['1 worker, 2 threads']['steady'][-1]:.1f} ms/image; 2 workers "
              f"{res['2 workers']['steady'][-1]:.2f} images/s ({res['2 workers']['steady'][-1] / s1:.2f}x 1 worker); "
              f"pool start-up {startups[-1]:.2f} s")
    spawn = None
    if not a.no_spawn:
        _convert(_args(root, tmp / "out", 2, 1, a.images_per_unit, a.renderer, "spawn"))
        spawn = conversion_times(R.RUN_TIMES, images_of)["startup_s"]
    shutil.rmtree(tmp / "out", ignore_errors=True)

    n = len(pngs)
    one, two, thr = res["1 worker"], res["2 workers"], res["1 worker, 2 threads"]
    per = lambda r: [1000 / s for s in r["steady"]]  # noqa: E731
    print(f"\nsummary over {a.reps} reps (min / median), {n} images, load now {_load()}:")
    print(f"  PNG decode (cv2.imread, 1 thread)      ms/image  {min_median(decode_ms)}")
    print(f"  1 worker, steady state                 ms/image  {min_median(per(one))}")
    print(f"  1 worker / PNG decode, same rep        ratio     "
          f"{min_median([p / d for p, d in zip(per(one), decode_ms)])}   (issue 14: <= 3.0)")
    print(f"  1 worker, end to end (+ merge)         ms/image  {min_median([1000 * w / n for w in one['wall']])}")
    print(f"  1 worker, 2 threads, steady state      ms/image  {min_median(per(thr))}; speed vs 1 thread "
          f"{min_median([t / o for t, o in zip(thr['steady'], one['steady'])])}; CPU per image vs 1 thread "
          f"{min_median([ct / co for ct, co in zip(thr['cpu'], one['cpu'])])}")
    print(f"  2 workers, steady state                images/s  {min_median(two['steady'])}")
    print(f"  2 workers / 1 worker, steady, same rep ratio     "
          f"{min_median([t / o for t, o in zip(two['steady'], one['steady'])])}   (issue 14: >= 1.8)")
    print(f"  2 workers / 1 worker, end to end       ratio     "
          f"{min_median([o / t for t, o in zip(two['wall'], one['wall'])])}")
    print(f"  pool start-up (forkserver, preloaded): first pool of the process {startups[0]:.2f} s (forkserver "
          f"start + imports, once per process); later pools {min_median(startups[1:]) if startups[1:] else '-'} s"
          + (f"; a spawn pool {spawn:.2f} s" if spawn is not None else ""))
    print("per-stage breakdown, 1 worker, rep 0 (ms per image):")
    for k, v in sorted((stages or {}).items(), key=lambda kv: -kv[1]):
        print(f"  {k:16s} {1000 * v / n:7.1f}")
    print(f"  {'other':16s} {1000 * (one['wall'][0] - sum((stages or {}).values())) / n:7.1f}   (camera math, "
          f"records, JPEG encode, HDF5 write, merge)")
    if not a.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
