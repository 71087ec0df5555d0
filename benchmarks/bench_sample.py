"""Speed of the generated AGORA-format sets (``pmmd-prepare agora --sample --images N --seed S``, written by
``pmmd.converters.agora.scenes.write_scenes``) against encoding their PNGs (docs/performance.md).

Run: ``.venv/bin/python benchmarks/bench_sample.py [--images 48] [--seed 0] [--reps 3] [--default-images 8]``.

Each repetition writes ``--images`` images into a fresh folder (the whole ``write_scenes`` call: body models
loaded, fits, dataframes, PNGs; one thread, as ``write_scenes`` runs) and then times the bound in the same
repetition: ``cv2.imencode`` of the PNGs it just wrote (one OpenCV thread), which no writer of these files can
beat. Printed per rep: ms per generated image (wall, and this process's CPU time, which on a shared machine is
what the image costs), the bound's ms per image and their ratio, with the load average before and after; then
min / median over the reps, the target (<= 200 ms per image) and the share of a generated image's time per stage
(posing the fit-frame bodies, the z-buffer render, the image synthesis, PNG writing, fit pickles, dataframes, the
rest), from one more instrumented run. ``--default-images`` times the hand-made built-in sample's writer
(``write_sample``: open3d ray casting and per-pixel shading) on that many images for comparison (0: skip). A
warm-up write runs first (numba compile or cache load, first-call costs).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as pmmd/__init__.py sets it (see there); before torch loads

import cv2  # noqa: E402

from pmmd.converters.agora import sample as S  # noqa: E402
from pmmd.converters.agora import scenes  # noqa: E402

TARGET_MS = 200.0


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def encode_ms(folder: Path) -> float:
    """ms per image to PNG-encode the images of a written set once more (cv2.imencode, default parameters)."""
    images = [cv2.imread(str(p)) for p in sorted((folder / "images" / "train").glob("*.png"))]
    t = time.perf_counter()
    for im in images:
        cv2.imencode(".png", im)
    return 1e3 * (time.perf_counter() - t) / len(images)


def stage_shares(tmp: Path, images: int, seed: int) -> dict[str, float]:
    """Seconds per stage of one write_scenes call, by wrapping the functions each stage calls
    (benchmark-only instrumentation)."""
    times: dict[str, float] = {}

    def timed(owner, name: str, stage: str):
        fn = getattr(owner, name)

        def wrapped(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                times[stage] = times.get(stage, 0.0) + time.perf_counter() - t

        setattr(owner, name, wrapped)
        return owner, name, fn

    patched = [timed(S, "_fit_frame_bodies", "posing"), timed(S, "render_bodies", "z-buffer render"),
               timed(scenes, "scene_image", "image synthesis"), timed(S.reader, "write_fit", "fit pickles"),
               timed(scenes, "_write_dataframe", "dataframes"), timed(scenes.cv2, "imwrite", "PNG writing")]
    try:
        t = time.perf_counter()
        scenes.write_scenes(tmp / "stages", images, seed)
        times["total"] = time.perf_counter() - t
    finally:
        for owner, name, fn in patched:
            setattr(owner, name, fn)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--default-images", type=int, default=8, help="images of the hand-made sample's writer (0: skip)")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    tmp = Path(tempfile.mkdtemp(prefix="bench-sample-"))
    print(f"{a.images} generated images per rep (seed {a.seed}), 1280x720; {os.cpu_count()} cores (write_scenes "
          f"runs with one thread); load average {_load()}")
    scenes.write_scenes(tmp / "warm", 2, a.seed + 1)
    per, cpu, bound = [], [], []
    for rep in range(a.reps):
        out = tmp / f"rep{rep}"
        load0 = _load()
        t, c = time.perf_counter(), time.process_time()
        scenes.write_scenes(out, a.images, a.seed)
        per.append(1e3 * (time.perf_counter() - t) / a.images)
        cpu.append(1e3 * (time.process_time() - c) / a.images)
        bound.append(encode_ms(out))
        print(f"rep {rep}: load {load0} -> {_load()}; generated {per[-1]:.1f} ms/image ({cpu[-1]:.1f} ms CPU); PNG "
              f"encode of the same images {bound[-1]:.1f} ms/image; ratio {per[-1] / bound[-1]:.2f}", flush=True)
        shutil.rmtree(out)
    ratio = [p / b for p, b in zip(per, bound)]
    mm = lambda v: f"{min(v):.1f} / {statistics.median(v):.1f}"  # noqa: E731
    print(f"\nsummary over {a.reps} reps (min / median), load now {_load()}:")
    print(f"  generated image (whole write_scenes)  ms     {mm(per)}   (target: <= {TARGET_MS:.0f})")
    print(f"  the same, CPU time of this process    ms     {mm(cpu)}   (one thread: the wall time on an idle core)")
    print(f"  PNG encode of the same images (bound) ms     {mm(bound)}")
    print(f"  generated / PNG encode, same rep      ratio  {min(ratio):.2f} / {statistics.median(ratio):.2f}")
    times = stage_shares(tmp, a.images, a.seed)
    total = times.pop("total")
    rest = total - sum(times.values())
    print(f"  stages of one more run ({1e3 * total / a.images:.1f} ms/image): " + ", ".join(
        f"{k} {100 * v / total:.0f} %" for k, v in [*times.items(), ("the rest", rest)]))
    if a.default_images:
        t = time.perf_counter()
        S.write_sample(tmp / "default", num_images=a.default_images)
        ms = 1e3 * (time.perf_counter() - t) / a.default_images
        print(f"  hand-made sample's writer (write_sample, {a.default_images} images): {ms:.0f} ms/image, "
              f"{ms / statistics.median(per):.1f}x a generated image; load now {_load()}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
