"""How long pool workers outlive their converting process after its SIGKILL (docs/reliability.md).

    .venv/bin/python benchmarks/bench_worker_exit.py [--reps 3] [--hold 3] [--methods forkserver fork spawn]
        [--busy 0]

A child process runs ``run_conversion`` with 2 workers whose units wait ``--hold`` seconds per record, either in one
C call that keeps the GIL (libc ``usleep`` through ``ctypes.PyDLL``, as a big ``json.loads`` or unpickling does) or
in ``time.sleep`` (which lets go of it). Once both workers are inside the wait the child is killed with SIGKILL, and
the time until both workers are gone is measured (their pids are in their temporary files' names). Bound: the hold
itself, which is how long a worker that only notices between bytecodes lives on; every figure is printed as a
ratio to it, with the load average. ``--busy N`` adds N processes spinning on the CPU for the whole run (load
without a GIL-holding call).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _records(unit: str):
    from pmmd.shards.synthetic import synthetic_record

    rng = np.random.default_rng(int(unit.split("-")[1]))
    for i in range(3):
        yield synthetic_record(rng, 48, 64, 1, num_joints2d=5, num_joints3d=4, source=f"{unit}/img{i}.jpg")


def gil_unit(unit: str):
    """Records, each after one C call of ``PMMD_BENCH_HOLD`` seconds that keeps the GIL."""
    import ctypes

    usleep = ctypes.PyDLL(None).usleep
    for rec in _records(unit):
        usleep(int(float(os.environ["PMMD_BENCH_HOLD"]) * 1e6))
        yield rec


def sleep_unit(unit: str):
    """Records, each after ``PMMD_BENCH_HOLD`` seconds of ``time.sleep`` (the GIL free meanwhile)."""
    for rec in _records(unit):
        time.sleep(float(os.environ["PMMD_BENCH_HOLD"]))
        yield rec


def child(out: str, unit: str, method: str) -> None:
    """The converting process: 4 units of 3 records, 2 workers."""
    from pmmd.shards import ShardSpec, run_conversion

    spec = ShardSpec("synthetic", "train", "bench_j5", "bench_j4", 5, 4, max_long_side=128)
    run_conversion([f"unit-{k}" for k in range(4)], globals()[unit], out, spec, workers=2, mp_context=method,
                   progress=False)


def _alive(pid: int) -> bool:
    from pmmd.locks import pid_alive

    return pid_alive(pid)


def one(out: Path, unit: str, method: str, hold: float) -> float:
    """Seconds from the SIGKILL of the converting process until both of its workers are gone."""
    code = f"import sys; sys.path.insert(0, {str(HERE)!r}); import bench_worker_exit as B; " \
           f"B.child({str(out)!r}, {unit!r}, {method!r})"
    env = {**os.environ, "PMMD_BENCH_HOLD": str(hold),
           "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        t0 = time.monotonic()
        while len(list(out.glob(".shard-*.h5.tmp"))) < 2:
            if proc.poll() is not None or time.monotonic() - t0 > 120:
                raise RuntimeError("the converting process ended before both workers started")
            time.sleep(0.01)
        workers = [int(t.name.rsplit("-", 1)[1].split(".")[0]) for t in out.glob(".shard-*.h5.tmp")]
        time.sleep(min(0.5, hold / 4))  # both inside the wait, which starts right after the temporary file
        os.kill(proc.pid, signal.SIGKILL)
        t = time.monotonic()
        proc.wait()
        while any(_alive(w) for w in workers) and time.monotonic() - t < 10 * hold + 10:
            time.sleep(0.005)
        return time.monotonic() - t
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--hold", type=float, default=3.0, help="seconds of each wait (the bound)")
    ap.add_argument("--methods", nargs="+", default=["forkserver", "fork", "spawn"])
    ap.add_argument("--busy", type=int, default=0, help="processes spinning on the CPU meanwhile")
    args = ap.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        measure(args)
    finally:
        for b in busy:
            b.kill()
            b.wait()


def measure(args: argparse.Namespace) -> None:
    for method in args.methods:
        for unit in ("gil_unit", "sleep_unit"):
            times = []
            for _ in range(args.reps):
                with tempfile.TemporaryDirectory() as d:
                    times.append(one(Path(d) / "out", unit, method, args.hold))
            what = "a C call keeping the GIL" if unit == "gil_unit" else "time.sleep"
            print(f"{method:10s} workers in {what:24s}: gone {min(times):.2f} / {np.median(times):.2f} / "
                  f"{max(times):.2f} s (min / median / max of {args.reps}) after the SIGKILL; ratio to the "
                  f"{args.hold:g} s hold {min(times) / args.hold:.3f} / {np.median(times) / args.hold:.3f} / "
                  f"{max(times) / args.hold:.3f}")
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
