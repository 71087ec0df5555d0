"""Writer -> reader round trip of every record field, and the writer's refusals."""

from __future__ import annotations

import pickle

import cv2
import numpy as np
import pytest

from pmmd.record import IMAGE_FIELD_NAMES, PERSON_FIELD_NAMES
from pmmd.shards import Reject, ShardDataset, ShardSpec, ShardWriter
from pmmd.shards import reader as reader_mod

from tests.helpers.shards import J2, SPEC, records, write

DEPTH_TOL = 0.5e-3 + 4e-6  # half a millimetre, plus float32 rounding at up to ~65 m


def test_every_field_round_trips(tmp_path):
    recs = records()
    recs[2]["image_jpeg"] = cv2.imencode(".jpg", np.ascontiguousarray(recs[2]["image"][..., ::-1]))[1].tobytes()
    recs[2]["image"] = cv2.imdecode(np.frombuffer(recs[2]["image_jpeg"], np.uint8), cv2.IMREAD_COLOR)[..., ::-1].copy()
    recs[0]["depth"][0, 0] = 65.534  # the largest storable depth
    write(tmp_path / "shard-00000.h5", recs)
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    assert len(ds) == len(recs)
    for i, r in enumerate(recs):
        s = ds[i]
        assert set(IMAGE_FIELD_NAMES + PERSON_FIELD_NAMES) <= set(s)
        for k in IMAGE_FIELD_NAMES + PERSON_FIELD_NAMES:
            if isinstance(r[k], str):
                assert s[k] == r[k], k
                continue
            assert s[k].dtype == np.asarray(r[k]).dtype and s[k].shape == np.asarray(r[k]).shape, k
            if k == "image":
                diff = np.abs(s[k].astype(int) - r[k].astype(int)).mean()
                assert (diff == 0) if i == 2 else (diff < 8), (i, diff)
            elif k == "depth":
                assert np.all((s[k] == 0) == (r[k] == 0))
                assert np.max(np.abs(s[k] - r[k])) <= DEPTH_TOL
            else:
                assert np.array_equal(s[k], r[k], equal_nan=s[k].dtype.kind == "f"), k
        assert s["joints2d_format"] == "test_j5" and s["joints3d_format"] == "test_j4"
        assert s["index"] == i
    assert ds[-1]["source"] == recs[-1]["source"]
    with pytest.raises(IndexError):
        ds[len(recs)]


def test_passthrough_jpeg_is_stored_byte_for_byte(tmp_path):
    r = records(1)[0]
    jpeg = cv2.imencode(".jpg", r["image"][..., ::-1].copy(), [cv2.IMWRITE_JPEG_QUALITY, 70])[1].tobytes()
    del r["image"]
    r["image_jpeg"] = jpeg
    write(tmp_path / "shard-00000.h5", [r])
    s = ShardDataset(tmp_path, decode_image=False, allow_unmerged=True)[0]
    assert s["image_jpeg"] == jpeg and "image" not in s


def test_several_folders_and_files_index_globally(tmp_path):
    a, b = records(3, seed=1), records(4, seed=2)
    (tmp_path / "a").mkdir()
    write(tmp_path / "a" / "shard-00000.h5", a[:2])
    write(tmp_path / "a" / "shard-00001.h5", a[2:])
    write(tmp_path / "b.h5", b)
    (tmp_path / "a" / ".shard-00002.host-1.h5.tmp").write_bytes(b"partial")  # must be ignored
    ds = ShardDataset([tmp_path / "a", tmp_path / "b.h5"], allow_unmerged=True)
    assert len(ds) == 7 and len(ds.paths) == 3
    assert [ds[i]["source"] for i in range(7)] == [r["source"] for r in a + b]
    assert ds.locate(4) == (2, 1) and ds.locate(2) == (1, 0)
    assert ds.shard_attrs(2)["dataset"] == "synthetic"


def test_pickled_dataset_reopens_and_person_arrays_are_read_once(tmp_path, monkeypatch):
    write(tmp_path / "shard-00000.h5", records(5))
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    first = ds[1]
    ds2 = pickle.loads(pickle.dumps(ds))
    assert ds2._shards == {}  # no handles or caches travel
    calls = []
    real = reader_mod.load_shard_index
    monkeypatch.setattr(reader_mod, "load_shard_index", lambda f: calls.append(1) or real(f))
    for i in [1, 3, 0, 4, 1, 2]:
        s = ds2[i]
    assert len(calls) == 1
    assert np.array_equal(ds2[1]["betas"], first["betas"])
    s["betas"][:] = 99  # returned arrays are copies: the cache stays intact
    assert not np.any(ds2[2]["betas"] == 99)


def test_no_shard_is_visible_before_close_and_a_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "shard-00000.h5"
    w = ShardWriter(path, SPEC)
    w.add(records(1)[0])
    assert not path.exists()
    assert len(list(tmp_path.glob(".shard-00000.*.h5.tmp"))) == 1
    w.close()
    assert path.exists() and not list(tmp_path.glob("*.tmp"))

    bad = tmp_path / "shard-00001.h5"
    with pytest.raises(RuntimeError):
        with ShardWriter(bad, SPEC) as w:
            w.add(records(1)[0])
            raise RuntimeError("converter crashed")
    assert not bad.exists() and not list(tmp_path.glob("*.tmp"))


