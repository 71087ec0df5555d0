"""Shard read benchmark: random-access samples/s with and without JPEG decode, map decode times, bytes per sample.

    .venv/bin/python benchmarks/bench_shards.py [--images 200] [--persons 10] [--codecs rle-planar lz4]

Numbers are for synthetic photo-like images (smooth colour field + noise + ellipse "bodies") with the files in the
page cache, one process. Every rate is also printed as a ratio to a bound measured in the same run on the same bytes
(cv2.imdecode of the stored JPEGs alone), since absolute timings move by about +-30 % between runs on a shared
2-core VM.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pmmd.shards import ShardDataset, ShardSpec, ShardWriter
from pmmd.shards import schema as S
from pmmd.shards.reader import load_shard_index, open_shard
from pmmd.shards.synthetic import synthetic_record

SIZES = ((512, 832), (720, 1280))


def rate(fn, indices) -> float:
    t = time.perf_counter()
    for i in indices:
        fn(i)
    return len(indices) / (time.perf_counter() - t)


def chunk_bytes(ds) -> int:
    return sum(ds.id.get_chunk_info(k).size for k in range(ds.id.get_num_chunks()))


def bench(h: int, w: int, n: int, persons: int, codec: str, folder: Path, records: list) -> None:
    inst = codec if codec == S.PACKED_CODEC else "zstd"
    spec = ShardSpec("synthetic", "train", "bench_j24", "bench_j24", 24, 24, depth_codec=codec, instance_codec=inst)
    path = folder / f"shard-{h}x{w}-{codec}.h5"
    t = time.perf_counter()
    with ShardWriter(path, spec) as wr:
        for r in records:
            wr.add(r)
    write_ms = (time.perf_counter() - t) / n * 1e3
    rng = np.random.default_rng(1)
    idx = rng.integers(0, n, 3 * n)

    with open_shard(path) as f:
        sh = load_shard_index(f)
        blobs = [sh.jpeg(j) for j in range(n)]
        maps = (S.D_PACKED,) if sh.map_lengths is not None else (S.D_DEPTH, S.D_INSTANCE)
        sizes = dict(
            image=sum(b.size for b in blobs), maps=sum(chunk_bytes(f[k]) for k in maps),
            persons=sum(f[f"{S.G_PERSONS}/{k}"].id.get_storage_size() for k in f[S.G_PERSONS]),
        )
        # Map decode alone: read the chunk(s) of one image's maps and decode them, as the reader does.
        dms = []
        for j in idx[: 2 * n]:
            t0 = time.perf_counter()
            sh.maps(int(j))
            dms.append(time.perf_counter() - t0)
    total = path.stat().st_size

    def imdecode_only(j):
        bgr = cv2.imdecode(blobs[j], cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=bgr)

    full = ShardDataset(path)
    nodec = ShardDataset(path, decode_image=False)
    blob_only = ShardDataset(path, decode_image=False, maps=False)
    for d in (full, nodec, blob_only):
        d[0]  # first touch: index + person arrays
    r_dec = rate(imdecode_only, idx)
    r_full = rate(full.__getitem__, idx)
    r_nodec = rate(nodec.__getitem__, idx)
    r_blob = rate(blob_only.__getitem__, idx)
    q = lambda v: f"median {np.median(v) * 1e3:.3f} ms, p95 {np.percentile(v, 95) * 1e3:.3f} ms"  # noqa: E731
    print(f"\n== {w}x{h}, {persons} persons/image, {n} images, depth codec {codec}, instance codec {spec.instance_codec}")
    print(f"write: {write_ms:.1f} ms/sample (JPEG q{spec.jpeg_quality} encode + maps + index)")
    print(f"maps decode (read, depth -> float32 m, instance): {q(dms)}")
    print(f"cv2.imdecode alone (bound):           {r_dec:8.0f} samples/s")
    print(f"full sample (JPEG + maps + persons):  {r_full:8.0f} samples/s = {r_full / r_dec:.2f} x decode-alone")
    print(f"no JPEG decode (blob + maps + persons): {r_nodec:6.0f} samples/s = {r_nodec / r_dec:.1f} x decode-alone")
    print(f"no JPEG decode, no maps:              {r_blob:8.0f} samples/s = {r_blob / r_dec:.1f} x decode-alone")
    per = {k: v / n for k, v in sizes.items()}
    parts = ", ".join(f"{k} {v / 1024:.1f}" for k, v in per.items())
    print(f"bytes/sample: {total / n / 1024:.1f} KiB in the file ({parts} KiB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--persons", type=int, default=10)
    ap.add_argument("--codecs", nargs="+", default=[S.PACKED_CODEC, "lz4"], choices=S.MAP_CODECS,
                    help="depth codecs (instance: the same for rle-planar, else zstd)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for h, w in SIZES:
            rng = np.random.default_rng(0)
            recs = [synthetic_record(rng, h, w, args.persons, source=f"img/{i:05d}.png") for i in range(args.images)]
            fg = np.mean([(r["depth"] > 0).mean() for r in recs])
            print(f"\n[{w}x{h}: synthetic maps cover {100 * fg:.0f} % of the pixels]")
            for codec in args.codecs:
                bench(h, w, args.images, args.persons, codec, Path(tmp), recs)


if __name__ == "__main__":
    main()
