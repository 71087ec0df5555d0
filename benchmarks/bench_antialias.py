"""Quality and speed of the anti-aliased image warp (pmmd.augment.warp.warp_image) against a pre-shrink warp.

Run: ``.venv/bin/python benchmarks/bench_antialias.py [--keep DIR] [--reps 3]`` (``--keep``: the scene folder of
bench_loaders.py, written there when missing). Single-threaded (cv2.setNumThreads(1)).

For each scale s (map u' = s u + t, t = (3.37, 2.81)) it prints the PSNR of three resamplers against two float64
references of the same map, on the photo-like images of benchmarks/loader_scene.py (1280 x 720, the stored JPEGs
decoded) and on a 1280 x 720 zone plate (local frequency 0 at the centre, 0.5 cycles / px in the corners):

- ``new``: warp_image (Gaussian prefilter of sigma 0.35 / s - 0.1 source px below x0.75, whole-factor INTER_AREA
  first below x0.25, then one bilinear warp);
- ``old``: a pre-shrink warp (cv2.INTER_AREA of the source window to whole pixels, then a bilinear warp of the
  residual map: the alternative docs/augmentation.md compares with), reproduced here;
- ``bilinear``: one bilinear warp, no anti-aliasing;

references: ``area`` (each output pixel = the mean of the source over its footprint, exact box overlaps) and
``lanczos`` (Lanczos-3 scaled to the output grid, as PIL's antialiased resize), both normalised over the source
pixels inside the image and compared only where the reference's support lies inside the image. Then the time of
``new`` and ``old`` for the 1280 x 720 source (ms, min / median of ``--reps`` x 10 calls, each repetition timing
every row once, and the ratio to the JPEG decode of the stored image in the same repetition).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from loader_scene import write_scene  # benchmarks/ (scripts run from this folder)
from pmmd.augment.warp import source_window, to_cv, warp_image
from pmmd.shards import ShardDataset
from pmmd.shards.writer import decode_jpeg
from timing import run_times

SCALES = (0.74, 0.65, 0.52, 0.4, 0.3, 0.25, 0.2, 0.15)
SHIFT = (3.37, 2.81)


def old_warp(image: np.ndarray, A: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The pre-shrink warp for an axis-aligned shrinking map (``INTER_AREA`` below x0.75, then bilinear)."""
    h, w = size
    if np.sqrt(abs(A[0, 0] * A[1, 1])) < 0.75:
        (x0, x1), (y0, y1) = source_window(A, image.shape[:2], size)
        nw, nh = max(1, round((x1 - x0) * abs(A[0, 0]))), max(1, round((y1 - y0) * abs(A[1, 1])))
        image = cv2.resize(image[y0:y1, x0:x1], (nw, nh), interpolation=cv2.INTER_AREA)
        A = A @ np.array([[(x1 - x0) / nw, 0, x0], [0, (y1 - y0) / nh, y0], [0, 0, 1.0]])
    return bilinear(image, A, size)


