"""Schema 5 storage (compact maps): the rle-planar map codec is exact, malformed streams are errors, the
shard has no dead tail, schema-3 shards (written by the old writer) still read, and the JPEG quality table is in
docs/."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.helpers import shards as H
from pmmd.shards import ShardDataset, ShardSpec, ShardWriter
from pmmd.shards import schema as S
from pmmd.shards.files import sha256_file, write_checksum
from pmmd.shards.inspect import verify
from pmmd.shards.mapcodec import decode_maps, encode_maps
from pmmd.shards.reader import load_shard_index, open_shard
from pmmd.shards.synthetic import synthetic_record

ROOT = Path(__file__).resolve().parents[2]
SCHEMA3 = ROOT / "tests" / "fixtures" / "schema3-shard-00000.h5"  # by the schema-3 writer (tests/fixtures/README.md)
SCHEMA3_UNIT = "unit-00:4"  # its unit: tests.helpers.shards.unit_items, H.SPEC with the old default codecs


def _maps_cases():
    rng = np.random.default_rng(7)
    yield "empty", np.zeros((5, 7), np.uint16), np.zeros((5, 7), np.uint8)
    yield "one pixel", np.array([[1234]], np.uint16), np.array([[3]], np.uint8)
    yield "full range", np.array([[1, 65535, 1, 65535]], np.uint16), np.array([[1, 1, 2, 255]], np.uint8)
    yield "column", np.arange(1, 41, dtype=np.uint16)[:, None] * 1000, np.ones((40, 1), np.uint8)
    noise = rng.integers(0, 65536, (33, 47)).astype(np.uint16)
    yield "noise", noise, rng.integers(0, 256, (33, 47)).astype(np.uint8)
    yield "depth without instance", noise, np.zeros_like(noise, np.uint8)
    yield "instance without depth", np.zeros((20, 30), np.uint16), rng.integers(0, 4, (20, 30)).astype(np.uint8)
    ramp = (20000 + np.add.outer(np.arange(64) * 3, np.arange(96) * -2)).astype(np.uint16)
    yield "plane", ramp, np.full(ramp.shape, 2, np.uint8)
    rec = synthetic_record(rng, 180, 320, 12)  # overlapping bodies: occlusion edges between instances
    yield "bodies", S.encode_depth(rec["depth"]), rec["instance"]


@pytest.mark.parametrize("name,depth,inst", list(_maps_cases()), ids=[c[0] for c in _maps_cases()])
def test_rle_planar_round_trip_is_exact(name, depth, inst):
    stream = encode_maps(depth, inst)
    mm, i = decode_maps(stream, *depth.shape, metres=False)
    assert mm.dtype == np.uint16 and i.dtype == np.uint8
    assert np.array_equal(mm, depth) and np.array_equal(i, inst)
    m, i2 = decode_maps(stream, *depth.shape)
    assert m.dtype == np.float32 and np.array_equal(m, S.decode_depth(depth)) and np.array_equal(i2, inst)


def test_rle_planar_is_compact_on_bodies():
    rec = synthetic_record(np.random.default_rng(3), 360, 640, 10)
    mm = S.encode_depth(rec["depth"])
    stream = encode_maps(mm, rec["instance"])
    fg = int((mm > 0).sum())
    assert stream.size < 0.5 * fg + 0.1 * mm.size  # raw uint16 + uint8 maps are 3 bytes per pixel


def test_malformed_streams_are_value_errors():
    depth = np.full((8, 9), 5000, np.uint16)
    depth[::2, ::3] = 0
    s = encode_maps(depth, (depth > 0).astype(np.uint8))
    bad = {"truncated": s[:-3], "header only": s[:20], "empty": s[:0], "magic": np.r_[np.uint8(0), s[1:]],
           "extra bytes": np.r_[s, np.uint8(0)]}
    seg_len = int(s[4:8].view("<u4")[0])
    wrong_run = s.copy()
    wrong_run[21] = 127  # the first run's length byte: now longer than the row
    bad["run overruns"] = wrong_run
    assert seg_len > 2
    for _name, b in bad.items():
        with pytest.raises(ValueError, match="malformed"):
            decode_maps(b, 8, 9)
    with pytest.raises(ValueError, match="malformed"):
        decode_maps(s, 9, 9)  # the wrong image size


def test_spec_codecs_are_checked():
    with pytest.raises(ValueError, match="both or neither"):
        ShardSpec(**{**H.SPEC.__dict__, "depth_codec": S.PACKED_CODEC, "instance_codec": "zstd"})
    with pytest.raises(ValueError, match="depth_codec must be one of"):
        ShardSpec(**{**H.SPEC.__dict__, "depth_codec": "png", "instance_codec": "zstd"})


def _payload_bytes(f: h5py.File) -> int:
    """JPEG bytes + stored (compressed) chunks of the map datasets + the storage of every other dataset."""
    total = 0

    def visit(name, obj):
        nonlocal total
        if not isinstance(obj, h5py.Dataset):
            return
        if name == S.D_JPEG and obj.dtype.kind == "O":
            total += sum(int(x.size) for x in obj[()])
        elif name == S.D_JPEG:
            total += int(f[S.D_JPEG_OFFSETS][-1])
        elif name in (S.D_PACKED, S.D_DEPTH, S.D_INSTANCE):
            total += sum(obj.id.get_chunk_info(k).size for k in range(obj.id.get_num_chunks()))
        else:
            total += obj.id.get_storage_size()

    f.visititems(visit)
    return total


def _unused_bytes(path: Path) -> int:
    with h5py.File(path, "r", locking=False) as f:
        return path.stat().st_size - _payload_bytes(f)


@pytest.mark.parametrize("codecs", [(S.PACKED_CODEC, S.PACKED_CODEC), ("lz4", "zstd")])
def test_no_dead_tail_and_both_map_layouts_round_trip(tmp_path, codecs):
    spec = ShardSpec(**{**H.SPEC.__dict__, "depth_codec": codecs[0], "instance_codec": codecs[1],
                        "max_long_side": 256})
    rng = np.random.default_rng(5)
    recs = [synthetic_record(rng, 96 + 8 * (k % 2), 128, 3, num_joints2d=H.J2, num_joints3d=H.J3,
                             source=f"img/{k}.png") for k in range(9)]
    path = tmp_path / "shard-00000.h5"
    with ShardWriter(path, spec) as w:
        for r in recs:
            w.add(r)
    ds = ShardDataset(path)
    for k, r in enumerate(recs):
        s = ds[k]
        assert np.array_equal(s["depth"], S.decode_depth(S.encode_depth(r["depth"])))
        assert np.array_equal(s["instance"], r["instance"])
    ds.close()
    # HDF5 metadata only (object headers, chunk indexes, the vlen heap's headers, the CRC-32 record of schema 7:
    # about 1.5 kB): a few kB per shard. The schema-3 layout allocated the JPEG blob's last 1 MiB chunk whole.
    assert _unused_bytes(path) < 36 * 1024, _unused_bytes(path)
    assert _unused_bytes(SCHEMA3) > 512 * 1024  # the same measure finds the old tail


def test_schema3_shard_still_reads_exactly(tmp_path):
    with open_shard(SCHEMA3) as f:
        assert int(f.attrs["schema_version"]) == 3 and S.D_JPEG_OFFSETS in f and S.D_DEPTH in f
        assert load_shard_index(f).attrs["spec"]["depth_codec"] == "lz4"
    written = [r for r in H.unit_items(SCHEMA3_UNIT) if isinstance(r, dict)]
    ds = ShardDataset(SCHEMA3)
    assert len(ds) == len(written) > 0
    for k, r in enumerate(written):
        s = ds[k]
        assert s["source"] == r["source"]
        assert np.array_equal(s["depth"], S.decode_depth(S.encode_depth(r["depth"])))
        assert np.array_equal(s["instance"], r["instance"])
        for name in ("transl", "betas", "joints2d", "bbox_body", "person_id"):
            assert np.array_equal(s[name], r[name]), name
        err = np.abs(s["image"].astype(float) - r["image"]).mean()
        assert s["image"].shape == r["image"].shape and err < 8, err  # JPEG q90 of the same image
    copy = tmp_path / SCHEMA3.name
    shutil.copy(SCHEMA3, copy)
    write_checksum(copy, sha256_file(copy))
    problems, _ = verify(copy, progress=False)
    # sound but for the one rule it predates: its rejected person stands in its image unmarked
    assert len(problems) == 1 and "person 0 (reprojection) is rejected in a written image without a mark" in problems[0]


def test_docs_have_the_measured_tables():
    """The measured JPEG and map tables are on docs/performance.md; docs/shard-format.md states the choices and
    links them."""
    perf = (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")
    section = perf[perf.index("### `benchmarks/bench_jpeg_quality.py`"):]
    section = section[:section.index("\n## ")]
    header = next(line for line in section.splitlines() if line.startswith("| image"))
    qualities = [int(q) for q in re.findall(r"q(\d+)", header)]
    assert {80, 85, 90, 92, 95, 98} <= set(qualities)
    rows = [line for line in section.splitlines() if re.match(r"\| (mean|astronaut|agora)", line)]
    assert len(rows) >= 3 and all(len(re.findall(r"\d+ kB, \d+\.\d dB", r)) == len(qualities) for r in rows)
    maps = perf[perf.index("### `benchmarks/bench_maps.py`"):]
    assert "rle-planar" in maps and re.search(r"`agora-like`.*\d kB", maps)
    doc = (ROOT / "docs" / "shard-format.md").read_text(encoding="utf-8")
    jpeg = doc[doc.index("### JPEG quality"):]
    assert f"default is {S.DEFAULT_JPEG_QUALITY}" in jpeg and "performance.md" in jpeg
    assert "performance.md" in doc[doc.index("### Map codec"):]


def _numpy_depth_mm(d: np.ndarray) -> np.ndarray:
    """The reference quantisation: float32 product, numpy's rint (round half to even)."""
    return np.rint(d * np.float32(1000.0)).astype(np.uint16)


