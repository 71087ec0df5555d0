"""Ignore regions (record field ``ignore_boxes``): shard round trip, schema-4 shards read with none, moved by the
geometric ops exactly like ``bbox_body``, passed on by the loaders' collate functions; persons the augmentation
drops become ignore regions while on the canvas; a Step-1 crop is centred on its labelled person, never beside it."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

from pmmd.augment import Pipeline, body_models_for, sample_rng
from pmmd.augment.core import begin, finish, transform_boxes
from pmmd.geometry.projection import on_canvas
from pmmd.augment.geometric import Padding3D, apply_flip, apply_rotate90
from pmmd.shards import ShardDataset
from pmmd.shards import schema as S
from pmmd.shards.files import sha256_file, write_checksum
from pmmd.shards.inspect import verify

from tests.helpers.shards import records, write


def with_ignore(recs):
    for i, r in enumerate(recs):
        r["ignore_boxes"] = np.array([[1.5, 2.0, 10.0, 20.25], [-3.0, 4.0, 8.0, 9.0]][: i % 3], np.float32
                                     ).reshape(-1, 4)
    return recs


def test_ignore_boxes_round_trip_and_schema_4_shards_read_with_none(tmp_path):
    recs = with_ignore(records(5))
    path = tmp_path / "shard-00000.h5"
    write(path, recs)
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    for i, r in enumerate(recs):
        got = ds[i]["ignore_boxes"]
        assert got.dtype == np.float32 and np.array_equal(got, r["ignore_boxes"])
    ds.close()
    assert verify([path], progress=False)[0] == []
    with h5py.File(path, "r+") as f:  # the schema-4 layout: no ignore datasets
        del f[S.D_IGNORE_BOXES], f[S.D_IGNORE_OFFSETS]
        f.attrs["schema_version"] = 4
    path.with_name(path.name + S.CHECKSUM_SUFFIX).unlink()
    write_checksum(path, sha256_file(path))
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    assert all(ds[i]["ignore_boxes"].shape == (0, 4) for i in range(len(recs)))
    ds.close()
    with h5py.File(path, "r+") as f:  # a schema-5 shard without them is damaged, not "no regions"
        f.attrs["schema_version"] = 5
    path.with_name(path.name + S.CHECKSUM_SUFFIX).unlink()
    write_checksum(path, sha256_file(path))
    with pytest.raises(ValueError, match="ignore_offsets"):
        ShardDataset(tmp_path, allow_unmerged=True)[0]


def _rec():
    r = with_ignore(records(3))[2]
    r["joints2d_format"], r["joints3d_format"] = "", ""
    r["joints2d"], r["joints3d"] = r["joints2d"][:, :0], r["joints3d"][:, :0]
    r["has_smpl"][:] = False  # synthetic bodies are not SMPL: every op must leave them unposed
    r["box_source"][:] = 2
    return r


@pytest.mark.parametrize("op", ["flip", "rotate90", "padding"])
def test_geometric_ops_move_ignore_boxes_like_bbox_body(op):
    r = _rec()
    rec, st = begin(r)
    before = np.concatenate([rec["bbox_body"], rec["ignore_boxes"]])
    h, w = (int(v) for v in rec["image_size"])
    if op == "flip":
        apply_flip(rec, st)
        want = np.stack([w - before[:, 2], before[:, 1], w - before[:, 0], before[:, 3]], 1)
    elif op == "rotate90":
        apply_rotate90(rec, st, True)
        want = np.stack([h - before[:, 3], before[:, 0], h - before[:, 1], before[:, 2]], 1)
    else:
        Padding3D(size=(96, 160), p=0.0)(rec, st, np.random.default_rng(0))
        s, (tx, ty) = st.ops[-1]["scale"], st.ops[-1]["offset"]
        want = before * s + np.array([tx, ty, tx, ty])
    assert np.allclose(np.concatenate([rec["bbox_body"], rec["ignore_boxes"]]), want, atol=1e-4)
    out = finish(rec, st, maps="warp")
    assert len(out["ignore_boxes"]) == len(r["ignore_boxes"])  # all still on the canvas


def test_finish_drops_ignore_boxes_that_leave_the_canvas():
    rec, st = begin(_rec())
    rec["ignore_boxes"] = np.array([[-20, 1, -5, 10], [2, 3, 6, 7]], np.float32)
    out = finish(rec, st, maps="warp")
    assert out["ignore_boxes"].tolist() == [[2, 3, 6, 7]]


def test_collate_padded_pads_ignore_boxes():
    from pmmd.data.datasets import collate_padded

    from pmmd.data import datasets as D

    base = {k: torch.zeros(0) for k in D.PADDED_PERSON_KEYS}
    tg = [dict(base, ignore_boxes=torch.ones(n, 4) * n, K=torch.eye(3)) for n in (2, 0, 1)]
    _, out = collate_padded([(torch.zeros(3, 4, 4, dtype=torch.uint8), t) for t in tg])
    assert out["ignore_boxes"].shape == (3, 2, 4)
    assert out["ignore_valid"].tolist() == [[True, True], [False, False], [True, False]]
    assert out["ignore_boxes"][2, 0].tolist() == [1, 1, 1, 1] and out["K"].shape == (3, 3, 3)


def test_dropped_persons_on_the_canvas_become_ignore_regions():
    r = records(5)[3]  # 5 persons without a mesh
    r["has_smpl"][:] = False
    r["box_source"][:] = 2
    for k in ("depth", "instance"):  # no maps: the stored visible boxes stay
        del r[k]
    r["bbox_body"][:] = np.array([[-30, -30, -5, -5], [1, 2, 20, 30], [10, 10, 30, 40], [-8, 5, 12, 60],
                                  [0, 0, 0, 0]], np.float32)
    r["bbox_body"][4] = np.nan  # no whole-body box (behind the camera): its visible box stands for it
    r["bbox_visible"][4] = [40, 6, 50, 20]
    r["ignore_boxes"] = np.array([[30, 1, 40, 9]], np.float32)
    rec, st = begin(r)
    st.keep_only = 2  # a Step-1 sample of person 2 (SquareCrop sets it)
    out = finish(rec, st, maps="warp")
    # the stored region, then persons 1, 3, 4 in order; person 0 left the canvas (no region)
    assert out["ignore_boxes"].tolist() == [[30, 1, 40, 9], [1, 2, 20, 30], [-8, 5, 12, 60], [40, 6, 50, 20]]
    assert out["ignore_boxes"].dtype == np.float32 and out["person_id"].tolist() == [r["person_id"][2]]
    out = finish(*begin(r), maps="warp")  # Step 2: only person 0 (outside) is dropped
    assert out["ignore_boxes"].tolist() == [[30, 1, 40, 9]] and len(out["global_orient"]) == 4
    assert on_canvas(np.array([[0, 0, 64, 48], [64, 0, 70, 5], [3, 3, 3, 9], [-9, -9, 0.5, 0.5]]), (48, 64)).tolist() \
        == [True, False, False, True]


@pytest.fixture(scope="module")
def agora(agora_sample):
    ds = ShardDataset(agora_sample)
    yield ds, body_models_for(ds)
    ds.close()


def crop(maps="render", **kw):
    return {"maps": maps, "ops": [{"type": "SquareCrop", "size": 128, "context": 1.2, **kw}]}


def test_step1_crops_mark_every_other_person_as_an_ignore_region(agora):
    """A Step-1 crop keeps its focus person; the others on the crop (their pixels 255) are ignore regions, with
    every maps mode (a crop is an exact scale + shift: the regions are the moved stored boxes)."""
    ds, bodies = agora
    found = 0
    for i in range(len(ds)):
        rec = ds[i]
        p = len(rec["global_orient"])
        for k in sorted({0, p - 1}):
            outs = [Pipeline(crop(maps), bodies)(rec, sample_rng(0, 0, i), focus=k)
                    for maps in ("render", "warp", "deferred")]
            A = outs[0]["augment"]["A"]  # the stored regions (converter-marked persons), then the other persons
            want = transform_boxes(A, np.concatenate([rec["ignore_boxes"], rec["bbox_body"][np.arange(p) != k]]))
            want = want[on_canvas(want, (128, 128))]
            for out in outs:
                np.testing.assert_allclose(out["ignore_boxes"], want, atol=1e-3)
            found += len(want)
            un = outs[0]["instance"] == 255
            if un.any():  # the other persons' pixels lie in their regions
                ys, xs = np.nonzero(un)
                c = np.stack([xs + 0.5, ys + 0.5], 1)
                g = outs[0]["ignore_boxes"]
                hit = ((c[:, None, 0] >= g[:, 0]) & (c[:, None, 0] <= g[:, 2]) & (c[:, None, 1] >= g[:, 1])
                       & (c[:, None, 1] <= g[:, 3])).any(1)
                assert hit.mean() > 0.99
    assert found > 10


def test_persons_dropped_for_visibility_become_ignore_regions(agora):
    ds, bodies = agora
    cfg = {"maps": "render", "min_visible_pixels": 3000, "ops": [{"type": "Padding3D", "p": 0.0}]}
    dropped = 0
    for i in range(len(ds)):
        rec = ds[i]
        out = Pipeline(cfg, bodies)(rec, sample_rng(0, 0, i))
        gone = np.isin(rec["person_id"], out["augment"].get("dropped_person_ids", []))
        want = transform_boxes(out["augment"]["A"], np.concatenate([rec["ignore_boxes"], rec["bbox_body"][gone]]))
        np.testing.assert_allclose(out["ignore_boxes"], want[on_canvas(want, (512, 832))], atol=1e-3)
        dropped += int(gone.sum())
    assert dropped > 3


def test_step1_crop_is_centred_on_its_labelled_person_never_beside_it(agora):
    """With the centre jitter (``shift``), the crop centre stays in the focus person's box: never on the ignored
    person standing beside it."""
    ds, bodies = agora
    pipe = Pipeline(crop("warp", shift=0.5), bodies)
    for i in range(0, len(ds), 2):
        rec = dict(ds[i])
        k = 0
        x0, y0, x1, y1 = rec["bbox_body"][k].astype(np.float64)
        rec["ignore_boxes"] = np.array([[x1 + 1, y0, 2 * x1 - x0 + 1, y1]], np.float32)  # an ignored neighbour
        for seed in range(12):
            out = pipe(rec, sample_rng(seed, 0, i), focus=k)
            cx, cy = out["augment"]["ops"][-1]["centre"]
            assert x0 <= cx <= x1 and y0 <= cy <= y1
            b = out["bbox_body"][0]
            assert b[0] <= 64 <= b[2] and b[1] <= 64 <= b[3]
