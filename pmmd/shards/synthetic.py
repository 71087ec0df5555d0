"""Synthetic records for tests and benchmarks: photo-like images, ellipse "bodies" with depth and instance maps."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from pmmd.record import empty_persons


def synthetic_record(
    rng: np.random.Generator,
    h: int = 512,
    w: int = 832,
    num_persons: int = 10,
    *,
    num_joints2d: int = 24,
    num_joints3d: int = 24,
    dataset: str = "synthetic",
    split: str = "train",
    source: str = "images/000000.png",
) -> dict[str, Any]:
    """A valid record with every field filled with random but plausible values."""
    # Image: smooth random background with texture and noise, so JPEG sizes resemble photographs.
    small = rng.uniform(0, 255, (max(2, h // 32), max(2, w // 32), 3)).astype(np.float32)
    img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    img += rng.normal(0, 6, (h, w, 3)).astype(np.float32)
    depth = np.zeros((h, w), np.float32)
    instance = np.zeros((h, w), np.uint8)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    p = empty_persons(num_joints2d, num_joints3d, num_persons)
    for k in range(num_persons):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        a, b = w * rng.uniform(0.01, 0.08), h * rng.uniform(0.04, 0.33)
        z = rng.uniform(2.0, 25.0)
        r = ((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2
        m = r < 1
        d = z - 0.25 * np.sqrt(np.clip(1 - r, 0, 1))
        upd = m & ((depth == 0) | (d < depth))
        depth[upd] = d[upd]
        instance[upd] = k + 1
        img[m] = 0.6 * img[m] + 0.4 * rng.uniform(0, 255, 3)
        p["bbox_body"][k] = (cx - a, cy - b, cx + a, cy + b)
        p["pelvis"][k] = (rng.uniform(-5, 5), rng.uniform(-3, 3), z)
    f = rng.uniform(0.8, 1.5) * w
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], np.float64)
    for name in ("global_orient", "body_pose", "transl"):
        p[name] = rng.normal(0, 0.3, p[name].shape).astype(np.float32)
    p["betas"][:, :10] = rng.normal(0, 1, (num_persons, 10))
    p["is_kid"] = rng.random(num_persons) < 0.2
    p["betas"][p["is_kid"], 10] = rng.uniform(0, 1, int(p["is_kid"].sum()))
    p["gender"] = rng.integers(0, 3, num_persons).astype(np.int8)
    p["person_id"] = np.arange(num_persons, dtype=np.int32)
    p["joints2d"] = np.concatenate([rng.uniform(0, w, (num_persons, num_joints2d, 2)),
                                    rng.uniform(0, 1, (num_persons, num_joints2d, 1))], -1).astype(np.float32)
    p["joints3d"] = rng.normal(0, 1, p["joints3d"].shape).astype(np.float32)
    for k in range(num_persons):
        ys, xs = np.nonzero(instance == k + 1)
        p["visible_pixels"][k] = ys.size
        if ys.size:
            p["bbox_visible"][k] = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    p["truncation"] = rng.uniform(0, 0.5, num_persons).astype(np.float32)
    p["occlusion"] = rng.uniform(0, 1, num_persons).astype(np.float32)
    p["occlusion_source"][::2] = rng.uniform(0, 1, p["occlusion_source"][::2].shape)
    p["is_valid"] = rng.random(num_persons) < 0.9
    for name in ("has_smpl", "has_transl", "has_joints2d", "has_joints3d"):
        p[name] = rng.random(num_persons) < 0.8
    p["reproj_error"] = rng.uniform(0, 2, num_persons).astype(np.float32)
    p["reproj_error"][::3] = np.nan
    p["joints3d_error"] = rng.uniform(0, 0.05, num_persons).astype(np.float32)
    p["joints3d_error"][1::3] = np.nan
    return dict(
        image=np.clip(img, 0, 255).astype(np.uint8),
        K=K,
        image_size=np.array([h, w], np.int32),
        dataset=dataset,
        split=split,
        source=source,
        depth=depth,
        instance=instance,
        **p,
    )
