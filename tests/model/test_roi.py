"""Center-Padding RoI-Align against an independent per-sample reference; the multi-level pooler; mask targets."""

import importlib
import math

import numpy as np
import pytest
import torch
import torchvision

from pmmd.model.cp_roi_align import cp_roi_align
from pmmd.model.poolers import CPRoIPooler, cp_roi_mask_targets


def reference_cp_roi_align(features, rois, s, scale, sr, valid_boxes, margin=0.0):
    """Explicit loops over RoIs, bins and samples with its own bilinear interpolation (float64 numpy).

    Rules written from the spec: square of side max(w, h)(1 + margin) on the box centre; sample at the sub-bin
    centre; pixel (i, j) centred at ((j + .5) / scale, (i + .5) / scale); a sample outside its valid box
    [x1, x2) x [y1, y2) or outside the canvas area the map covers contributes 0; inside, coordinates beyond the
    outermost pixel centres are clamped to them; each bin divides by sr * sr.
    """
    f = features.detach().double().numpy()
    _, c, h, w = f.shape
    out = np.zeros((len(rois), c, s, s))
    for k, (b, x1, y1, x2, y2) in enumerate(rois.double().tolist()):
        b = int(b)
        vx1, vy1, vx2, vy2 = valid_boxes[b].double().tolist()
        side = max(x2 - x1, y2 - y1) * (1.0 + margin)
        left, top = (x1 + x2) / 2 - side / 2, (y1 + y2) / 2 - side / 2
        for by in range(s):
            for bx in range(s):
                acc = np.zeros(c)
                for iy in range(sr):
                    for ix in range(sr):
                        x = left + (bx + (ix + 0.5) / sr) * side / s
                        y = top + (by + (iy + 0.5) / sr) * side / s
                        if not (vx1 <= x < vx2 and vy1 <= y < vy2):
                            continue
                        if not (0 <= x < w / scale and 0 <= y < h / scale):
                            continue
                        u = min(max(x * scale - 0.5, 0.0), w - 1.0)
                        v = min(max(y * scale - 0.5, 0.0), h - 1.0)
                        j0, i0 = int(math.floor(u)), int(math.floor(v))
                        j1, i1 = min(j0 + 1, w - 1), min(i0 + 1, h - 1)
                        du, dv = u - j0, v - i0
                        acc += ((1 - dv) * ((1 - du) * f[b, :, i0, j0] + du * f[b, :, i0, j1])
                                + dv * ((1 - du) * f[b, :, i1, j0] + du * f[b, :, i1, j1]))
                out[k, :, by, bx] = acc / (sr * sr)
    return torch.from_numpy(out)


def _case(scale, seed=0):
    """2 canvas items 96 x 128 (H x W) with different valid boxes; boxes inside, partly outside, far outside,
    tall, wide, tiny, and touching the map edge."""
    g = torch.Generator().manual_seed(seed)
    H, W = 96, 128
    feats = torch.randn(2, 5, int(H * scale), int(W * scale), generator=g)
    valid = torch.tensor([[-10.0, -10.0, 140.0, 100.0], [17.3, 9.6, 101.2, 80.4]])  # item 0: beyond the canvas
    boxes = [
        (0, 30.0, 20.0, 70.0, 60.0),     # inside
        (0, -20.0, 40.0, 30.0, 90.0),    # partly outside left / bottom
        (0, 300.0, -200.0, 340.0, -150.0),  # far outside
        (1, 20.0, 10.0, 30.0, 85.0),     # tall: its square crosses item 1's valid box on the left
        (1, 5.0, 40.0, 120.0, 55.0),     # wide, crossing the valid box
        (1, 60.3, 33.1, 61.0, 33.9),     # tiny
        (0, 100.0, 70.0, 131.0, 99.0),   # over the bottom-right map edge (clamp rim + beyond the map)
        (1, -50.0, -50.0, 200.0, 150.0),  # larger than the canvas
    ]
    return feats, torch.tensor(boxes), valid


@pytest.mark.parametrize("scale", [1 / 4, 1 / 8])
@pytest.mark.parametrize("margin", [0.0, 0.2])
@pytest.mark.parametrize("s,sr", [(7, 2), (4, 3)])
def test_cp_roi_align_matches_reference(scale, margin, s, sr):
    feats, rois, valid = _case(scale)
    got = cp_roi_align(feats, rois, s, scale, sr, valid, margin=margin)
    ref = reference_cp_roi_align(feats, rois, s, scale, sr, valid, margin)
    assert got.shape == (len(rois), feats.shape[1], s, s) and got.dtype == feats.dtype
    torch.testing.assert_close(got.double(), ref, atol=1e-5, rtol=0)
    assert got[2].abs().max() == 0  # far outside the image: all padding
    assert (got[3, :, :, 0] == 0).all() and got[3].abs().sum() > 0  # the tall box's square leaves the valid box


