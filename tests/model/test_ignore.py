"""Ignore regions and unlabelled pixels in training: the RPN and the box head never sample a negative inside an
ignore region (IoF > ignore_iof) and keep a labelled person's positives; padding rows of collate_padded's
ignore_boxes do not count; the mask and depth losses do not see the GT at unlabelled pixels (instance 255)."""

from __future__ import annotations

import pytest
import torch
from torchvision.models.detection.image_list import ImageList
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.models.detection.rpn import RegionProposalNetwork

from pmmd.model import losses as L
from pmmd.model.depth_head import canonical_depth_factor, depth_loss
from pmmd.model.detector import IGNORED, box_iof, ignore_negatives, ignore_regions
from pmmd.model.poolers import cp_roi_labelled_mask_targets, cp_roi_mask_targets
from pmmd.record import INSTANCE_UNLABELLED

from tests.helpers.model import small_model

pytestmark = pytest.mark.usefixtures("one_thread")

THRESH = 0.5


def grown(box: torch.Tensor, share: float) -> torch.Tensor:
    """An xyxy box grown by ``share`` of its size on every side."""
    wh = box[2:] - box[:2]
    return torch.cat([box[:2] - share * wh, box[2:] + share * wh])


def detection_targets(batch):
    """The targets the detector sees, with ignore regions in image 0: one around (in front of which stands) its
    labelled person 0, one over a free corner of the canvas, and a padding row (``ignore_valid`` False) over the
    whole canvas that must not count; image 1 has none."""
    images, targets = batch
    h, w = images.shape[-2:]
    out = []
    for i, t in enumerate(targets):
        boxes = t["boxes"].float()
        d = {"boxes": boxes, "labels": torch.ones(len(boxes), dtype=torch.int64)}
        if i == 0:
            d["ignore_boxes"] = torch.stack([grown(boxes[0], 0.25), torch.tensor([0.0, 0.0, 200.0, 160.0]),
                                             torch.tensor([0.0, 0.0, float(w), float(h)])])
            d["ignore_valid"] = torch.tensor([True, True, False])
        out.append(d)
    return out


def inside(boxes: torch.Tensor, target: dict) -> torch.Tensor:
    """(N,) bool: the box lies mostly inside one of the target's (valid) ignore regions."""
    g = ignore_regions(target)
    return box_iof(boxes, g).amax(1) > THRESH if len(g) else torch.zeros(len(boxes), dtype=torch.bool)


def test_box_iof_and_ignore_regions():
    boxes = torch.tensor([[0.0, 0.0, 10.0, 10.0], [5.0, 5.0, 15.0, 15.0], [3.0, 3.0, 3.0, 8.0]])
    regions = torch.tensor([[0.0, 0.0, 10.0, 10.0], [-10.0, -10.0, 100.0, 100.0]])
    iof = box_iof(boxes, regions)
    assert iof.tolist() == [[1.0, 1.0], [0.25, 1.0], [0.0, 0.0]]  # no area: never inside
    lab = torch.tensor([0, 0, 1])
    assert ignore_negatives(lab, boxes, regions[:1], 0.2).tolist() == [IGNORED, IGNORED, 1]
    assert ignore_negatives(lab, boxes, regions[:1], 0.25).tolist() == [IGNORED, 0, 1]  # IoF must be above
    assert ignore_negatives(lab, boxes, regions[:1], 1.0).tolist() == [0, 0, 1]  # 1: off
    t = {"ignore_boxes": torch.tensor([[0, 0, 5, 5], [1, 1, 1, 4], [0, 0, float("nan"), 3], [0, 0, 9, 9.0]]),
         "ignore_valid": torch.tensor([True, True, True, False])}
    assert ignore_regions(t).tolist() == [[0, 0, 5, 5]]  # padding, no area and non-finite rows dropped
    assert ignore_regions({}).shape == (0, 4)


