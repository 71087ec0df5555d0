"""Size and fidelity of the stored JPEG per ``--jpeg-quality``: kB per 1280 x 720 image and PSNR against the
lossless source, encoded and decoded exactly as the shard writer / reader do (OpenCV, RGB <-> BGR).

    .venv/bin/python benchmarks/bench_jpeg_quality.py [--qualities 75 80 85 90 92 95 98] [--markdown]

Images: natural photographs shipped as PNG with scikit-image (``pip install scikit-image`` to include them;
astronaut, chelsea, coffee, motorcycle_left; 300-600 px high), and pmmd's AGORA sample images (1280 x 720 renders
of stand-in bodies: synthetic, smoother than AGORA's renders, so they compress better than real AGORA images).
Sizes of images that are not 1280 x 720 are scaled by pixel count (bits per pixel x 921 600 pixels), which
underestimates a 1280 x 720 downscale of a sharper, larger photograph only slightly (JPEG bits per pixel grow
with detail per pixel, not with resolution). PSNR: 10 log10(255^2 / MSE) over all RGB samples of an image.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pmmd.shards.writer import decode_jpeg, encode_jpeg

PIXELS_720 = 1280 * 720
SKIMAGE = ("astronaut", "chelsea", "coffee", "motorcycle_left")


def natural_images() -> dict[str, np.ndarray]:
    try:
        import skimage.data
    except ImportError:
        print("(scikit-image not installed: natural images skipped)")
        return {}
    folder = Path(skimage.data.__file__).parent  # the PNGs its wheel ships (read directly: no download)
    out = {}
    for name in SKIMAGE:
        bgr = cv2.imread(str(folder / f"{name}.png"), cv2.IMREAD_COLOR)
        if bgr is not None:
            out[name] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return out


def agora_sample_images(n: int) -> dict[str, np.ndarray]:
    from pmmd.converters.agora.sample import write_sample

    tmp = Path(tempfile.mkdtemp())
    root = write_sample(tmp / "agora", num_images=n)
    out = {}
    for p in sorted((root / "images").rglob("*.png"))[:n]:
        out[f"agora-sample/{p.stem[-20:]}"] = cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB)
    return out


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def table(images: dict[str, np.ndarray], qualities: list[int]) -> dict[str, dict[int, tuple[float, float]]]:
    """name -> quality -> (kB per 1280 x 720 image, PSNR dB)."""
    out = {}
    for name, img in images.items():
        row = {}
        for q in qualities:
            buf = encode_jpeg(img, q)
            kb = len(buf) * PIXELS_720 / (img.shape[0] * img.shape[1]) / 1000
            row[q] = (kb, psnr(img, decode_jpeg(buf)))
        out[name] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--qualities", type=int, nargs="+", default=[75, 80, 85, 90, 92, 95, 98])
    ap.add_argument("--agora-images", type=int, default=4)
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table (as in docs/shard-format.md)")
    args = ap.parse_args()
    qs = args.qualities
    groups = {"natural": table(natural_images(), qs), "agora-sample": table(agora_sample_images(args.agora_images), qs)}
    rows = [(n, r) for g in groups.values() for n, r in g.items()]
    for label, g in groups.items():
        if g:
            rows.append((f"mean, {label}", {q: tuple(np.mean([r[q][k] for r in g.values()]) for k in (0, 1))
                                             for q in qs}))
    if args.markdown:
        print("| image | " + " | ".join(f"q{q}" for q in qs) + " |")
        print("|---|" + "---|" * len(qs))
        for name, r in rows:
            print(f"| {name} | " + " | ".join(f"{r[q][0]:.0f} kB, {r[q][1]:.1f} dB" for q in qs) + " |")
        return
    print(f"{'image':34s}" + "".join(f"{'q' + str(q):>16s}" for q in qs))
    for name, r in rows:
        print(f"{name:34s}" + "".join(f"{r[q][0]:7.0f} kB {r[q][1]:4.1f} dB" for q in qs))


if __name__ == "__main__":
    main()
