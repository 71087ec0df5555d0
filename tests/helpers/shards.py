"""Helpers of the shard tests (tests/shards/): deterministic synthetic records and units, importable by spawned workers
and children, and readers of what a conversion wrote."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pmmd.shards import Reject, ShardDataset, ShardSpec, ShardWriter
from pmmd.shards.synthetic import synthetic_record

J2, J3 = 5, 4
SPEC = ShardSpec(
    dataset="synthetic", split="train", joints2d_format="test_j5", joints3d_format="test_j4",
    num_joints2d=J2, num_joints3d=J3, jpeg_quality=90, max_long_side=128,
    options={"note": "test"}, body_model={"name": "standin", "sha256": "0" * 64, "standin": True},
)


def make_units(n: int = 6, images: int = 3) -> list[str]:
    return [f"unit-{k:02d}:{images}" for k in range(n)]


def unit_items(unit: str) -> Iterator[dict[str, Any] | Reject]:
    """Records and rejects of a unit; a pure function of the unit's name.

    Every 3rd unit has no image at all written (all rejected); in other units image 1 is rejected and image 0 loses
    its person 0 to a person reject (written with the remaining persons).
    """
    name, n = unit.split(":")
    k = int(name.split("-")[1])
    rng = np.random.default_rng(1000 + k)
    for i in range(int(n)):
        src = f"{name}/img{i}.jpg"
        p = int(rng.integers(0, 4))
        h, w = (48, 64) if i % 2 == 0 else (64, 40)
        rec = synthetic_record(rng, h, w, p + 1, num_joints2d=J2, num_joints3d=J3, source=src)
        if k % 3 == 2:
            yield Reject(src, "missing_image", f"{src} is not on disk", num_persons=p + 1)
        elif i == 1:
            yield Reject(src, "behind_camera", "all persons behind the camera", num_persons=p + 1)
        elif i == 0:  # person 0 rejected and marked: its box an ignore region, its pixels unlabelled
            box = tuple(float(v) for v in rec["bbox_body"][0])
            yield Reject(src, "reprojection", "reprojection error 9.1 px", person_id=0, mark="ignore_box", box=box)
            keep = slice(1, None)
            for f in rec:
                if isinstance(rec[f], np.ndarray) and f not in ("image", "K", "image_size", "depth", "instance"):
                    rec[f] = rec[f][keep]
            rec["ignore_boxes"] = np.array([box], np.float32)
            # the rejected person stays in the maps as a rendered-but-unwritten body (INSTANCE_UNLABELLED)
            inst = rec["instance"]
            rec["instance"] = np.where(inst == 0, 0, np.where(inst == 1, 255, inst - 1)).astype(np.uint8)
            yield rec
        else:
            yield rec


def expected_totals(units: list[str]) -> dict[str, int]:
    t = dict(images_seen=0, images_written=0, images_rejected=0, persons_seen=0, persons_written=0,
             persons_rejected=0, persons_in_rejected_images=0)
    for u in units:
        for item in unit_items(u):
            if isinstance(item, Reject):
                if item.person_id is None:
                    t["images_rejected"] += 1
                    t["persons_in_rejected_images"] += item.num_persons
                else:
                    t["persons_rejected"] += 1
            else:
                t["images_written"] += 1
                t["persons_written"] += int(item["global_orient"].shape[0])
    t["images_seen"] = t["images_written"] + t["images_rejected"]
    t["persons_seen"] = t["persons_written"] + t["persons_rejected"] + t["persons_in_rejected_images"]
    return t


def process_unit(unit: str) -> list[dict[str, Any] | Reject]:
    return list(unit_items(unit))


def slow_process_unit(unit: str) -> Iterator[dict[str, Any] | Reject]:
    delay = float(os.environ.get("PMMD_TEST_DELAY", "0.15"))
    for item in unit_items(unit):
        time.sleep(delay)
        yield item


def gil_holding_process_unit(unit: str) -> Iterator[dict[str, Any] | Reject]:
    """:func:`slow_process_unit` whose wait is one C call that keeps the GIL (libc ``usleep`` through
    ``ctypes.PyDLL``), as a big ``json.loads`` or unpickling does: no other thread of the worker runs meanwhile."""
    import ctypes

    usleep = ctypes.PyDLL(None).usleep
    delay = float(os.environ.get("PMMD_TEST_DELAY", "0.15"))
    for item in unit_items(unit):
        usleep(int(delay * 1e6))
        yield item


def failing_process_unit(unit: str) -> Iterator[dict[str, Any] | Reject]:
    if unit.startswith("unit-03"):
        raise KeyError("boom in unit 3")
    yield from unit_items(unit)


def content(path, allow_unmerged: bool = False) -> list[dict[str, Any]]:
    """Decoded samples (and shard attributes) of a folder, for comparing runs."""
    ds = ShardDataset(path, allow_unmerged=allow_unmerged)
    out = [ds[i] for i in range(len(ds))]
    for k in range(len(ds.paths)):
        a = dict(ds.shard_attrs(k))
        out.append({"attrs": a, "file": ds.paths[k].name})
    return out


def assert_same_content(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], np.ndarray):
                assert x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind == "f"), k
            else:
                assert x[k] == y[k], k


def threads_process_unit(unit: str) -> Iterator[dict[str, Any] | Reject]:
    """One record whose source names the threads this process uses: torch, pmmd's default (ray casting), OpenCV."""
    import cv2
    import torch

    from pmmd.threads import default_threads

    rng = np.random.default_rng(0)
    src = f"{unit}/torch{torch.get_num_threads()}-pmmd{default_threads()}-cv{cv2.getNumThreads()}.jpg"
    yield synthetic_record(rng, 16, 16, 1, num_joints2d=J2, num_joints3d=J3, source=src)


