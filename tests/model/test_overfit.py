"""A short overfit of the small PMMD on Step-1 crops of the built-in sample (CPU): the total loss falls by at
least half and the pelvis error of the matched detections falls."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchvision.ops import box_iou

from tests.helpers.model import deterministic_step1, small_model

ITERATIONS = 25


def matched_pelvis_error(model, images, targets) -> float:
    """Mean canonical-pelvis error (m) of each GT person's best-IoU detection."""
    model.eval()
    with torch.no_grad():
        out = model(images, targets)
    model.train()
    err = []
    for o, t in zip(out, targets):
        if len(o["boxes"]) and len(t["boxes"]):
            j = box_iou(t["boxes"].float(), o["boxes"]).argmax(1)
            err += (o["pelvis"][j] - t["pelvis_canonical"]).norm(dim=1).tolist()
        else:
            err += [float("nan")] * len(t["boxes"])
    return float(np.mean(err))


@pytest.mark.slow
def test_small_model_overfits_a_few_crops(agora_sample, one_thread):
    from pmmd.data import Step1CropDataset, collate

    d = Step1CropDataset(agora_sample, deterministic_step1())
    images, targets = collate([d[i] for i in (0, 7, 14, 21)])
    model = small_model(box_head={"score_thresh": 0.0})  # every GT person has a detection to match
    before = matched_pelvis_error(model, images, targets)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    curve = []
    for _ in range(ITERATIONS):
        losses = model(images, targets)
        total = sum(losses.values())
        opt.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 35.0)  # CRMH's clip
        opt.step()
        curve.append(float(total.detach()))
    after = matched_pelvis_error(model, images, targets)
    print(f"total loss {curve[0]:.3f} -> {np.mean(curve[-3:]):.3f}; curve {np.round(curve, 3).tolist()}; "
          f"matched pelvis error {before:.3f} m -> {after:.3f} m")
    assert np.mean(curve[-3:]) <= 0.5 * curve[0], curve
    assert np.isfinite(after) and after < before
