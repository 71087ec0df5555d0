"""Ignore regions (record field ``ignore_boxes``): shard round trip, schema-4 shards read with none, moved by the
geometric ops exactly like ``bbox_body``, passed on by the loaders' collate functions."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

from pmmd.augment.core import begin, finish
from pmmd.augment.geometric import Padding3D, apply_flip, apply_rotate90
from pmmd.shards import ShardDataset
from pmmd.shards import schema as S
from pmmd.shards.files import sha256_file, write_checksum
from pmmd.shards.inspect import verify

from test_shards_roundtrip import records, write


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
    rec = begin(r)
    before = np.concatenate([rec["bbox_body"], rec["ignore_boxes"]])
    h, w = (int(v) for v in rec["image_size"])
    if op == "flip":
        apply_flip(rec)
        want = np.stack([w - before[:, 2], before[:, 1], w - before[:, 0], before[:, 3]], 1)
    elif op == "rotate90":
        apply_rotate90(rec, True)
        want = np.stack([h - before[:, 3], before[:, 0], h - before[:, 1], before[:, 2]], 1)
    else:
        Padding3D(size=(96, 160), p=0.0)(rec, np.random.default_rng(0))
        s, (tx, ty) = rec["_ops"][-1]["scale"], rec["_ops"][-1]["offset"]
        want = before * s + np.array([tx, ty, tx, ty])
    assert np.allclose(np.concatenate([rec["bbox_body"], rec["ignore_boxes"]]), want, atol=1e-4)
    out = finish(rec, None, maps="warp")
    assert len(out["ignore_boxes"]) == len(r["ignore_boxes"])  # all still on the canvas


def test_finish_drops_ignore_boxes_that_leave_the_canvas():
    rec = begin(_rec())
    rec["ignore_boxes"] = np.array([[-20, 1, -5, 10], [2, 3, 6, 7]], np.float32)
    out = finish(rec, None, maps="warp")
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