def test_cp_roi_align_tuple_size_float64_and_errors():
    feats, rois, valid = _case(1 / 4)
    a = cp_roi_align(feats.double(), rois, (5, 5), 0.25, 2, valid)
    torch.testing.assert_close(a, reference_cp_roi_align(feats, rois, 5, 0.25, 2, valid), atol=1e-10, rtol=0)
    assert cp_roi_align(feats, rois[:0], 5, 0.25, 2, valid).shape == (0, 5, 5, 5)
    with pytest.raises(ValueError, match="square"):
        cp_roi_align(feats, rois, (5, 7), 0.25, 2, valid)
    with pytest.raises(ValueError, match="batch indices"):
        cp_roi_align(feats, rois + torch.tensor([5.0, 0, 0, 0, 0]), 5, 0.25, 2, valid)
    with pytest.raises(ValueError, match="valid_boxes"):
        cp_roi_align(feats, rois, 5, 0.25, 2, valid[:1])
    with pytest.raises(ValueError, match="sampling_ratio"):
        cp_roi_align(feats, rois, 5, 0.25, 0, valid)


def test_cp_roi_align_chunked_equals_unchunked(monkeypatch):
    mod = importlib.import_module("pmmd.model.cp_roi_align")  # the package re-exports a function of that name

    feats, rois, valid = _case(1 / 4)
    full = cp_roi_align(feats, rois, 7, 0.25, 2, valid)
    monkeypatch.setattr(mod, "CHUNK_ELEMENTS", 1)  # one RoI per grid_sample call
    torch.testing.assert_close(cp_roi_align(feats, rois, 7, 0.25, 2, valid), full, atol=1e-6, rtol=0)


def test_cp_roi_align_edge_rule_clamp_then_zero():
    """Ones on an 8 x 8 map at scale 1 (canvas 8 x 8): samples in the half-pixel rim read 1 (clamped),
    samples beyond the map's extent read 0 even though the valid box is larger than the canvas."""
    feats = torch.ones(1, 1, 8, 8)
    valid = torch.tensor([[-100.0, -100.0, 100.0, 100.0]])
    # square [-1, 9) x [-1, 9), 10 bins of 1 px, 1 sample each at -0.5, 0.5, ..., 8.5
    out = cp_roi_align(feats, torch.tensor([[0.0, -1.0, -1.0, 9.0, 9.0]]), 10, 1.0, 1, valid)[0, 0]
    expect = torch.zeros(10, 10)
    expect[1:9, 1:9] = 1.0
    torch.testing.assert_close(out, expect)
    # torchvision's roi_align replicates the edge up to one pixel outside instead (docs file section 2)
    tv = torchvision.ops.roi_align(feats, torch.tensor([[0.0, -1.0, -1.0, 9.0, 9.0]]), 10, 1.0, 1, aligned=True)[0, 0]
    assert tv[0, 0] == 1.0


def test_tall_box_keeps_the_round_blob_round():
    """A round Gaussian blob centred in a tall box stays round in CP-RoI-Align and is squashed by roi_align."""
    H, W, scale = 256, 256, 0.25
    h, w = int(H * scale), int(W * scale)
    yy, xx = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    cy, cx, sig = 128.0, 120.0, 10.0
    blob = torch.exp(-(((xx / scale - cx) ** 2 + (yy / scale - cy) ** 2) / (2 * sig ** 2))).float()
    feats = blob[None, None]
    box = torch.tensor([[0.0, cx - 25, cy - 75, cx + 25, cy + 75]])  # 50 x 150 px
    valid = torch.tensor([[0.0, 0.0, W, H]])

    def spread(img):
        img = img[0, 0].double()
        ax = torch.arange(img.shape[0], dtype=torch.float64) + 0.5
        m = img.sum()
        my, mx = (img.sum(1) * ax).sum() / m, (img.sum(0) * ax).sum() / m
        vy = (img.sum(1) * (ax - my) ** 2).sum() / m
        vx = (img.sum(0) * (ax - mx) ** 2).sum() / m
        return float(vy.sqrt()), float(vx.sqrt()), float(my), float(mx)

    sy, sx, my, mx = spread(cp_roi_align(feats, box, 28, scale, 2, valid))
    assert abs(sy / sx - 1) < 0.02 and abs(my - 14) < 0.05 and abs(mx - 14) < 0.05
    tsy, tsx, _, _ = spread(torchvision.ops.roi_align(feats, box, 28, scale, 2, aligned=True))
    assert tsx / tsy > 2.5  # the plain RoI stretches x by 3