def bilinear(image: np.ndarray, A: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.warpAffine(image, to_cv(A), (size[1], size[0]), flags=cv2.INTER_LINEAR)


def weights(n_out: int, n_src: int, s: float, t: float, kind: str):
    """(n_out, n_src) float64 resampling weights of u' = s u + t along one axis and the outputs whose support
    lies inside the source."""
    x = (np.arange(n_out) + 0.5 - t) / s  # output pixel centres in the source, pixel-corner coordinates
    j = np.arange(n_src)
    if kind == "area":
        lo, hi = x - 0.5 / s, x + 0.5 / s
        W = np.clip(np.minimum(hi[:, None], j[None] + 1) - np.maximum(lo[:, None], j[None]), 0, None)
    else:
        d = (j[None] + 0.5 - x[:, None]) * s
        W = np.sinc(d) * np.sinc(d / 3) * (np.abs(d) < 3)
        lo, hi = x - 3 / s, x + 3 / s
    inside = (lo >= 0) & (hi <= n_src)
    total = W.sum(1, keepdims=True)
    return W / np.where(total == 0, 1, total), inside


def reference(img: np.ndarray, s: float, size: tuple[int, int], kind: str):
    Wx, ix = weights(size[1], img.shape[1], s, SHIFT[0], kind)
    Wy, iy = weights(size[0], img.shape[0], s, SHIFT[1], kind)
    out = np.einsum("yi,ijc,xj->yxc", Wy, img.astype(np.float64), Wx, optimize=True)
    return out, iy[:, None] & ix[None, :]


def psnr(a: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    return float(10 * np.log10(255.0 ** 2 / ((a.astype(np.float64) - ref) ** 2)[mask].mean()))


def zone_plate(h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    r2 = (xx - w / 2) ** 2 + (yy - h / 2) ** 2
    a = 0.5 * np.pi / np.hypot(w / 2, h / 2)  # local frequency a r / pi cycles / px: 0.5 in the corners
    z = np.rint(127.5 * (1 + np.cos(a * r2))).astype(np.uint8)
    return np.repeat(z[..., None], 3, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--keep", help="scene folder of bench_loaders.py (written there when missing)")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall time (default) or this process's CPU time (steadier on a loaded machine)")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    tmp = Path(a.keep or tempfile.mkdtemp(prefix="bench-antialias-"))
    if not (tmp / "scene.h5").is_file():
        write_scene(tmp)
    d = ShardDataset(tmp / "scene.h5", decode_image=False, maps=False)
    blobs = [np.frombuffer(d[i]["image_jpeg"], np.uint8) for i in range(len(d))]
    images = {"photo": [decode_jpeg(b) for b in blobs[:2]], "zone plate": [zone_plate(720, 1280)]}
    methods = {"new": warp_image, "old": old_warp, "bilinear": bilinear}
    print("PSNR (dB) against float64 references of the same map; photo: mean of 2 images")
    head = " | ".join(f"{img} / {ref}" for img in images for ref in ("area", "lanczos"))
    print(f"{'scale':>5} | {'method':8} | {head}")
    for s in SCALES:
        A = np.array([[s, 0, SHIFT[0]], [0, s, SHIFT[1]], [0, 0, 1.0]])
        size = (int(720 * s) - 4, int(1280 * s) - 4)
        refs = {(k, kind): [reference(im, s, size, kind) for im in ims] for k, ims in images.items()
                for kind in ("area", "lanczos")}
        for name, fn in methods.items():
            cells = []
            for (k, _kind), rr in refs.items():
                cells.append(np.mean([psnr(fn(im, A, size), r, m) for im, (r, m) in zip(images[k], rr)]))
            print(f"{s:5.2f} | {name:8} | " + " | ".join(f"{c:{len(h)}.1f}" for c, h in zip(cells, head.split(" | "))))
    img = images["photo"][0]
    rows = {"JPEG decode (1280x720)": lambda: [cv2.imdecode(blobs[0], cv2.IMREAD_COLOR) for _ in range(10)]}
    for s in SCALES:
        A = np.array([[s, 0, SHIFT[0]], [0, s, SHIFT[1]], [0, 0, 1.0]])
        size = (int(720 * s) - 4, int(1280 * s) - 4)
        rows[f"x{s:.2f} new"] = (lambda A, size: lambda: [warp_image(img, A, size) for _ in range(10)])(A, size)
        rows[f"x{s:.2f} old"] = (lambda A, size: lambda: [old_warp(img, A, size) for _ in range(10)])(A, size)
    clock = time.process_time if a.clock == "cpu" else time.perf_counter
    for f in rows.values():
        f()
    ms: dict[str, list[float]] = {k: [] for k in rows}
    for _ in range(a.reps):  # every row once per repetition: ratios within a repetition
        for k, f in rows.items():
            ms[k].append(100 * run_times(f, 1, warmup=False, clock=clock)[0])
    jpeg = ms["JPEG decode (1280x720)"]
    print(f"\n{'warp of the 1280x720 image (1 thread, ' + a.clock + ')':40} {'ms min / med':>14} {'/ JPEG decode':>14}")
    for k, v in ms.items():
        r = [x / j for x, j in zip(v, jpeg)]
        print(f"{k:40} {min(v):6.2f} / {statistics.median(v):5.2f} {min(r):6.2f} / {statistics.median(r):5.2f}")


if __name__ == "__main__":
    main()
