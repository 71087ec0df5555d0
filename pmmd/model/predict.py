"""Inference on arbitrary images: letterbox into the canvas (exact K update), detect, convert the canonical
predictions back to the true camera of each image (metres, its K)."""

from __future__ import annotations

from typing import Any, Sequence

import cv2
import numpy as np
import torch

from pmmd.geometry import from_canonical_focal, pad_K, resize_K


def letterbox(image: np.ndarray, K: np.ndarray, canvas: tuple[int, int]) -> dict[str, Any]:
    """Resize (aspect kept) and centre-pad an image into the canvas; K updated exactly (pmmd.geometry)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"images must be H x W x 3 uint8 RGB arrays, got {image.shape} {image.dtype}")
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a finite 3 x 3 intrinsic matrix with positive focal lengths, got {K.tolist()}")
    h, w = image.shape[:2]
    hc, wc = canvas
    r = min(hc / h, wc / w)
    nh, nw = min(hc, max(1, round(h * r))), min(wc, max(1, round(w * r)))
    interp = cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (nw, nh), interpolation=interp) if (nh, nw) != (h, w) else image
    left, top = (wc - nw) // 2, (hc - nh) // 2
    out = np.zeros((hc, wc, 3), np.uint8)
    out[top:top + nh, left:left + nw] = resized
    return {"image": out, "K": pad_K(resize_K(K, (h, w), (nh, nw)), left, top),
            "valid_box": np.array([left, top, left + nw, top + nh], np.float32),
            "scale": (nw / w, nh / h), "offset": (left, top)}


def to_true_camera(pred: dict[str, np.ndarray], lb: dict[str, Any], canvas: tuple[int, int], f0: float,
                   rest_pelvis: np.ndarray) -> list[dict[str, Any]]:
    """Canvas / canonical-camera predictions of one image -> persons in the image's own pixels and camera."""
    (sx, sy), (left, top) = lb["scale"], lb["offset"]
    pelvis = from_canonical_focal(pred["pelvis"], lb["K"], canvas, f0) if len(pred["pelvis"]) else np.zeros((0, 3))
    b = pred["boxes"]
    bbox = np.stack([(b[:, 0] - left) / sx, (b[:, 1] - top) / sy, (b[:, 2] - left) / sx, (b[:, 3] - top) / sy], 1)
    return [{"bbox": bbox[k], "score": float(pred["scores"][k]), "global_orient": pred["global_orient"][k],
             "body_pose": pred["body_pose"][k], "betas": pred["betas"][k], "transl": pelvis[k] - rest_pelvis[k],
             "pelvis": pelvis[k]} for k in range(len(b))]


@torch.no_grad()
def predict(model, images: Sequence[np.ndarray], K: Sequence[np.ndarray], *, vertices: bool = False,
            score_thresh: float | None = None, batch_size: int = 2) -> list[list[dict[str, Any]]]:
    """Per image a list of persons: bbox (original pixels), score, global_orient (3), body_pose (69), betas (10),
    transl (3) and pelvis (3) in the camera of the given K (metres); ``vertices`` (6890, 3) on request."""
    if len(images) != len(K):
        raise ValueError(f"need one K per image: {len(images)} images, {len(K)} K")
    pc = model.config["predict"]
    canvas = tuple(int(v) for v in pc["canvas"])
    thresh = float(pc["score_thresh"] if score_thresh is None else score_thresh)
    was = model.training
    model.eval()
    dev = next(model.parameters()).device
    body = model.bodies.neutral(dev)
    out: list[list[dict[str, Any]]] = []
    try:
        for s in range(0, len(images), batch_size):
            lbs = [letterbox(im, k, canvas) for im, k in zip(images[s:s + batch_size], K[s:s + batch_size])]
            x = torch.from_numpy(np.stack([lb["image"] for lb in lbs])).permute(0, 3, 1, 2).to(dev)
            vb = torch.from_numpy(np.stack([lb["valid_box"] for lb in lbs])).to(dev)
            for lb, res in zip(lbs, model(x, valid_boxes=vb)):
                keep = res["scores"] >= thresh
                pred = {k: res[k][keep].double().cpu().numpy() for k in
                        ("boxes", "scores", "global_orient", "body_pose", "betas", "pelvis")}
                rest = res["rest_pelvis"][keep].double().cpu().numpy()  # J0(betas), computed once in the model
                persons = to_true_camera(pred, lb, canvas, model.f0, rest)
                if vertices and persons:
                    v = body(*(torch.from_numpy(np.stack([p[k] for p in persons])).float().to(dev)
                               for k in ("betas", "global_orient", "body_pose", "transl")))["vertices"]
                    for p, vk in zip(persons, v.double().cpu().numpy()):
                        p["vertices"] = vk
                out.append(persons)
    finally:
        model.train(was)
    return out
