"""Speed of ``pmmd-prepare agora`` on 1280x720 input: images/s with --workers 1 and 2, and the ratio to decoding
the same PNGs alone (cv2.imread, one process), plus a per-stage breakdown of the single-worker run.

Run: ``.venv/bin/python benchmarks/bench_agora.py [--images 24] [--keep DIR] [--renderer zbuffer|raycast]``
(run it once per renderer for the before / after of the rasteriser swap). The input is the built-in sample's
writer with more images (stand-in bodies, 5-9 persons per image, every camera type). Timings move by about +-30 %
between runs on this kind of machine; compare numbers from one run only.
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

from pmmd.body.standin import standin_dir  # noqa: E402
from pmmd.cli.prepare import parse_args  # noqa: E402
from pmmd.converters.agora import command as agora  # noqa: E402
from pmmd.converters import common as C  # noqa: E402
from pmmd.converters.agora.sample import write_sample  # noqa: E402


def _convert(root: Path, out: Path, workers: int, per_unit: int, renderer: str) -> float:
    args = parse_args(["agora", "--root", str(root), "--smpl-dir", str(standin_dir()), "--out", str(out),
                       "--workers", str(workers), "--images-per-unit", str(per_unit), "--no-progress",
                       "--renderer", renderer])
    t0 = time.perf_counter()
    m = agora.convert(args)
    dt = time.perf_counter() - t0
    assert m is not None and m["selfcheck"]["reproj_error_px"]["max"] < 0.01
    return dt


def _steady_state(out: Path, workers: int) -> float:
    """images/s between the first ``workers`` shards' publication and the last (excludes process start-up)."""
    import h5py

    shards = sorted(out.glob("shard-*.h5"), key=lambda p: p.stat().st_mtime)
    n = [int(h5py.File(p, "r").attrs["num_images"]) for p in shards]
    t = [p.stat().st_mtime for p in shards]
    return sum(n[workers:]) / max(1e-9, t[-1] - t[workers - 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--images", type=int, default=24)
    ap.add_argument("--keep", help="folder to keep the synthetic input in (default: a temp folder)")
    ap.add_argument("--renderer", default="zbuffer", choices=("zbuffer", "raycast"))
    a = ap.parse_args()
    tmp = Path(a.keep or tempfile.mkdtemp(prefix="bench-agora-"))
    root = tmp / "data"
    t0 = time.perf_counter()
    if not (root / "images").is_dir():
        write_sample(root, num_images=a.images, images_per_dataframe=8)
    print(f"input: {a.images} images 1280x720 written in {time.perf_counter() - t0:.1f} s under {root}")
    pngs = sorted(glob.glob(str(root / "images" / "train" / "*.png")))

    t0 = time.perf_counter()
    for p in pngs:
        cv2.imread(p, cv2.IMREAD_COLOR)
    t_decode = time.perf_counter() - t0
    decode_ips = len(pngs) / t_decode
    print(f"PNG decode alone (cv2.imread, 1 process): {decode_ips:6.1f} images/s")
    imgs = [cv2.imread(p, cv2.IMREAD_COLOR) for p in pngs]
    t0 = time.perf_counter()
    for im in imgs:
        cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, 95])
    t_jpeg = (time.perf_counter() - t0) / len(imgs)

    per_unit = max(1, len(pngs) // 8)  # 8 units, so that 2 workers have work to share
    # Warm-up (stand-in body model, imports, caches) so that the timed runs measure the conversion.
    print(f"renderer: {a.renderer}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    shutil.rmtree(tmp / "warm", ignore_errors=True)  # a kept folder may hold another renderer's warm-up output
    _convert(root, tmp / "warm", 1, per_unit, a.renderer)
    C.TIMES.clear()
    results = {}
    for w in (1, 2):
        out = tmp / f"out-w{w}"
        shutil.rmtree(out, ignore_errors=True)
        dt = _convert(root, out, w, per_unit, a.renderer)
        results[w] = len(pngs) / dt
        steady = _steady_state(out, w)
        print(f"convert --workers {w}: {results[w]:6.2f} images/s ({dt:.1f} s incl. merge); "
              f"{decode_ips / results[w]:.1f}x the time of decoding the PNGs alone; steady state after worker start-up "
              f"{steady:.2f} images/s ({decode_ips / steady:.1f}x)")
        if w == 1:
            stages = dict(C.TIMES)
    print(f"speed-up 2 workers / 1: {results[2] / results[1]:.2f}")
    total = len(pngs) / results[1]
    print("per-stage breakdown, --workers 1 (ms per image):")
    for k, v in sorted(stages.items(), key=lambda kv: -kv[1]):
        print(f"  {k:16s} {1000 * v / len(pngs):7.1f}")
    other = total - sum(stages.values())
    print(f"  {'other':16s} {1000 * other / len(pngs):7.1f}   (fit pickles, camera math, JPEG encode, HDF5 write, merge)")
    print(f"  (of which JPEG q95 encode, measured alone: {1000 * t_jpeg:.1f})")
    if not a.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
