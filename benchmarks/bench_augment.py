"""Speed of the augmented loaders: Step-2 (512 x 832) and Step-1 crops (256 x 256), per worker.

Run: ``.venv/bin/python benchmarks/bench_augment.py [SHARDS] [--n 48]`` (default: the built-in AGORA sample,
converted into a temporary folder). Prints samples/s in-process (1 thread, as in a worker) and through a
torch DataLoader with 2 workers (per worker = total / 2), for maps "render" (exact) and "warp", each as a
ratio to JPEG-decoding the same stored images alone in the same process. maps "render" is measured with each
renderer (``renderer: zbuffer`` and ``raycast``); ``--no-loader`` skips the DataLoader rows.

``maps: deferred`` rows (``--deferred`` prints only them): the Step-2 loader rate as a ratio to the JPEG decode rate,
min / median of 3 runs, each measured beside its own decode rate, and the step's torch draw of a batch
(:class:`pmmd.augment.deferred.DeferredMaps`: pose + z-buffer) on CPU with 1 thread, its CPU-equivalent cost, and on
CUDA when there is one.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import cv2
import numpy as np
import torch

from pmmd.augment import load_config
from pmmd.data import Step1CropDataset, Step2Dataset, collate, worker_init
from pmmd.shards import ShardDataset

from timing import deferred_draw_ms  # benchmarks/timing.py (scripts run from this folder)


def jpeg_rate(shards, n: int) -> float:
    d = ShardDataset(shards, decode_image=False, maps=False)
    blobs = [np.frombuffer(d[i % len(d)]["image_jpeg"], np.uint8) for i in range(min(n, len(d)))]
    t = time.perf_counter()
    for k in range(n):
        cv2.imdecode(blobs[k % len(blobs)], cv2.IMREAD_COLOR)
    return n / (time.perf_counter() - t)


def in_process(ds, n: int) -> float:
    ds[0]
    t = time.perf_counter()
    for k in range(n):
        ds[k % len(ds)]
    return n / (time.perf_counter() - t)


def loader(ds, n: int, workers: int = 2) -> float:
    dl = torch.utils.data.DataLoader(ds, batch_size=1, shuffle=False, num_workers=workers, collate_fn=collate,
                                     worker_init_fn=worker_init, persistent_workers=False, prefetch_factor=2)
    it = iter(dl)
    for _ in range(workers):  # workers started and warm
        next(it)
    t = time.perf_counter()
    got = 0
    for _ in it:
        got += 1
        if got >= n:
            break
    return got / (time.perf_counter() - t)


def _stats(xs) -> str:
    return f"{min(xs):.3f} / {float(np.median(xs)):.3f}"


def deferred_rows(shards, n: int, batch: int = 8, reps: int = 3) -> None:
    """maps: deferred against maps: render (Step-2) and the JPEG decode, then the step's draw of a batch."""
    rates: dict[str, list[float]] = {"render": [], "deferred": []}
    jpegs = []
    sets = {m: Step2Dataset(shards, dict(load_config(None, 2), maps=m)) for m in rates}
    for _ in range(reps):  # the decode rate around each run: the ratio is taken under the same load
        j = [jpeg_rate(shards, 100)]
        for m, ds in sets.items():
            rates[m].append(in_process(ds, n))
            j.append(jpeg_rate(shards, 100))
        jpegs.append(float(np.mean(j)))
    print(f"JPEG decode of the stored images: {_stats(jpegs)} images/s (min / median of {reps}, 1 thread)")
    for m, r in rates.items():
        ratio = [a / b for a, b in zip(r, jpegs)]
        print(f"Step-2 512x832 maps={m:8s}: {_stats(r)} samples/s (min / median of {reps}); rate / JPEG decode rate "
              f"{_stats(ratio)}")
    ds = sets["deferred"]
    persons = sum(len(ds[k % len(ds)][1]["boxes"]) for k in range(batch))
    for dev, per in deferred_draw_ms(ds, reps, batch).items():
        extra = ""
        if dev == "cpu":
            # one CPU core per sample: the loader's deferred time plus this draw, as a rate vs the JPEG decode
            eq = [1.0 / (1.0 / r + p / 1e3) / j for r, p, j in zip(rates["deferred"], per, jpegs)]
            extra = f"; loader + draw on one core: rate / JPEG decode rate {_stats(eq)}"
        print(f"deferred draw of a batch of {batch} ({persons} persons, pose + z-buffer) on {dev}: "
              f"{_stats([batch * x / 1e3 for x in per])} s per batch, {_stats(per)} ms per sample{extra}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("shards", nargs="?")
    ap.add_argument("--n", type=int, default=48)
    ap.add_argument("--no-loader", action="store_true", help="in-process rows only")
    ap.add_argument("--deferred", action="store_true", help="only the maps: deferred rows")
    args = ap.parse_args()
    shards = args.shards
    if shards is None:
        from pmmd.cli.prepare import main as prepare

        shards = os.path.join(tempfile.mkdtemp(prefix="pmmd-bench-"), "agora")
        prepare(["agora", "--sample", "--out", shards])
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    jpeg = jpeg_rate(shards, 200)
    print(f"JPEG decode of the stored images alone: {jpeg:.0f} images/s (1 thread); load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    deferred_rows(shards, args.n)
    if args.deferred:
        return
    for name, cls, step in (("Step-2 512x832", Step2Dataset, 2), ("Step-1 crops 256x256", Step1CropDataset, 1)):
        for maps, renderer in (("render", "zbuffer"), ("render", "raycast"), ("warp", "zbuffer")):
            cfg = load_config(None, step)
            cfg["maps"], cfg["renderer"] = maps, renderer
            ds = cls(shards, cfg)
            r1 = in_process(ds, args.n)
            what = f"{name:22s} maps={maps:6s}" + (f" renderer={renderer:7s}" if maps == "render" else " " * 17)
            if args.no_loader:
                print(f"{what}: {r1:6.1f} samples/s in-process; JPEG decode is {jpeg / r1:5.1f}x faster")
                continue
            r2 = loader(ds, args.n) / 2
            print(f"{what}: {r1:6.1f} samples/s in-process, {r2:6.1f} /s per worker "
                  f"(DataLoader, 2 workers); JPEG decode is {jpeg / r1:5.1f}x / {jpeg / r2:5.1f}x faster")


if __name__ == "__main__":
    main()
