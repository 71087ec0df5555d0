"""Augmentation test helpers: draws of the Step-2 pipeline over every sample image and seed, instance-map interiors."""

from __future__ import annotations

import cv2
import numpy as np

from pmmd.augment import Pipeline, sample_rng

SEEDS = range(6)  # x 8 sample images = 48 independent draws per property


def interior(inst: np.ndarray, k: int = 5) -> np.ndarray:
    ker = np.ones((k, k), np.uint8)
    return (cv2.erode(inst, ker) == cv2.dilate(inst, ker)) & (inst > 0) & (inst < 255)


def augmented(ds, bodies, cfg, seeds=SEEDS):
    pipe = Pipeline(cfg, bodies)
    for i in range(len(ds)):
        rec = ds[i]
        for s in seeds:
            yield rec, pipe(rec, sample_rng(7, s, i))