def test_ignore_iof_is_a_model_config_key():
    m = small_model(rpn={"ignore_iof": 0.7}, box_head={"ignore_iof": 0.9})
    assert (m.rpn.ignore_iof, m.roi_heads.ignore_iof) == (0.7, 0.9)
    assert small_model().rpn.ignore_iof == THRESH and small_model().roi_heads.ignore_iof == THRESH
    with pytest.raises(ValueError, match="ignore_iof"):
        small_model(rpn={"ignore_iof": 1.5})


def test_rpn_never_samples_a_negative_inside_an_ignore_region(model, step2_batch):
    images, _ = step2_batch
    det = detection_targets(step2_batch)
    with torch.no_grad():
        x = model.normalize(images)
        feats = list(model.backbone(x).values())
        anchors = model.rpn.anchor_generator(ImageList(x, [tuple(x.shape[-2:])] * len(x)), feats)
    plain, _ = RegionProposalNetwork.assign_targets_to_anchors(model.rpn, anchors, det)
    labels, _ = model.rpn.assign_targets_to_anchors(anchors, det)
    for a, t, p, lab in zip(anchors, det, plain, labels):
        ins = inside(a, t)
        assert torch.equal(lab == 1, p == 1)  # every positive of a labelled person is kept
        assert torch.equal(lab == 0, (p == 0) & ~ins)  # the negatives inside a region (and only they) are gone
        assert torch.equal(lab == -1, (p == -1) | ((p == 0) & ins))
    ins0 = inside(anchors[0], det[0])
    assert int(((plain[0] == 0) & ins0).sum()) > 1000  # the regions hold many would-be negatives
    assert bool((plain[0] == 1)[ins0].any())  # and person 0's positives lie inside its region: kept
    # without the padding row: the same labels (it is not an ignore region)
    nopad = [dict(det[0], ignore_boxes=det[0]["ignore_boxes"][:2], ignore_valid=det[0]["ignore_valid"][:2])] + det[1:]
    assert torch.equal(model.rpn.assign_targets_to_anchors(anchors, nopad)[0][0], labels[0])
    for seed in range(5):  # what the sampler draws
        torch.manual_seed(seed)
        pos, neg = model.rpn.fg_bg_sampler(labels)
        assert not bool(ins0[neg[0].bool()].any())
        assert int(neg[0].sum()) == model.rpn.fg_bg_sampler.batch_size_per_image - int(pos[0].sum())
        torch.manual_seed(seed)
        assert bool(ins0[model.rpn.fg_bg_sampler(plain)[1][0].bool()].any())  # torchvision's own would