def test_empty_shard_round_trips(tmp_path):
    write(tmp_path / "shard-00000.h5", [], rejects=[Reject("x.jpg", "missing_image", "gone", num_persons=2)])
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    assert len(ds) == 0
    assert ds.shard_attrs(0)["counts"]["persons_in_rejected_images"] == 2


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda r: r["depth"].__setitem__((0, 0), 65.6), "exceeds"),
        (lambda r: r["depth"].__setitem__((0, 0), -1.0), "negative"),
        (lambda r: r["depth"].__setitem__((0, 0), np.nan), "NaN"),
        (lambda r: r.__setitem__("joints2d", np.zeros((r["joints2d"].shape[0], J2 + 1, 3), np.float32)), "J="),
        (lambda r: r.__setitem__("dataset", "other"), "dataset"),
        (lambda r: r.__setitem__("betas", r["betas"].astype(np.float64)), "betas"),
        (lambda r: r.pop("pelvis"), "pelvis"),
    ],
)
def test_writer_refuses_bad_records(tmp_path, mutate, match):
    r = records(1)[0]
    mutate(r)
    with pytest.raises(ValueError, match=match):
        write(tmp_path / "shard-00000.h5", [r])
    assert not (tmp_path / "shard-00000.h5").exists()


def test_writer_checks_long_side_cap_and_passthrough_jpeg(tmp_path):
    r = records(1)[0]  # 48 x 64
    spec = ShardSpec(**{**SPEC.__dict__, "max_long_side": 60})
    with pytest.raises(ValueError, match="max_long_side"):
        write(tmp_path / "shard-00000.h5", [r], spec=spec)
    r = records(1)[0]
    r["image_jpeg"] = cv2.imencode(".jpg", np.zeros((10, 10, 3), np.uint8))[1].tobytes()
    with pytest.raises(ValueError, match="image_jpeg does not decode to the record's image"):
        write(tmp_path / "shard-00001.h5", [r])


def test_writer_refuses_unaccounted_or_duplicate_images(tmp_path):
    r = records(1)[0]
    with pytest.raises(ValueError, match="neither written nor rejected"):
        write(tmp_path / "shard-00000.h5", [r], rejects=[Reject("other.jpg", "reprojection", "x", person_id=0)])
    with pytest.raises(ValueError, match="both written and rejected"):
        write(tmp_path / "shard-00001.h5", [r], rejects=[Reject(r["source"], "missing_image", "x")])
    with pytest.raises(ValueError, match="twice"):
        write(tmp_path / "shard-00002.h5", [r, records(1)[0]])
    with pytest.raises(ValueError):
        Reject("a.jpg", "bad reason", "spaces are not a code")


def test_schema_3_shards_are_still_read_with_the_documented_defaults(tmp_path):
    import h5py

    from pmmd.shards import schema as S
    from pmmd.shards.files import sha256_file, write_checksum
    from pmmd.shards.inspect import verify

    recs = records(3)
    for r in recs:
        r["box_source"] = np.ones(len(r["box_source"]), np.int8)  # what a schema-3 shard cannot hold
        r["pseudo_gt"] = np.full(len(r["pseudo_gt"]), 2, np.int8)
    path = tmp_path / "shard-00000.h5"
    write(path, recs)
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    assert ds[0]["box_source"].tolist() == [1] * len(recs[0]["box_source"])
    ds.close()
    with h5py.File(path, "r+") as f:  # the schema-3 layout: the same shard without the two schema-4 fields
        for k in S.LEGACY_PERSON_DEFAULTS:
            del f[f"{S.G_PERSONS}/{k}"]
        f.attrs["schema_version"] = 3
    path.with_name(path.name + S.CHECKSUM_SUFFIX).unlink()
    write_checksum(path, sha256_file(path))
    ds = ShardDataset(tmp_path, allow_unmerged=True)
    for i, r in enumerate(recs):
        s = ds[i]
        assert s["box_source"].dtype == np.int8 and not s["box_source"].any()
        assert s["pseudo_gt"].dtype == np.int8 and not s["pseudo_gt"].any()
        assert np.array_equal(s["pelvis"], r["pelvis"])
    ds.close()
    problems, _ = verify([path], progress=False)
    assert problems == []
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 2
    with pytest.raises(reader_mod.ShardError, match="schema version 2"):
        ShardDataset(tmp_path, allow_unmerged=True)[0]


@pytest.mark.parametrize("field, value", [("box_source", 3), ("pseudo_gt", -1), ("gender", 3)])
def test_writer_refuses_an_index_field_out_of_its_table(tmp_path, field, value):
    rec = records(1)[0]
    rec[field] = np.full(len(rec[field]), value, np.int8)
    with pytest.raises(ValueError, match=field):
        write(tmp_path / "shard-00000.h5", [rec])
