"""Speed of ``pmmd-prepare mpi-inf-3dhp`` (train split, from AVI videos) on a synthetic 3DHP-format set (stand-in
bodies, NOT SMPL).

Run: ``.venv/bin/python benchmarks/bench_3dhp.py [--frames 40] [--size 1024] [--reps 1]``. Writes 2 sequences
(S1/Seq1, S2/Seq1) x 14 MJPG videos of ``--frames`` frames with pmmd's sample writer and SPIN-style fits for every
5th frame, then times, each in a fresh process as a user would run it, over the 8 default cameras:

- video decode alone (:func:`pmmd.converters.video.read_frames` of the same frames, one process);
- the whole conversion with SPIN fits (SMPL: transl solve, posing, rendering) with ``--workers 1`` and ``2``;
- the joints-only conversion (no fits) with ``--workers 1``;
- the start-up alone (imports + the stand-in model), to give steady-state frames/s of the runs with fits.

Frames are those the conversion decodes (every 5th of each video). Timings move by about +-30 % on a shared
2-core machine; compare numbers from one run only.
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
from pmmd.converters.mpi_inf_3dhp import command as M
cached_body_model(standin_dir(), "neutral")
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=40, help="frames per video (2 sequences x 14 videos)")
    ap.add_argument("--size", type=int, default=1024, help="square frame size (the release's is 2048)")
    ap.add_argument("--reps", type=int, default=1, help="repetitions of each timing (median reported)")
    args = ap.parse_args()

    from pmmd.body import standin_dir
    from pmmd.converters.mpi_inf_3dhp.reader import TRAIN_CAMERAS, video_path
    from pmmd.converters.mpi_inf_3dhp.sample import SampleSequence, write_sample
    from pmmd.converters.video import read_frames

    tmp = Path(tempfile.mkdtemp(prefix="bench3dhp-"))
    seqs = tuple(SampleSequence(s, 1, frames=args.frames, size=args.size, short_video=(), long_video=(), zoomed=())
                 for s in (1, 2))
    t0 = time.perf_counter()
    root = write_sample(tmp / "data", train=seqs, test=(), fit_flaws=False)
    fits = root / "spin_fits" / "mpi_inf_3dhp_train.npz"
    wanted = list(range(0, args.frames, 5))
    n = len(seqs) * len(TRAIN_CAMERAS) * len(wanted)
    print(f"synthetic set: {len(seqs)} sequences x 14 videos x {args.frames} frames, {args.size}x{args.size} MJPG; "
          f"written in {time.perf_counter() - t0:.1f} s; {n} frames converted (every 5th, 8 cameras)")

    def decode() -> None:
        for spec in seqs:
            for c in TRAIN_CAMERAS:
                for _ in read_frames(root / video_path(spec.subject, spec.seq, c), wanted):
                    pass

    times = []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        decode()
        times.append(time.perf_counter() - t0)
    decode_fps = n / statistics.median(times)
    print(f"video decode only (read_frames, 1 process): {decode_fps:7.1f} frames/s")

    startup = statistics.median(command_seconds([sys.executable, "-c", _STARTUP]) for _ in range(args.reps))
    print(f"start-up (imports + stand-in model), fresh process: {startup:.1f} s")
    runs = [("SPIN fits", 1, ["--smpl-fits", str(fits)]), ("SPIN fits", 2, ["--smpl-fits", str(fits)]),
            ("joints only", 1, ["--frame-step", "5"])]
    for label, workers, extra in runs:
        fresh_process_rates(f"({label}) --workers {workers}", lambda r, w=workers, x=extra, tag=label.replace(" ", ""):
                            prepare_command("mpi-inf-3dhp", "--root", str(root), "--split", "train", "--out",
                                            str(tmp / f"out-{tag}-{w}-{r}"), "--smpl-dir", str(standin_dir()),
                                            "--workers", str(w), "--no-progress", *x),
                            n, startup, args.reps, "frames", decode_fps)

    from pmmd.converters.mpi_inf_3dhp.arguments import add_arguments
    from pmmd.converters.mpi_inf_3dhp import command as M
    from pmmd.converters.timers import TIMES

    ap2 = argparse.ArgumentParser()
    add_arguments(ap2)
    a = ap2.parse_args(["--root", str(root), "--split", "train", "--out", str(tmp / "inproc"), "--smpl-dir",
                        str(standin_dir()), "--smpl-fits", str(fits), "--no-progress"])
    TIMES.clear()
    M.convert(a)
    stages = ", ".join(f"{k} {v / n * 1000:.1f}" for k, v in sorted(TIMES.items()))
    print(f"in-process stages (SPIN fits), ms per frame: {stages}")


if __name__ == "__main__":
    main()
