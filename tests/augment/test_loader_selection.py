"""The loaders pose and render only the bodies whose whole-body box touches the canvas or crop: every map and
target is identical to posing and rendering all of them (pmmd.augment.persons.touches)."""

from __future__ import annotations

import numpy as np
import pytest

import pmmd.augment.core as core
import pmmd.augment.persons as persons
from pmmd.augment import Pipeline, begin, finish, image_affine, load_config, sample_rng
from pmmd.shards import ShardDataset


def _all(box, size):
    return np.ones(len(box), bool)


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if k == "augment":
            continue
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k
        else:
            assert x == y, k


class PerBody:
    """The body models, posing each body on its own and counting the bodies each forward poses. A batched
    forward's float32 vertices depend on the batch size (BLAS picks other kernels: up to 2e-6 m measured), so
    the comparison with posing all bodies is made bit for bit with a forward whose result does not."""

    def __init__(self, bodies):
        self.bodies, self.sizes = bodies, []

    def __getattr__(self, name):
        return getattr(self.bodies, name)

    def forward(self, rec, which=None):
        which = np.arange(len(rec["global_orient"])) if which is None else np.asarray(which, int)
        self.sizes.append(len(which))
        out = [self.bodies.forward(rec, [k]) for k in which]
        return {k: np.concatenate([o[k] for o in out]) if out else np.zeros((0, 0, 3)) for k in ("vertices",
                                                                                                 "joints")}


@pytest.mark.parametrize("step", [1, 2])
def test_selected_bodies_give_the_maps_and_targets_of_all(ds, bodies, monkeypatch, step):
    cfg = load_config(None, step)
    cfg["ops"] = [o for o in cfg["ops"] if o["type"] not in ("ColorJitter", "SyntheticOcclusion")]
    posed = PerBody(bodies)
    pipe = Pipeline(cfg, posed)
    fewer = 0
    for i in range(len(ds)):
        rec = ds[i]
        p = len(rec["global_orient"])
        for s, focus in enumerate(range(p) if step == 1 else [None] * 3):
            got = pipe(rec, sample_rng(3, s, i), focus=focus)
            fewer += any(n < p for n in posed.sizes)
            posed.sizes.clear()
            with monkeypatch.context() as m:
                m.setattr(persons, "touches", _all)
                ref = pipe(rec, sample_rng(3, s, i), focus=focus)
            assert_same(got, ref)
            # the visible figures the render gave are those of the final instance map
            boxes, counts = core.visible_stats(got["instance"], len(got["global_orient"]))
            assert np.array_equal(got["visible_pixels"], counts)
            assert np.array_equal(got["bbox_visible"], boxes, equal_nan=True)
    assert fewer > 0  # some samples posed fewer bodies than the image has


def test_a_body_touching_only_the_crop_edge_is_rendered(ds, bodies, monkeypatch):
    """A crop whose left edge cuts 3 px into another body's box: that body is posed and rendered (its pixels
    are in the maps), and leaving it out would change them."""
    rec = ds[0]
    box = rec["bbox_body"].astype(np.float64)
    order = np.argsort(box[:, 0])
    focus, edge = int(order[-1]), int(order[-2])  # crop at the right of the rightmost-but-one body
    h = int(rec["image_size"][0])
    tx = 3.0 - box[edge, 2]  # that body's box ends 3 px inside the crop's left edge

    def run(touch=None):
        r, st = begin(rec, PerBody(bodies))
        st.keep_only = focus  # a Step-1 sample of the focus person (SquareCrop sets it)
        image_affine(r, st, np.array([[1.0, 0, tx], [0, 1, 0], [0, 0, 1]]), (h, 400))
        with monkeypatch.context() as m:
            if touch is not None:
                m.setattr(persons, "touches", touch)
            return finish(r, st)

    got, ref = run(), run(_all)
    assert_same(got, ref)
    assert (got["instance"][:, :3] == 255).any()  # the edge body shows in the crop (not a target: id 255)

    def skip_edge(b, size):
        t = _all(b, size)
        if len(b) == len(rec["global_orient"]):
            t[edge] = False
        return t

    assert not np.array_equal(run(skip_edge)["instance"], ref["instance"])


def test_batched_forward_of_a_subset_is_within_float_rounding(ds, bodies):
    rec = ds[2]
    full = bodies.forward(rec)["vertices"]
    for which in ([0], [1, 4], [0, 2, 3, 5]):
        np.testing.assert_allclose(bodies.forward(rec, which)["vertices"], full[which], rtol=0, atol=5e-6)


def test_rgb_jpeg_decode_is_the_bgr_decode_swapped(ds, monkeypatch):
    import pmmd.shards.writer as W

    if W._RGB_FLAG is None:
        pytest.skip("this OpenCV has no IMREAD_COLOR_RGB: decode_jpeg is the BGR decode itself")
    blob = ShardDataset(ds.paths[0], decode_image=False, maps=False)[0]["image_jpeg"]
    got = W.decode_jpeg(blob)
    monkeypatch.setattr(W, "_RGB_FLAG", None)
    assert np.array_equal(got, W.decode_jpeg(blob))


def test_area_pre_shrink_of_the_shown_window_lands_points_where_the_whole_image_does():
    """The pre-shrink reads only the source window the output shows; the image content lands where the map
    says (a bright square's centroid), as when the whole image is shrunk."""
    from pmmd.augment.warp import source_window, warp_image

    img = np.zeros((300, 500, 3), np.uint8)
    img[140:160, 300:320] = 255  # centre (310, 150) in pixel-corner coordinates
    s, tx, ty = 0.4, -60.0, 10.0  # the output shows source x in [150, 400): a window
    A = np.array([[s, 0, tx], [0, s, ty], [0, 0, 1.0]])
    (x0, x1), (y0, y1) = source_window(A, img.shape[:2], (200, 100))
    assert 140 < x0 < 150 and 400 < x1 < 410 and (y0, y1) == (0, 300)
    out = warp_image(img, A, (200, 100)).astype(np.float64)[..., 0]
    yy, xx = np.mgrid[0:200, 0:100] + 0.5
    c = np.array([(out * xx).sum(), (out * yy).sum()]) / out.sum()
    np.testing.assert_allclose(c, (s * 310 + tx, s * 150 + ty), atol=0.02)