def wait_for(cond, timeout: float = 60.0) -> None:
    """Poll ``cond()`` until it is true (TimeoutError after ``timeout`` seconds)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError
        time.sleep(0.01)


def written_sources(out: str | os.PathLike) -> list[str]:
    """The ``source`` of every image written into the shards of ``out``, in shard order."""
    from pmmd.shards import schema as S
    from pmmd.shards.reader import open_shard

    names = []
    for p in sorted(Path(out).glob("shard-*.h5")):
        with open_shard(p) as f:
            names += list(f[S.D_SOURCE].asstr()[()])
    return names



def reseal(path: str | os.PathLike) -> None:
    """Record a shard edited in place as if written so: its CRC-32s (schema >= 7: every dataset, each image's JPEG
    and maps, the root attributes) and its sha256 sidecar from its current bytes. For tests that build a shard
    variant by editing a written one; a reader then sees the edit as the shard's content, not as damage."""
    import json
    import zlib

    import h5py

    from pmmd.shards import schema as S
    from pmmd.shards.files import sha256_file, write_checksum

    with h5py.File(path, "r+") as f:
        if int(f.attrs["schema_version"]) >= S.CRC_SINCE:
            sizes, offsets = f[S.D_SIZE][()], f[S.D_MAP_OFFSETS][()]
            crc = np.zeros((len(sizes), 2), np.uint32)
            for j, (h, w) in enumerate(sizes):
                crc[j, 0] = zlib.crc32(np.asarray(f[S.D_JPEG][j], np.uint8))
                o = int(offsets[j])
                if S.D_PACKED in f:
                    crc[j, 1] = zlib.crc32(f[S.D_PACKED][o:o + int(f[S.D_PACKED_LENGTHS][j])])
                else:
                    depth, inst = f[S.D_DEPTH][o:o + h * w], f[S.D_INSTANCE][o:o + h * w]
                    crc[j, 1] = zlib.crc32(inst, zlib.crc32(depth))
            if S.D_CRC in f:
                del f[S.D_CRC]
            f.create_dataset(S.D_CRC, data=crc)
            crcs = {}
            for name in json.loads(f.attrs[S.A_CRC]):
                if name in f:
                    ds = f[name]
                    value = ds.asstr()[()] if h5py.check_string_dtype(ds.dtype) else ds[()]
                    crcs[name] = S.crc32_of(value if not h5py.check_string_dtype(ds.dtype) or isinstance(value, str)
                                            else list(value))
            crcs["attrs"] = S.attrs_crc32(f.attrs)
            f.attrs[S.A_CRC] = S.canonical_json(crcs)
    write_checksum(Path(path), sha256_file(path))

def records(n=5, seed=0):
    """``n`` synthetic records of three image sizes and 0-5 persons each (seeded)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        h, w = [(48, 64), (64, 40), (30, 128)][i % 3]
        out.append(synthetic_record(rng, h, w, [3, 0, 1, 5, 2][i % 5], num_joints2d=J2, num_joints3d=J3,
                                    source=f"seq/img_{i}.jpg"))
    return out


def write(path, recs, spec=SPEC, rejects=()):
    """One shard at ``path`` of ``recs`` and ``rejects``."""
    with ShardWriter(path, spec) as w:
        for r in recs:
            w.add(r)
        for r in rejects:
            w.add(r)
