"""Speed of ``pmmd-prepare 3dpw`` on a synthetic 3DPW-format set (stand-in bodies, NOT SMPL).

Run: ``.venv/bin/python benchmarks/bench_3dpw.py [--frames 30] [--size 1920x1080] [--reps 2]``. Writes 2 sequences
x ``--frames`` frames (two actors each, 3DPW's portrait size by default, one unit per sequence) with pmmd's sample
writer, then times, each in a fresh process as a user would run it:

- the whole conversion (imports, unit listing, conversion with its self-checks, merge) with ``--workers 1`` and ``2``;
- the start-up alone (imports + loading the male and female body models), to give steady-state frames/s;
- decoding the same JPEGs alone (cv2.imread, one process), and the ratio decode / convert.

It also prints the per-stage milliseconds per frame of one in-process run. Timings move by about +-30 % between
runs on a shared 2-core machine; compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from timing import wall  # benchmarks/timing.py (scripts run from this folder)

_CONVERT = """
import sys
from pmmd.converters.pw3d import command as pw3d
if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(); pw3d.add_arguments(ap)
    sys.exit(pw3d.run(ap.parse_args(sys.argv[1:])))
"""
_STARTUP = """
from pmmd.body import standin_dir
from pmmd.converters import common as C
from pmmd.converters.pw3d import command as pw3d
for g in ("male", "female"):
    C.cached_body_model(standin_dir(), g)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=30, help="frames per sequence (2 sequences)")
    ap.add_argument("--size", default="1920x1080", help="image H x W (default: 3DPW's portrait 1920x1080)")
    ap.add_argument("--reps", type=int, default=2, help="repetitions of each timing (median reported)")
    args = ap.parse_args()
    h, w = (int(v) for v in args.size.lower().split("x"))

    import cv2

    from pmmd.body import standin_dir
    from pmmd.converters import common as C
    from pmmd.converters.pw3d import command as pw3d
    from pmmd.converters.pw3d.sample import SampleSequence, write_sample

    tmp = Path(tempfile.mkdtemp(prefix="bench3dpw-"))
    seqs = tuple(SampleSequence("train", f"bench_sequence_{i:02d}", (h, w), args.frames, ("m", "f"),
                                campose_invalid=((1, 3),)) for i in range(2))
    t0 = time.perf_counter()
    root = write_sample(tmp / "data", sequences=seqs)
    jpegs = sorted((root / "imageFiles").rglob("*.jpg"))
    n = len(jpegs)
    print(f"synthetic set: 2 sequences x {args.frames} frames, {h}x{w}, 2 actors; written in "
          f"{time.perf_counter() - t0:.1f} s; stored at long side {C.DEFAULT_MAX_LONG_SIDE}")

    t0 = time.perf_counter()
    for p in jpegs:
        cv2.imread(str(p), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    decode_fps = n / (time.perf_counter() - t0)
    print(f"decode only (cv2.imread, 1 process): {decode_fps:7.1f} frames/s")

    script = tmp / "convert.py"
    script.write_text(_CONVERT)
    startup = statistics.median(wall([sys.executable, "-c", _STARTUP]) for _ in range(args.reps))
    print(f"start-up (imports + male/female models), fresh process: {startup:.1f} s")
    for workers in (1, 2):
        times = []
        for r in range(args.reps):
            out = tmp / f"out{workers}-{r}"
            times.append(wall([sys.executable, str(script), "--root", str(root), "--split", "train", "--out",
                                str(out), "--smpl-dir", str(standin_dir()), "--workers", str(workers),
                                "--frames-per-unit", str(args.frames), "--no-progress"]))
        dt = statistics.median(times)
        fps, steady = n / dt, n / max(dt - startup, 1e-9)
        print(f"convert --workers {workers}: {fps:6.2f} frames/s end to end ({dt:.1f} s for {n} frames), "
              f"{steady:6.2f} frames/s without the parent's start-up; decode-only / convert = {decode_fps / fps:.1f}")

    ap2 = argparse.ArgumentParser()
    pw3d.add_arguments(ap2)
    a = ap2.parse_args(["--root", str(root), "--split", "train", "--out", str(tmp / "inproc"), "--smpl-dir",
                        str(standin_dir()), "--frames-per-unit", str(args.frames), "--no-progress"])
    C.TIMES.clear()
    pw3d.convert(a)
    stages = ", ".join(f"{k} {v / n * 1000:.1f}" for k, v in sorted(C.TIMES.items()))
    print(f"in-process stages, ms per frame: {stages}")


if __name__ == "__main__":
    main()
