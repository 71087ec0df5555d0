"""Cost of the truncated-image check (pmmd.converters.images.incomplete_image) against decoding the same image.

Run: ``.venv/bin/python benchmarks/bench_image_check.py [--size 1920x1080] [--reps 30]``. Encodes one textured
image as JPEG (3DPW frames) and PNG (AGORA), then times, on the same bytes: the check on a complete file (the
end-of-image marker test every image pays), ``cv2.imdecode`` (what the converter does next), and the slow path
(a complete file with bytes appended after its end, checked by a full Pillow decode). Prints the ratio check /
decode next to absolute milliseconds; numbers from one run only are comparable on a shared machine.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from pmmd.converters.images import incomplete_image
from timing import run_times  # benchmarks/timing.py (scripts run from this folder)


def _best(fn, reps: int) -> float:
    return min(run_times(fn, reps, warmup=False))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--reps", type=int, default=30)
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), (0, 0), 3)
    for ext, params in ((".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95]), (".png", [])):
        data = cv2.imencode(ext, img, params)[1].tobytes()
        buf = np.frombuffer(data, np.uint8)
        check = _best(lambda: incomplete_image(data), a.reps)
        decode = _best(lambda: cv2.imdecode(buf, cv2.IMREAD_COLOR), a.reps)
        trailer = data + b"trailer"
        slow = _best(lambda: incomplete_image(trailer), max(3, a.reps // 5))
        assert incomplete_image(data) is None and incomplete_image(data[: len(data) // 2]) is not None
        print(f"{ext[1:]} {w}x{h} ({len(data) / 1e6:.2f} MB): check {check * 1e3:.4f} ms, decode {decode * 1e3:.2f} ms, "
              f"check/decode {check / decode:.2e}; slow path (data after the end marker) {slow * 1e3:.2f} ms "
              f"= {slow / decode:.2f} x decode")


if __name__ == "__main__":
    main()
