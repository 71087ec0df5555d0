"""Cost of the integrity machinery (docs/reliability.md): the disk-full-safe HDF5 file object and the checksums.

    .venv/bin/python benchmarks/bench_integrity.py [--images 48] [--shards 4]

1. Writing a shard through :class:`pmmd.shards.files.GuardedFile` (h5py's file-object driver) vs HDF5's own sec2
   driver on the same records (bound: the sec2 run).
2. sha256 of a shard (done once at write time, and when resume / merge / verify check it) vs reading the same
   bytes (bound: a plain read), and the threaded check of several shards vs one after another.
Files are in the page cache; absolute times move by about +-30 % between runs on a shared 2-core VM, the ratios
less.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pmmd.shards import ShardSpec, ShardWriter
from pmmd.shards import files as Fs
from pmmd.shards import outdir as O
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
        O._VERIFIED.clear()
        t = time.perf_counter()
        O.verify_checksums(shards)
        threaded = time.perf_counter() - t
        print(f"check {args.shards} shards: threaded {threaded:.3f} s, one after another {serial:.3f} s, "
              f"ratio {threaded / serial:.2f} ({O.available_cores()} cores)")


if __name__ == "__main__":
    main()