def test_encode_depth_is_numpys_rint_and_names_each_bad_value():
    """The one-pass kernel gives numpy's millimetres (ties at .5 mm included) and each rule's message."""
    rng = np.random.default_rng(3)
    d = (0.01 + rng.random((40, 64)) * 60).astype(np.float32)
    d[rng.random(d.shape) < 0.6] = 0
    d.flat[:200] = ((np.arange(200) + 1.5) / 1000).astype(np.float32)  # exact half-millimetre ties
    d.flat[200], d.flat[201], d.flat[202] = S.DEPTH_MAX_M, np.float32(0.00051), -0.0
    assert np.array_equal(S.encode_depth(d), _numpy_depth_mm(d))
    assert np.array_equal(S.encode_depth(d[:, ::2]), _numpy_depth_mm(d[:, ::2]))  # a strided view
    for bad, msg in ((np.nan, "NaN or inf"), (np.inf, "NaN or inf"), (-1e-3, "negative depth"),
                     (np.nextafter(np.float32(S.DEPTH_MAX_M), np.float32(70)), "storable maximum"),
                     (4e-4, "below 0.5 mm")):
        e = d.copy()
        e[7, 9] = bad
        with pytest.raises(ValueError, match=msg):
            S.encode_depth(e)


def test_max_instance_id_skips_unlabelled():
    from pmmd.record import INSTANCE_UNLABELLED, max_instance_id

    for ids, want in (([], 0), ([0, 0], 0), ([255, 255], 0), ([0, 3, 255, 2], 3), ([254, 255], 254), ([1], 1)):
        assert max_instance_id(np.array(ids, np.uint8)) == want
    rng = np.random.default_rng(4)
    ids = rng.integers(0, 256, (33, 47)).astype(np.uint8)
    assert max_instance_id(ids) == int(ids[ids != INSTANCE_UNLABELLED].max())
    assert max_instance_id(ids.astype(np.int32)) == max_instance_id(ids)
