"""Speed of ``pmmd-prepare h36m`` on a synthetic Human3.6M-format set (stand-in bodies, NOT SMPL).

Run: ``.venv/bin/python benchmarks/bench_h36m.py [--poses 50] [--scale 1.0] [--fits neuralannot] [--reps 2]``.
Writes two subject-S1 sequences x 4 cameras (8 MP4s, one unit each) of ``--poses`` pose frames at ``--scale`` x the
release's 1000 x 1000 / 1002 frames with pmmd's sample writer, then times, each in a fresh process as a user would
run it:

- the whole conversion (imports, listing, sequential MP4 decode of every frame, every 5th frame converted with its
  self-checks, render, merge) with ``--workers 1`` and ``2``;
- the start-up alone (imports + the neutral body model), to give steady-state frames/s;
- the video decode alone (:func:`pmmd.converters.video.read_frames` of the same frames, one process), the bound
  the conversion is compared with: decode-only / convert.

It also prints the per-stage milliseconds per converted frame of one in-process run. Timings move by about +-30 %
between runs on a shared 2-core machine; compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from timing import command_seconds, fresh_process_rates, prepare_command  # benchmarks/timing.py (run from here)

_STARTUP = """
from pmmd.body import standin_dir
from pmmd.converters.posing import cached_body_model
from pmmd.converters.h36m import command as h36m
cached_body_model(standin_dir(), "neutral")
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--poses", type=int, default=50, help="pose frames per sequence (every 5th is converted)")
    ap.add_argument("--scale", type=float, default=1.0, help="frame size relative to the release's (default 1)")
    ap.add_argument("--fits", default="neuralannot", choices=("neuralannot", "mosh", "none"))
    ap.add_argument("--reps", type=int, default=2, help="repetitions of each timing (median reported)")
    args = ap.parse_args()

    from pmmd.body import standin_dir
    from pmmd.converters.h36m.arguments import DEFAULT_FRAME_STEP, add_arguments
    from pmmd.converters.h36m import command as h36m
    from pmmd.converters.h36m import reader as F
    from pmmd.converters.timers import TIMES
    from pmmd.converters.h36m.sample import SampleSequence, frame_size, write_sample
    from pmmd.converters.video import read_frames

    tmp = Path(tempfile.mkdtemp(prefix="benchh36m-"))
    seqs = (SampleSequence("S1", 2, 1, frames=args.poses), SampleSequence("S1", 14, 1, frames=args.poses))
    t0 = time.perf_counter()
    root = write_sample(tmp / "data", sequences=seqs, scale=args.scale)
    videos = sorted((root / "S1" / "Videos").glob("*.mp4"))
    wanted = list(range(0, args.poses, DEFAULT_FRAME_STEP))
    n = len(videos) * len(wanted)
    h, w = frame_size(F.CAMERAS[0], args.scale)
    print(f"synthetic set: {len(videos)} videos x {args.poses} frames ({len(wanted)} converted each, {n} in all), "
          f"about {h}x{w}; written in {time.perf_counter() - t0:.1f} s; fits {args.fits}")

    t0 = time.perf_counter()
    for v in videos:
        for _ in read_frames(v, wanted):
            pass
    decode_fps = n / (time.perf_counter() - t0)
    print(f"video decode only (read_frames, sequential, 1 process): {decode_fps:7.1f} converted frames/s")

    fit_args = ["--smpl-fits", args.fits] + (["--smpl-fits-dir", str(root / "fits" / args.fits)]
                                             if args.fits != "none" else [])
    startup = statistics.median(command_seconds([sys.executable, "-c", _STARTUP]) for _ in range(args.reps))
    print(f"start-up (imports + neutral model), fresh process: {startup:.1f} s")
    for workers in (1, 2):
        fresh_process_rates(f"--workers {workers}", lambda r, w=workers: prepare_command(
            "h36m", "--root", str(root), "--split", "train", "--out", str(tmp / f"out{w}-{r}"), "--smpl-dir",
            str(standin_dir()), "--workers", str(w), "--no-progress", *fit_args), n, startup, args.reps, "frames",
            decode_fps)

    ap2 = argparse.ArgumentParser()
    add_arguments(ap2)
    a = ap2.parse_args(["--root", str(root), "--split", "train", "--out", str(tmp / "inproc"), "--smpl-dir",
                        str(standin_dir()), "--no-progress", *fit_args])
    TIMES.clear()
    h36m.convert(a)
    stages = ", ".join(f"{k} {v / n * 1000:.1f}" for k, v in sorted(TIMES.items()))
    print(f"in-process stages, ms per converted frame: {stages}")


if __name__ == "__main__":
    main()
