"""Speed of ``pmmd-prepare coco`` on a synthetic COCO / EFT / CLIFF-format set (stand-in bodies, NOT SMPL).

Run: ``.venv/bin/python benchmarks/bench_coco.py [--images 48] [--size 480x640] [--reps 2]``. Writes ``--images``
images of COCO's typical 640 x 480 with 4 persons each (a CLIFF fit, an EFT fit, a 2D-only person and a crowd) with
pmmd's sample writer, then times, each in a fresh process as a user would run it:

- the whole conversion (imports, reading and matching the annotations, conversion with its self-check, merge)
  with ``--workers 1`` and ``2``;
- the start-up alone (imports + the body model + reading and matching the annotations), for steady-state images/s;
- decoding the same JPEGs alone (cv2.imread, one process), and the ratio decode / convert.

Timings move by about +-30 % between runs on a shared 2-core machine; compare numbers from one run only.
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
import sys
from pmmd.body import standin_dir
from pmmd.converters.posing import cached_body_model
from pmmd.converters.coco import command as coco
cached_body_model(standin_dir(), "neutral")
coco.prepare(coco.Options(root=sys.argv[1], split="train2014", smpl_dir=str(standin_dir()), eft=(sys.argv[2],),
                          cliff=sys.argv[3]))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--size", default="480x640", help="image H x W (default: COCO's typical 480x640)")
    ap.add_argument("--reps", type=int, default=2, help="repetitions of each timing (median reported)")
    args = ap.parse_args()
    h, w = (int(v) for v in args.size.lower().split("x"))

    import cv2

    from pmmd.body import standin_dir
    from pmmd.converters.coco.sample import write_sample

    tmp = Path(tempfile.mkdtemp(prefix="benchcoco-"))
    images = tuple((1000 + i, (h, w), ((10 * i + 1, "cliff", (-0.9, 4.2)), (10 * i + 2, "eft", (0.4, 5.0)),
                                       (10 * i + 3, "2d", (1.4, 6.0)), (900000000 + i, "crowd", (0.0, 9.0))))
                   for i in range(args.images))
    t0 = time.perf_counter()
    paths = write_sample(tmp / "data", layout=images)
    root = paths["coco"].parent.parent
    jpegs = sorted((root / "train2014").glob("*.jpg"))
    n = len(jpegs)
    print(f"synthetic set: {n} images {h}x{w}, 4 annotations each (CLIFF, EFT, 2D only, crowd); written in "
          f"{time.perf_counter() - t0:.1f} s")

    t0 = time.perf_counter()
    for p in jpegs:
        cv2.imread(str(p), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    decode = n / (time.perf_counter() - t0)
    print(f"decode only (cv2.imread, 1 process): {decode:7.1f} images/s")

    startup = statistics.median(command_seconds([sys.executable, "-c", _STARTUP, str(root), str(paths["eft"]),
                                       str(paths["cliff"])]) for _ in range(args.reps))
    print(f"start-up (imports + body model + annotations), fresh process: {startup:.1f} s")
    for workers in (1, 2):
        fresh_process_rates(f"--workers {workers}", lambda r, w=workers: prepare_command(
            "coco", "--root", str(root), "--split", "train2014", "--out", str(tmp / f"out{w}-{r}"), "--eft",
            str(paths["eft"]), "--cliff", str(paths["cliff"]), "--smpl-dir", str(standin_dir()), "--workers", str(w),
            "--images-per-unit", str(max(1, n // 4)), "--no-progress"), n, startup, args.reps, "images", decode)

    from pmmd.converters.coco.arguments import add_arguments
    from pmmd.converters.coco import command as coco
    from pmmd.converters.timers import TIMES

    ap2 = argparse.ArgumentParser()
    add_arguments(ap2)
    a = ap2.parse_args(["--root", str(root), "--split", "train2014", "--out", str(tmp / "inproc"), "--eft",
                        str(paths["eft"]), "--cliff", str(paths["cliff"]), "--smpl-dir", str(standin_dir()),
                        "--images-per-unit", str(n), "--no-progress"])
    TIMES.clear()
    t0 = time.perf_counter()
    coco.convert(a)
    dt = time.perf_counter() - t0
    stages = ", ".join(f"{k} {v / n * 1000:.1f}" for k, v in sorted(TIMES.items()))
    print(f"in-process (after imports): {n / dt:.2f} images/s; stages, ms per image: {stages}")


if __name__ == "__main__":
    main()