def random_proposals(n: int, size: tuple[int, int], seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    h, w = size
    c = torch.rand(n, 2, generator=g) * torch.tensor([w, h])
    wh = torch.rand(n, 2, generator=g) * 200 + 8
    return torch.cat([c - wh / 2, c + wh / 2], 1)


def test_box_head_never_samples_a_negative_inside_an_ignore_region(model, step2_batch):
    images, _ = step2_batch
    size = tuple(images.shape[-2:])
    det = detection_targets(step2_batch)
    heads = model.roi_heads
    props = [random_proposals(4000, size, i) for i in range(len(det))]
    gt = [t["boxes"] for t in det]
    with_gt = heads.add_gt_proposals(props, gt)
    _, plain = RoIHeads.assign_targets_to_proposals(heads, with_gt, gt, [t["labels"] for t in det])
    _, labels = heads.assign_targets_to_proposals(with_gt, gt, [t["labels"] for t in det],
                                                  [ignore_regions(t) for t in det])
    for p, t, ref, lab in zip(with_gt, det, plain, labels):
        ins = inside(p, t)
        assert torch.equal(lab == 1, ref == 1)
        assert torch.equal(lab == 0, (ref == 0) & ~ins)
    ins0 = inside(with_gt[0], det[0])
    assert int(((plain[0] == 0) & ins0).sum()) > 100 and bool((plain[0] == 1)[ins0].any())
    for seed in range(5):
        torch.manual_seed(seed)
        sp, matched, lab, reg = heads.select_training_samples(props, det)
        assert len(sp[0]) == heads.fg_bg_sampler.batch_size_per_image
        assert not bool(inside(sp[0][lab[0] == 0], det[0]).any())
        assert bool((lab[0] == 1).any()) and bool((lab[0] >= 0).all())
        assert torch.equal(matched[0][lab[0] == 1], box_match(sp[0][lab[0] == 1], gt[0]))
        torch.manual_seed(seed)
        sp, _, lab, _ = RoIHeads.select_training_samples(heads, props, det)
        assert bool(inside(sp[0][lab[0] == 0], det[0]).any())  # torchvision's own would


def box_match(boxes: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    from torchvision.ops import box_iou

    return box_iou(gt, boxes).argmax(0)


def test_training_step_with_ignore_regions(model, step2_batch):
    images, targets = step2_batch
    det = detection_targets(step2_batch)
    targets = [dict(t, **{k: d[k] for k in ("ignore_boxes", "ignore_valid") if k in d}) for t, d in zip(targets, det)]
    torch.manual_seed(0)
    model.train()
    losses = model(images, targets)
    assert all(torch.isfinite(v) for v in losses.values())
    # an image whose only box is an ignore region: no positives, no negatives inside it
    empty = [dict(t, boxes=t["boxes"][:0]) for t in targets]
    assert all(torch.isfinite(v) for v in model(images, empty).values())


# ---------------------------------------------------------------- pixel losses


def test_depth_loss_leaves_unlabelled_pixels_out():
    g = torch.Generator().manual_seed(0)
    gt = torch.rand(2, 24, 32, generator=g) * 5 + 1
    gt[:, :, :6] = 0  # background
    un = torch.zeros(2, 24, 32, dtype=torch.bool)
    un[0, 4:12, 8:20] = True
    un[1, :, 26:] = True
    K = torch.eye(3).expand(2, 3, 3) * torch.tensor([900.0, 900.0, 1.0])[:, None]
    pred = torch.rand(2, 1, 6, 8, generator=g).requires_grad_(True)
    base = depth_loss(pred, gt, K, unlabelled=un)
    other = gt.clone()
    other[un] = torch.rand(int(un.sum()), generator=g) * 30  # any depth there, also where there was none
    other[0, 5, 9] = float("nan")
    assert depth_loss(pred, other, K, unlabelled=un).item() == base.item()
    assert depth_loss(pred, other, K).item() != base.item()  # without the mask those pixels count
    labelled = gt.clone()
    labelled[0, 20, 10] += 1.0
    assert depth_loss(pred, labelled, K, unlabelled=un).item() != base.item()
    # the mean |error| over the labelled body pixels; a NaN at an unlabelled pixel reaches no gradient
    up = torch.nn.functional.interpolate(pred.detach(), size=(24, 32), mode="bilinear", align_corners=False)[:, 0]
    body = (gt > 0) & ~un
    want = (up - gt * canonical_depth_factor(K)[:, None, None]).abs()[body].mean()
    assert base.item() == pytest.approx(want.item(), rel=1e-6)
    depth_loss(pred, other, K, unlabelled=un).backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    nothing = depth_loss(pred, gt, K, unlabelled=torch.ones_like(un))
    assert nothing.item() == 0.0
    with pytest.raises(ValueError, match="unlabelled"):
        depth_loss(pred, gt, K, unlabelled=un[0])


def test_labelled_mask_targets_ignore_the_masks_at_unlabelled_pixels():
    H, W = 40, 60
    g = torch.Generator().manual_seed(1)
    masks = torch.rand(3, H, W, generator=g) > 0.5
    boxes = torch.tensor([[5.0, 5.0, 30.0, 35.0], [10.0, 2.0, 50.0, 20.0], [0.0, 0.0, 60.0, 40.0]])
    index = torch.tensor([2, 0, 1])
    valid = torch.tensor([3.0, 1.0, 55.0, 38.0])
    none = torch.zeros(H, W, dtype=torch.bool)
    t, w = cp_roi_labelled_mask_targets(masks, none, boxes, 7, valid, 0.1, index=index)
    torch.testing.assert_close(t, cp_roi_mask_targets(masks, boxes, 7, valid, 0.1, index=index), atol=0, rtol=0)
    assert bool((w == 1).all())
    un = torch.zeros(H, W, dtype=torch.bool)
    un[10:30, 20:45] = True
    t, w = cp_roi_labelled_mask_targets(masks, un, boxes, 7, valid, 0.1, index=index)
    other = masks.clone()
    other[:, un] = ~other[:, un]
    t2, w2 = cp_roi_labelled_mask_targets(other, un, boxes, 7, valid, 0.1, index=index)
    assert torch.equal(t, t2) and torch.equal(w, w2)
    assert float(w.min()) == 0.0 and 0 < float(w.mean()) < 1 and 0 <= float(t.min()) and float(t.max()) <= 1
    # a bin that reads labelled pixels only keeps the plain target
    plain = cp_roi_mask_targets(masks & ~un, boxes, 7, valid, 0.1, index=index)
    assert torch.equal(t[w == 1], plain[w == 1])
    # a full-weight mask loss is the plain mean; a bin of weight 0 counts nothing
    logits = torch.randn(3, 1, 7, 7, generator=g)
    assert float(L.loss_mask(logits, t, torch.ones_like(w))) == pytest.approx(float(L.loss_mask(logits, t)))
    far = logits.clone()
    far[:, 0][w == 0] = 50.0
    assert float(L.loss_mask(far, t, w)) == pytest.approx(float(L.loss_mask(logits, t, w)), abs=1e-6)
    assert float(L.loss_mask(logits, t, torch.zeros_like(w))) == 0.0


def with_unlabelled_patch(batch):
    """Step-2 batch whose image 0 has a patch of unlabelled pixels (instance 255, with a body depth) over the
    background and person 1 beside person 0, as a rejected body in front would leave; masks follow."""
    images, targets = batch
    out = []
    for i, t in enumerate(targets):
        t = dict(t)
        if i == 0:
            inst, depth = t["instance"].clone(), t["depth"].clone()
            x0, y0, x1, y1 = (int(v) for v in t["boxes"][0].tolist())
            patch = torch.zeros_like(inst, dtype=torch.bool)
            patch[max(y0, 0):max(y1, 0), max(x0, 0):max((x0 + x1) // 2, 0)] = True
            patch &= inst != 1
            inst[patch] = INSTANCE_UNLABELLED
            depth[patch & (depth == 0)] = 4.0
            t["instance"], t["depth"] = inst, depth
            t["masks"] = inst[None] == torch.arange(1, len(t["boxes"]) + 1, dtype=torch.uint8)[:, None, None]
        out.append(t)
    return images, out


def pixel_losses(model, batch):
    torch.manual_seed(0)
    model.train()
    with torch.no_grad():
        got = model(*batch)
    return {k: float(got[k]) for k in ("loss_mask", "loss_depth")}


@pytest.mark.parametrize("which", ["step2", "step1"])
def test_mask_and_depth_losses_do_not_see_unlabelled_pixels(model, which, step2_batch, step1_batch):
    images, targets = with_unlabelled_patch(step2_batch) if which == "step2" else step1_batch
    un = [t["instance"] == INSTANCE_UNLABELLED for t in targets]
    assert int(un[0].sum()) > 1000 and bool((targets[0]["depth"][un[0]] > 0).any())
    base = pixel_losses(model, (images, targets))
    changed = []
    for t, u in zip(targets, un):
        t = dict(t, depth=t["depth"].clone(), masks=t["masks"].clone())
        t["depth"][u] = t["depth"][u] * 1.5 + 2.0
        t["masks"][:, u] = True
        changed.append(t)
    assert pixel_losses(model, (images, changed)) == base
    # the labelled pixels do count
    lab = [dict(t, depth=t["depth"] * 1.2) for t in targets]
    assert pixel_losses(model, (images, lab))["loss_depth"] != base["loss_depth"]
    lab = [dict(t, masks=torch.zeros_like(t["masks"])) for t in targets]
    assert pixel_losses(model, (images, lab))["loss_mask"] != base["loss_mask"]
