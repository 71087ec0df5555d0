"""Stored size and decode time of the depth + instance maps: ``new``, the rle-planar codec, against ``old``, the
schema 3-4 codec (depth LZ4, instance Zstd), in the same run, and the shard's dead tail.

    .venv/bin/python benchmarks/bench_maps.py [--scenes 8] [--persons 10] [--reps 3]

Scenes (1280 x 720, pmmd's stand-in bodies rendered with pmmd.render's z-buffer, back faces culled as the
converters render):
- ``agora-like``: ``--persons`` bodies standing on the ground, each scene seen by one of AGORA's camera kinds (the
  fixed 50 mm "hdri" camera, the 18 mm "cam00" camera 2.65 m up pitched 30 degrees down, the 28 mm "ag2" one pitched
  15 degrees), at AGORA-sample depths (log-uniform, pmmd.converters.agora.sample.DEPTHS) and columns 12-88 % of the
  width, arms down, random yaw and shape;
- ``close-crowd``: the same count at 3-15 m with f = 1538 px (benchmarks/bench_render.py's scene scaled to 1280
  wide): a stress case with ~4x the pixels of the first.

Per scene set and codec: maps bytes per image (the compressed chunks as stored), decode ms per image (read + decode
to float32 metres + uint8 instance, as ``ShardDataset`` does; min / median over ``--reps`` passes of the mean over
the images, wall clock and this thread's CPU time), the ratio new / old, and the bytes each shard file holds
beyond its payload (JPEGs + compressed map chunks + index and person arrays): the HDF5 metadata, plus any dead tail.
Schemas 3-4 store the JPEGs in 1 MiB chunks whose last one is allocated whole: that tail is printed as
``old JPEG tail``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from pmmd.shards import ShardSpec, ShardWriter
from pmmd.shards import schema as S
from pmmd.shards.reader import load_shard_index, open_shard
from pmmd.shards.synthetic import synthetic_record
from timing import run_times  # benchmarks/timing.py (scripts run from this folder)

H, W = 720, 1280
OLD = dict(depth_codec="lz4", instance_codec="zstd")  # schemas 3-4's defaults
NEW = dict(depth_codec=S.PACKED_CODEC, instance_codec=S.PACKED_CODEC)
# (kind, focal mm, camera height m, pitch deg down): AGORA's camera kinds (pmmd.converters.agora.reader)
CAMERAS = (("hdri", 50.0, 1.7, 0.0), ("cam0", 18.0, 2.65, 30.0), ("ag2", 28.0, 1.7, 15.0))


def _rx(deg: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(rad: float) -> np.ndarray:
    c, s = np.cos(rad), np.sin(rad)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _bodies(rng: np.random.Generator, n: int):
    import torch

    from pmmd.body import standin_body_model
    from pmmd.converters.agora.sample import _pose

    bm = standin_body_model()
    poses = [_pose(rng) for _ in range(n)]
    with torch.no_grad():
        out = bm(betas=torch.tensor(rng.normal(0, 0.8, (n, 10)), dtype=torch.float32),
                 global_orient=torch.zeros(n, 3), body_pose=torch.tensor(np.stack([p[1] for p in poses]),
                                                                         dtype=torch.float32))
    return [v.numpy().astype(np.float64) for v in out["vertices"]], np.asarray(bm.faces)


def agora_like(rng: np.random.Generator, k: int, n: int):
    """Vertices (camera frame, OpenCV), faces and K of one AGORA-like scene."""
    from pmmd.converters.agora.sample import DEPTH_CAM0, DEPTHS

    kind, focal, height, pitch = CAMERAS[k % len(CAMERAS)]
    f = focal / 36.0 * W
    K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
    lo, hi = DEPTHS["dataframe"] if kind != "cam0" else DEPTH_CAM0
    verts, faces = _bodies(rng, n)
    out = []
    for v in verts:
        z = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        x = (rng.uniform(0.12, 0.88) * W - W / 2) / f * z
        v = v @ _ry(rng.uniform(-np.pi, np.pi)).T
        v = v * np.array([1.0, -1.0, -1.0])  # y up -> the y-down camera frame, facing the camera at yaw 0
        v = v + np.array([x, height - v[:, 1].max(), z])  # feet on the ground, `height` below the camera
        out.append(v @ _rx(pitch).T)  # the camera pitched down: the scene rotates up in its frame
    return out, faces, K


def close_crowd(rng: np.random.Generator, k: int, n: int):
    from bench_render import bodies  # benchmarks/bench_render.py

    f = 1000.0 * W / 832
    verts, faces, _ = bodies(n, seed=100 + k)
    return verts, faces, np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])


def scene_records(make, scenes: int, persons: int) -> list[dict]:
    from pmmd.render import render_bodies

    rng = np.random.default_rng(0)
    recs = []
    for k in range(scenes):
        verts, faces, K = make(rng, k, persons)
        r = render_bodies(verts, faces, K, (H, W), cull_backfaces=True)
        rec = synthetic_record(rng, H, W, len(verts), source=f"scene/{k:03d}.png")  # maps replaced below
        rec.update(depth=r.depth.astype(np.float32), instance=r.instance.astype(np.uint8), K=K)
        recs.append(rec)
    return recs


def write(path: Path, recs: list[dict], codecs: dict) -> None:
    spec = ShardSpec("synthetic", "train", "bench_j24", "bench_j24", 24, 24, **codecs)
    with ShardWriter(path, spec) as w:
        for r in recs:
            w.add(r)


def stored_bytes(f, name: str) -> int:
    ds = f[name]
    return sum(ds.id.get_chunk_info(k).size for k in range(ds.id.get_num_chunks()))


def payload_bytes(f) -> int:
    """JPEG bytes + stored chunks of the map datasets + storage of every other dataset."""
    total = 0

    def visit(name, obj):
        nonlocal total
        if not hasattr(obj, "dtype"):
            return
        if name == S.D_JPEG:
            total += int(sum(x.size for x in obj[()])) if obj.dtype.kind == "O" else int(f[S.D_JPEG_OFFSETS][-1])
        elif name in (S.D_PACKED, S.D_DEPTH, S.D_INSTANCE):
            total += stored_bytes(f, name)
        else:
            total += obj.id.get_storage_size()

    f.visititems(visit)
    return total


def measure(path: Path, reps: int) -> dict:
    f = open_shard(path)
    s = load_shard_index(f)
    n = len(s.source)
    names = (S.D_PACKED,) if s.map_lengths is not None else (S.D_DEPTH, S.D_INSTANCE)
    maps = sum(stored_bytes(f, k) for k in names) / n

    def one_pass():
        for j in range(n):
            s.maps(j)

    ts = [t / n for t in run_times(one_pass, reps)]
    cpu = []  # this thread's CPU time: on a shared machine wall time also counts the time others held the core
    for _ in range(reps):
        c0 = time.thread_time()
        one_pass()
        cpu.append((time.thread_time() - c0) / n)
    overhead = path.stat().st_size - payload_bytes(f)
    jpeg = sum(s.jpeg(j).size for j in range(n))
    f.close()
    return dict(maps=maps, tmin=1e3 * min(ts), tmed=1e3 * statistics.median(ts), overhead=overhead,
                cmin=1e3 * min(cpu), cmed=1e3 * statistics.median(cpu),
                jpeg=jpeg, n=n)


def check_exact(path: Path, recs: list[dict]) -> None:
    with open_shard(path) as f:
        s = load_shard_index(f)
        for j, r in enumerate(recs):
            mm, inst = s.maps(j, metres=False)
            if not (np.array_equal(mm, S.encode_depth(r["depth"])) and np.array_equal(inst, r["instance"])):
                raise SystemExit(f"{path.name}: image {j} maps do not round-trip exactly")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--persons", type=int, default=10)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name, make in (("agora-like", agora_like), ("close-crowd", close_crowd)):
            recs = scene_records(make, args.scenes, args.persons)
            fg = 100 * np.mean([(r["depth"] > 0).mean() for r in recs])
            vis = np.mean([len(np.unique(r["instance"])) - 1 for r in recs])
            print(f"\n== {name}: {args.scenes} scenes of {args.persons} bodies at {W}x{H} ({vis:.1f} visible per "
                  f"image), {fg:.1f} % of the pixels covered")
            res = {}
            for label, codecs in (("old", OLD), ("new", NEW)):
                p = Path(tmp) / f"shard-{name}-{label}.h5"
                write(p, recs, codecs)
                check_exact(p, recs)
                res[label] = r = measure(p, args.reps)
                print(f"{label} ({codecs['depth_codec']} / {codecs['instance_codec']}): maps {r['maps'] / 1e3:6.1f} kB"
                      f"/image, decode {r['tmin']:.3f} / {r['tmed']:.3f} ms/image wall, {r['cmin']:.3f} / "
                      f"{r['cmed']:.3f} ms CPU (min / median of {args.reps}); file bytes beyond the payload "
                      f"{r['overhead']}")
            o, nw = res["old"], res["new"]
            tail = -o["jpeg"] % S.JPEG_BLOB_CHUNK
            print(f"new / old: maps bytes {nw['maps'] / o['maps']:.3f}, decode time {nw['tmin'] / o['tmin']:.2f} "
                  f"(min) / {nw['tmed'] / o['tmed']:.2f} (median) wall, {nw['cmin'] / o['cmin']:.2f} / "
                  f"{nw['cmed'] / o['cmed']:.2f} CPU; per person: {nw['maps'] / args.persons / 1e3:.1f} "
                  f"kB new, {o['maps'] / args.persons / 1e3:.1f} kB old")
            print(f"old JPEG tail (schemas 3-4: {S.JPEG_BLOB_CHUNK >> 20} MiB chunks) for these {o['n']} JPEGs: {tail} "
                  f"bytes; new (vlen per JPEG): none; file bytes beyond the payload {nw['overhead']}")


if __name__ == "__main__":
    main()