def test_gradcheck_float64():
    g = torch.Generator().manual_seed(3)
    feats = torch.randn(2, 2, 5, 6, dtype=torch.float64, generator=g, requires_grad=True)
    rois = torch.tensor([[0, 2.0, 3.0, 14.0, 18.0], [1, -4.0, 1.0, 9.0, 7.0], [1, 10.0, 2.0, 23.0, 20.0]],
                        dtype=torch.float64)
    valid = torch.tensor([[0.0, 0.0, 24.0, 20.0], [3.0, 2.0, 20.0, 17.0]], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda f: cp_roi_align(f, rois, 3, 0.25, 2, valid, margin=0.1), (feats,),
                                    fast_mode=True)
    # gradients never reach features only seen by invalid samples: item 1's map outside its valid box
    feats.grad = None
    cp_roi_align(feats, rois, 3, 0.25, 2, valid).sum().backward()
    assert feats.grad[1, :, :, 5].abs().max() == 0  # canvas x in [20, 24): outside item 1's valid box


# ---------------------------------------------------------------- pooler


def _fpn(n=2, c=4, size=(128, 192), seed=0):
    g = torch.Generator().manual_seed(seed)
    H, W = size
    return {str(i): torch.randn(n, c, H // 2 ** (i + 2), W // 2 ** (i + 2), generator=g) for i in range(4)}


def _boxes(size=(128, 192)):
    H, W = size
    b0 = torch.tensor([[10.0, 10.0, 18.0, 40.0], [20.0, 5.0, 140.0, 60.0], [0.0, 0.0, 191.0, 127.0],
                       [50.0, 50.0, 54.0, 53.0], [-30.0, 60.0, 40.0, 130.0], [-100.0, -50.0, 300.0, 150.0],
                       [-300.0, -300.0, 400.0, 300.0]])
    b1 = torch.tensor([[100.0, 20.0, 112.0, 110.0], [30.0, 30.0, 90.0, 45.0]])
    return [b0, b1]


def _levels_formula(boxes, margin, k_min=2, k_max=5):
    side = torch.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]) * (1 + margin)
    k = torch.floor(4 + torch.log2(side / 224) + 1e-6)
    return (k.clamp(k_min, k_max) - k_min).long()


@pytest.mark.parametrize("margin", [0.0, 0.3])
def test_pooler_levels_and_values(margin):
    size = (128, 192)
    feats, boxes = _fpn(size=size), _boxes(size)
    valid = torch.tensor([[0.0, 0.0, 192.0, 128.0], [12.0, 8.0, 170.0, 120.0]])
    pool = CPRoIPooler(output_size=7, sampling_ratio=2, margin=margin)
    out = pool(feats, boxes, size, valid)
    allb = torch.cat(boxes)
    levels = _levels_formula(allb, margin)
    assert torch.equal(pool.levels(boxes, size, feats), levels)
    assert set(levels.tolist()) == {0, 1, 2, 3}  # the case spans all levels
    idx = torch.cat([torch.full((len(b),), i, dtype=torch.float32) for i, b in enumerate(boxes)])
    rois = torch.cat([idx[:, None], allb], 1)
    for k in range(len(allb)):
        lvl = int(levels[k])
        ref = reference_cp_roi_align(feats[str(lvl)], rois[k:k + 1], 7, 1 / 2 ** (lvl + 2), 2, valid, margin)
        torch.testing.assert_close(out[k:k + 1].double(), ref, atol=1e-5, rtol=0)


def test_pooler_plain_mode_is_multiscale_roi_align():
    size = (128, 192)
    feats, boxes = _fpn(size=size), _boxes(size)
    valid = torch.tensor([[0.0, 0.0, 192.0, 128.0], [12.0, 8.0, 170.0, 120.0]])
    tv = torchvision.ops.MultiScaleRoIAlign(["0", "1", "2", "3"], 7, 2)
    ref = tv(feats, boxes, [size, size])
    got = CPRoIPooler(output_size=7, sampling_ratio=2, plain=True)(feats, boxes, size, valid)
    torch.testing.assert_close(got, ref, atol=0, rtol=0)
    assert not torch.allclose(CPRoIPooler(output_size=7, sampling_ratio=2)(feats, boxes, size, valid), ref)


def test_pooler_errors_and_empty():
    size = (128, 192)
    feats = _fpn(size=size)
    valid = torch.zeros(2, 4)
    pool = CPRoIPooler(output_size=7)
    assert pool(feats, [torch.zeros(0, 4), torch.zeros(0, 4)], size, valid).shape == (0, 4, 7, 7)
    with pytest.raises(ValueError, match="feature map"):
        pool({k: v for k, v in feats.items() if k != "2"}, _boxes(size), size, valid)
    with pytest.raises(ValueError, match="scale"):
        pool(feats, _boxes(size), (64, 192), valid)
    with pytest.raises(ValueError, match="boxes"):
        pool(feats, _boxes(size)[:1], size, valid)


