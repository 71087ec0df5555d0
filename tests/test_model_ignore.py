"""Ignore regions and unlabelled pixels in training: the RPN and the box head never sample a negative inside an
ignore region (IoF > ignore_iof) and keep a labelled person's positives; padding rows of collate_padded's
ignore_boxes do not count."""

from __future__ import annotations

import pytest
import torch
from torchvision.models.detection.image_list import ImageList
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.models.detection.rpn import RegionProposalNetwork

from pmmd.model.detector import IGNORED, box_iof, ignore_negatives, ignore_regions

from model_helpers import one_thread, small_model, step2_batch  # noqa: F401  (fixtures)

THRESH = 0.5


@pytest.fixture(scope="module", autouse=True)
def _threads(one_thread):  # noqa: F811
    yield


@pytest.fixture(scope="module")
def model():
    return small_model()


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


def test_rpn_never_samples_a_negative_inside_an_ignore_region(model, step2_batch):  # noqa: F811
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
    a0, ins0 = anchors[0], inside(anchors[0], det[0])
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


def test_box_head_never_samples_a_negative_inside_an_ignore_region(model, step2_batch):  # noqa: F811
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


def test_training_step_with_ignore_regions(model, step2_batch):  # noqa: F811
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
