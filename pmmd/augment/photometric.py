"""Photometric ops on the resampled image only (targets unchanged): colour jitter and synthetic occluders."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np


class ColorJitter:
    """Brightness, contrast and saturation factors in [1 - x, 1 + x] and a hue shift in [-hue, hue] (fraction
    of the colour circle), in random order, on the valid (non-padded) pixels."""

    def __init__(self, p: float = 0.8, brightness: float = 0.2, contrast: float = 0.2, saturation: float = 0.2,
                 hue: float = 0.02) -> None:
        self.p, self.b, self.c, self.s, self.h = float(p), float(brightness), float(contrast), float(saturation), float(hue)

    def __call__(self, rec: dict[str, Any], rng: np.random.Generator) -> None:
        if rng.random() >= self.p:
            return
        img = rec["image"].astype(np.float32)
        valid = rec["valid"]
        fac = {"b": rng.uniform(1 - self.b, 1 + self.b), "c": rng.uniform(1 - self.c, 1 + self.c),
               "s": rng.uniform(1 - self.s, 1 + self.s), "h": rng.uniform(-self.h, self.h)}
        for op in rng.permutation(4):
            if op == 0:
                img *= fac["b"]
            elif op == 1:
                mean = float(img[valid].mean()) if valid.any() else 0.0
                img = (img - mean) * fac["c"] + mean
            elif op == 2:
                gray = img @ np.array([0.299, 0.587, 0.114], np.float32)
                img = (img - gray[..., None]) * fac["s"] + gray[..., None]
            elif self.h > 0:
                hsv = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_RGB2HSV)
                hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + int(round(fac["h"] * 180))) % 180).astype(np.uint8)
                img = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).astype(np.float32)
        out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        rec["image"] = np.where(valid[..., None], out, rec["image"])
        rec["_ops"].append({"op": "color_jitter", **{k: float(v) for k, v in fac.items()}})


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
        rec["_ops"].append({"op": "occlusion", "boxes": placed})