# ---------------------------------------------------------------- mask targets


def test_mask_targets_of_a_disc():
    H, W = 96, 128
    yy, xx = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    disc = (xx - 60) ** 2 + (yy - 40) ** 2 < 20 ** 2
    masks = torch.stack([disc, torch.roll(disc, 50, 1)])  # 2nd disc centred at x = 110, cut by the valid box
    boxes = torch.tensor([[40.0, 20.0, 80.0, 60.0], [90.0, 20.0, 130.0, 60.0]])
    boxes[0, 1] -= 20  # a taller box: the square grows, the disc stays round and centred lower
    valid = torch.tensor([0.0, 0.0, 120.0, 96.0])
    t = cp_roi_mask_targets(masks, boxes, 14, valid, margin=0.0, sampling_ratio=2)
    assert t.shape == (2, 14, 14) and t.dtype == torch.float32
    assert 0 <= t.min() and t.max() <= 1
    # disc 0 in a 60-px square from (30, 0): radius 20 px = 14 * 20 / 60 bins, centre at bin (x 7, y 9.33)
    area = float(t[0].sum()) * (60 / 14) ** 2
    assert abs(area - math.pi * 20 ** 2) / (math.pi * 20 ** 2) < 0.03
    ys, xs = torch.meshgrid(torch.arange(14) + 0.5, torch.arange(14) + 0.5, indexing="ij")
    m = t[0].sum()
    assert abs(float((t[0] * xs).sum() / m) - 7.0) < 0.05
    assert abs(float((t[0] * ys).sum() / m) - 40 * 14 / 60) < 0.05
    # exactly the same geometry as cp_roi_align of the mask image
    ref = reference_cp_roi_align(masks[:, None].float(), torch.cat([torch.arange(2.0)[:, None], boxes], 1), 14,
                                 1.0, 2, valid.expand(2, 4), 0.0)[:, 0]
    torch.testing.assert_close(t.double(), ref, atol=1e-5, rtol=0)
    # disc 1: the part right of x = 120 is outside the valid box -> zero there
    assert t[1, :, -3:].max() == 0 and t[1].sum() > 10


def test_valid_boxes_from_masks_and_rois():
    from pmmd.model.poolers import rois_from_boxes, valid_boxes_from_masks

    v = torch.zeros(3, 10, 12, dtype=torch.bool)
    v[0] = True
    v[1, 2:7, 3:11] = True
    got = valid_boxes_from_masks(v)
    assert got.tolist() == [[0, 0, 12, 10], [3, 2, 11, 7], [0, 0, 0, 0]]
    r = rois_from_boxes([torch.ones(2, 4), torch.zeros(0, 4), torch.full((1, 4), 2.0)])
    assert r[:, 0].tolist() == [0, 0, 2] and r[2, 1:].tolist() == [2, 2, 2, 2]


def test_half_precision_inputs_are_computed_in_float32():
    feats, rois, valid = _case(1 / 4)
    got = cp_roi_align(feats.bfloat16(), rois, 5, 0.25, 2, valid)
    assert got.dtype == torch.bfloat16
    ref = reference_cp_roi_align(feats.bfloat16().float(), rois, 5, 0.25, 2, valid)
    torch.testing.assert_close(got.double(), ref, atol=2e-2, rtol=1e-2)


def test_mask_targets_with_an_index_reuse_each_mask():
    H, W = 40, 60
    g = torch.Generator().manual_seed(0)
    masks = torch.rand(3, H, W, generator=g) > 0.5
    boxes = torch.tensor([[5.0, 5.0, 30.0, 35.0], [10.0, 2.0, 50.0, 20.0], [0.0, 0.0, 60.0, 40.0],
                          [7.0, 9.0, 20.0, 30.0]])
    index = torch.tensor([2, 0, 2, 1])
    valid = torch.tensor([3.0, 1.0, 55.0, 38.0])
    got = cp_roi_mask_targets(masks, boxes, 7, valid, 0.1, index=index)
    ref = cp_roi_mask_targets(masks[index], boxes, 7, valid, 0.1)
    torch.testing.assert_close(got, ref, atol=0, rtol=0)
    per_roi = cp_roi_mask_targets(masks, boxes, 7, valid.expand(4, 4), 0.1, index=index)
    torch.testing.assert_close(per_roi, ref, atol=0, rtol=0)
    assert cp_roi_mask_targets(masks, boxes[:0], 7, valid, index=index[:0]).shape == (0, 7, 7)
    with pytest.raises(ValueError, match="index"):
        cp_roi_mask_targets(masks, boxes, 7, valid, index=torch.tensor([0, 1, 2, 3]))
    with pytest.raises(ValueError, match="pass index"):
        cp_roi_mask_targets(masks, boxes, 7, valid)
