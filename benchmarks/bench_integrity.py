"""Cost of the integrity machinery (docs/reliability.md): the disk-full-safe HDF5 file object and the checksums.

    .venv/bin/python benchmarks/bench_integrity.py [--images 48] [--shards 4]

1. Writing a shard through :class:`pmmd.shards.files.GuardedFile` (h5py's file-object driver) vs HDF5's own sec2
   driver on the same records (bound: the sec2 run).
2. sha256 of a shard (done once at write time, and when resume / merge / verify check it) vs reading the same
   bytes (bound: a plain read), and the threaded check of several shards vs one after another.
3. What the reader's checks cost (docs/shard-format.md, "Checksums"), bound: reading every sample of the shard
   once (``ShardDataset[i]``, JPEG and maps decoded) without the checks. Measured: the same reads with the CRC-32
   checks (each JPEG and each image's maps at every read), the first touch of the shard (index and person arrays
   read and checked) with and without them, and the alternative, a whole-file sha256 of the shard at open.
Files are in the page cache; absolute times move by about +-30 % between runs on a shared 2-core VM, the ratios
less. The load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

from pmmd import io as pmmd_io
from pmmd.shards import ShardDataset, ShardSpec, ShardWriter
from pmmd.shards import files as Fs
from pmmd.shards import schema as S
from pmmd.shards import outdir as O
from pmmd.shards import reader as R
from pmmd.shards import writer as W
from pmmd.shards.synthetic import synthetic_record


class _Sec2(str):
    """Stands in for GuardedFile: a path, so h5py opens the file with HDF5's sec2 driver."""

    error = None

    def __new__(cls, path):
        return super().__new__(cls, str(path))

    def close(self) -> None:
        pass


def write(folder: Path, records: list, name: str) -> float:
    spec = ShardSpec("synthetic", "train", "bench_j24", "bench_j24", 24, 24)
    t = time.perf_counter()
    with ShardWriter(folder / name, spec) as w:
        for r in records:
            w.add(r)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=48)
    ap.add_argument("--shards", type=int, default=4)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    records = [synthetic_record(rng, 720, 1280, 8, num_joints2d=24, num_joints3d=24, source=f"img{i}.jpg")
               for i in range(args.images)]
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        write(folder, records[:2], "shard-warm.h5")
        guarded, sec2 = [], []
        for k in range(3):
            guarded.append(write(folder, records, f"shard-g{k}.h5"))
            real = W.GuardedFile
            W.GuardedFile = _Sec2
            try:
                sec2.append(write(folder, records, f"shard-s{k}.h5"))
            finally:
                W.GuardedFile = real
        g, s = min(guarded), min(sec2)
        size = (folder / "shard-g0.h5").stat().st_size
        print(f"write {args.images} images 1280x720 ({size / 2**20:.1f} MiB): GuardedFile {g:.3f} s, sec2 {s:.3f} s, "
              f"ratio {g / s:.2f} (includes the sha256 sidecar in both)")

        p = folder / "shard-g0.h5"
        t = time.perf_counter()
        with open(p, "rb") as f:
            while f.read(1 << 22):
                pass
        t_read = time.perf_counter() - t
        t = time.perf_counter()
        Fs.sha256_file(p)
        t_sha = time.perf_counter() - t
        print(f"sha256: {size / 2**20 / t_sha:.0f} MiB/s, plain read {size / 2**20 / t_read:.0f} MiB/s, "
              f"ratio {t_sha / t_read:.1f}")

        shards = []
        for k in range(args.shards):
            q = folder / f"shard-{k:05d}.h5"
            q.write_bytes(p.read_bytes())
            Fs.write_checksum(q, Fs.sha256_file(q))
            shards.append(q)
        t = time.perf_counter()
        for q in shards:
            Fs.sha256_file(q)
        serial = time.perf_counter() - t
        pmmd_io._SHA256.clear()  # verify_checksums hashes once per process per unchanged file
        t = time.perf_counter()
        O.verify_checksums(shards)
        threaded = time.perf_counter() - t
        print(f"check {args.shards} shards: threaded {threaded:.3f} s, one after another {serial:.3f} s, "
              f"ratio {threaded / serial:.2f} ({O.available_cores()} cores)")
        reader_checks(p, args.images)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


def epoch(ds: ShardDataset, n: int, checked: bool) -> float:
    """Seconds to read every sample of a one-shard dataset once, its per-image CRC-32 checks on or off."""
    s = ds._shard(0)
    crc, s.crc = s.crc, (s.crc if checked else None)
    try:
        t = time.perf_counter()
        for i in range(n):
            ds[i]
        return time.perf_counter() - t
    finally:
        s.crc = crc


def first_touch(path: Path, checked: bool) -> float:
    """Seconds to open a shard and read its index and person arrays, the CRC-32 checks on or off."""
    since = R.S.CRC_SINCE
    if not checked:
        R.S.CRC_SINCE = 1 << 30  # read as a shard of a schema without CRC-32s
    try:
        t = time.perf_counter()
        with R.open_shard(path) as f:
            R.load_shard_index(f)
        return time.perf_counter() - t
    finally:
        R.S.CRC_SINCE = since


def reader_checks(path: Path, n: int, rounds: int = 5) -> None:
    ds = ShardDataset(path)
    ds[0]
    plain, checked, touch_plain, touch_checked = [], [], [], []
    for _ in range(rounds):  # interleaved, so that a change of load hits both sides
        plain.append(epoch(ds, n, False))
        checked.append(epoch(ds, n, True))
        touch_plain.append(first_touch(path, False))
        touch_checked.append(first_touch(path, True))
    plain_s, checked_s = min(plain), min(checked)
    s = ds._shard(0)
    parts = [(s.jpeg(j), s.datasets()[S.D_PACKED][int(s.map_offsets[j]):][:int(s.map_lengths[j])]) for j in range(n)]
    t = time.perf_counter()
    for a, b in parts:
        zlib.crc32(b, zlib.crc32(a))
    crc_alone = time.perf_counter() - t
    sha = min(_timed(Fs.sha256_file, path) for _ in range(3))
    kib = sum(a.size + b.size for a, b in parts) / n / 1024
    print(f"reader: one epoch of {n} samples {plain_s / n * 1e3:.2f} ms/sample without checks (bound); with the "
          f"CRC-32 checks ratio {checked_s / plain_s:.3f}; the CRC-32 of JPEG + maps alone {crc_alone / n * 1e3:.3f} "
          f"ms/sample ({kib:.0f} KiB), ratio {(plain_s + crc_alone) / plain_s:.3f}")
    print(f"reader: first touch (index + persons) {min(touch_checked) * 1e3:.2f} ms checked, "
          f"{min(touch_plain) * 1e3:.2f} ms not; the alternative, sha256 of the file at open, "
          f"{sha / n * 1e3:.3f} ms/sample, ratio {(plain_s + sha) / plain_s:.3f} of one epoch (paid before the "
          f"first sample, reading every byte)")


def _timed(fn, *a) -> float:
    t = time.perf_counter()
    fn(*a)
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
