"""Photometric ops on the resampled image only (targets unchanged): colour jitter and synthetic occluders. They run
on the record :func:`pmmd.augment.core.finish` returned and append their parameters to ``rec["augment"]["ops"]``."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np


_GRAY = np.array([0.299, 0.587, 0.114])


class ColorJitter:
    """Brightness, contrast and saturation factors in [1 - x, 1 + x] and a hue shift in [-hue, hue] (fraction
    of the colour circle), in random order, on the valid (non-padded) pixels.

    brightness: x -> b x; contrast: x -> c (x - m) + m with m the mean over valid pixels and channels of the
    current image; saturation: x -> s x + (1 - s) gray(x) (gray = 0.299 R + 0.587 G + 0.114 B); hue: the
    uint8 HSV hue channel (0..179) shifted by round(h 180), cyclically. Computed on uint8 with one colour
    transform per run of brightness/contrast/saturation: those three are affine colour maps (saturation
    commutes with the per-value affine ones, and the contrast mean follows from the channel means in closed
    form), so a run is a single 3x4 matrix (a lookup table when it has no saturation), rounded to uint8 once;
    the hue step is a uint8 HSV table lookup on the image rounded to uint8 (skipped when the shift rounds to 0).
    When the valid pixels fill a box (a fitted, padded or cropped canvas) only that box is worked on, unmasked.
    """

    def __init__(self, p: float = 0.8, brightness: float = 0.2, contrast: float = 0.2, saturation: float = 0.2,
                 hue: float = 0.02) -> None:
        self.p, self.b, self.c, self.s, self.h = float(p), float(brightness), float(contrast), float(saturation), float(hue)

    def __call__(self, rec: dict[str, Any], rng: np.random.Generator) -> None:
        if rng.random() >= self.p:
            return
        fac = {"b": rng.uniform(1 - self.b, 1 + self.b), "c": rng.uniform(1 - self.c, 1 + self.c),
               "s": rng.uniform(1 - self.s, 1 + self.s), "h": rng.uniform(-self.h, self.h)}
        order = rng.permutation(4)
        img = np.ascontiguousarray(rec["image"])
        rows, cols, mask = valid_region(rec["valid"])
        src = img[rows, cols]
        out = src
        run: list[int] = []
        for op in (list(order) + [None]) if src.size else []:
            if op is None or (op == 3 and self.h > 0):
                if run:
                    out = _affine_run(out, run, fac, mask)
                    run = []
                if op is not None:
                    out = _hue_shift(out, int(round(fac["h"] * 180)))
            elif op != 3:
                run.append(int(op))
        if out is not src:
            if mask is not None:
                cv2.copyTo(out, mask, img)
            elif src.shape == img.shape:
                img = out
            else:
                src[...] = out
        rec["image"] = img
        rec["augment"]["ops"].append({"op": "color_jitter", **{k: float(v) for k, v in fac.items()}})


def valid_region(valid: np.ndarray) -> tuple[slice, slice, np.ndarray | None]:
    """``(rows, cols, mask)``: the bounding box of the valid pixels and, unless they fill it (the usual fitted /
    padded / cropped canvas), their uint8 mask over the whole image (then the box is the whole image)."""
    m = valid.view(np.uint8)
    x, y, w, h = cv2.boundingRect(m)
    if cv2.countNonZero(m) == w * h:
        return slice(y, y + h), slice(x, x + w), None
    return slice(None), slice(None), m


def _affine_run(img: np.ndarray, run: list[int], fac: dict[str, float], mask: np.ndarray | None) -> np.ndarray:
    """Brightness (0), contrast (1), saturation (2) in the order of ``run`` as one colour map, rounded once."""
    # per-channel means over the valid pixels, carried through the ops in closed form (float64)
    mean = np.array(cv2.mean(img, mask=mask)[:3]) if 1 in run else np.zeros(3)
    M, t = np.eye(3), np.zeros(3)  # x -> M x + t
    for op in run:
        if op == 0:
            a, b = fac["b"], 0.0
        elif op == 1:
            m = float(mean.mean())
            a, b = fac["c"], (1.0 - fac["c"]) * m
        else:
            S = fac["s"] * np.eye(3) + (1.0 - fac["s"]) * np.outer(np.ones(3), _GRAY)
            M, t, mean = S @ M, S @ t, S @ mean
            continue
        M, t, mean = a * M, a * t + b, a * mean + b
    if 2 not in run:  # per-value map: a lookup table
        lut = np.clip(np.rint(M[0, 0] * np.arange(256) + t[0]), 0, 255).astype(np.uint8)
        return cv2.LUT(img, lut)
    # float32 transform, rounded and saturated once (cv2.transform on uint8 is fixed point: off by one level on
    # a few % of pixels)
    f = cv2.transform(np.float32(img), np.concatenate([M, t[:, None]], 1).astype(np.float32))
    return cv2.addWeighted(f, 1.0, f, 0.0, 0.0, dtype=cv2.CV_8U)


def _hue_shift(img: np.ndarray, shift: int) -> np.ndarray:
    if shift % 180 == 0:
        return img
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    lut = np.arange(256, dtype=np.uint8)
    lut[:180] = (np.arange(180) + shift) % 180
    cv2.insertChannel(cv2.LUT(cv2.extractChannel(hsv, 0), lut), hsv, 0)  # 1-channel LUT: 1.5x the 3-channel's speed
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


class SyntheticOcclusion:
    """Paste up to ``max_count`` random rectangles (flat colour plus noise) of side ``size`` x the image's short
    side, each centred inside a random person's visible box when there is one. Image only: the bodies' depth,
    instance map and boxes stay those of the bodies, which is what the detector must learn to recover."""

    def __init__(self, p: float = 0.0, max_count: int = 3, size=(0.05, 0.2)) -> None:
        self.p, self.max_count, self.size = float(p), int(max_count), tuple(map(float, size))

    def __call__(self, rec: dict[str, Any], rng: np.random.Generator) -> None:
        if rng.random() >= self.p:
            return
        img = rec["image"]
        h, w = img.shape[:2]
        boxes = rec["bbox_visible"][np.isfinite(rec["bbox_visible"]).all(1)]
        placed = []
        for _ in range(int(rng.integers(1, self.max_count + 1))):
            side = rng.uniform(*self.size, 2) * min(h, w)
            if len(boxes):
                b = boxes[rng.integers(len(boxes))]
                c = rng.uniform(b[:2], b[2:])
            else:
                c = rng.uniform((0, 0), (w, h))
            x0, y0 = (c - side / 2).astype(int)
            x1, y1 = (c + side / 2).astype(int)
            x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
            if x1 <= x0 or y1 <= y0:
                continue
            patch = rng.uniform(0, 255, 3) + rng.normal(0, 12, (y1 - y0, x1 - x0, 3))
            img[y0:y1, x0:x1] = np.clip(patch, 0, 255).astype(np.uint8)
            placed.append((x0, y0, x1, y1))
        rec["augment"]["ops"].append({"op": "occlusion", "boxes": placed})
