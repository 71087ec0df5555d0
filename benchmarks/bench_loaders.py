"""Speed of the exact loaders per worker, against the stored JPEG's decode and against a loader without shards.

Run: ``.venv/bin/python benchmarks/bench_loaders.py [--persons 10] [--n 24] [--reps 3] [--keep DIR]``.

The scene (benchmarks/loader_scene.py): ``--images`` AGORA-like 1280 x 720 views of ``--persons`` stand-in bodies
(NOT SMPL), stored as a pmmd shard (JPEG q95, depth, instance) and as the release-style PNGs (1280 x 720 and
3840 x 2160). Every figure is single-threaded, in-process, as in one DataLoader worker (workers are the
parallelism, :func:`pmmd.data.worker_init`), and each repetition measures every row back to back, so a ratio is
taken between numbers of one repetition (min / median over ``--reps``; ``--clock cpu`` times with this
process's CPU time, which a loaded shared machine disturbs far less than wall time):

- JPEG decode of the stored images alone (cv2.imdecode): the bound the loaders are measured against;
- ``Step2Dataset`` (pipelines/augment_step2.yaml: flip, 3D padding onto 512 x 832, colour jitter, maps re-rendered
  exactly; and with ``maps: deferred``, the maps left to the step) and ``Step1CropDataset``
  (pipelines/augment_step1.yaml: 256 x 256 crops), samples/s and their ratio to the JPEG decode rate (targets:
  Step-2 >= 0.15, deferred >= 0.35, Step-1 >= 0.3); the deferred step's draw (pose + torch z-buffer) of
  a batch as its own figure, per sample on this CPU (1 thread) and on CUDA where there is one;
- a ROMP / mmhuman3d-style loader as users run one without prepared data: read the release PNG and decode it
  (mmhuman3d's LoadImageFromFile: file bytes + cv2.imdecode; BGR -> RGB), a random horizontal flip (image and SMPL
  pose mirrored), pose SMPL with the body model (all persons in one batch), project the joints, whole-body boxes
  from the projected vertices, resize (cv2 bilinear, aspect kept) and centre-pad to 512 x 832 (ROMP's
  crop / pad + cv2.resize). It makes no depth / instance maps, truncation, occlusion or colour jitter, so it does
  less than Step-2; Step-2 / baseline says what prepared shards buy per source size.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from loader_scene import model, write_scene  # benchmarks/ (scripts run from this folder)
from pmmd.augment import load_config
from pmmd.augment.tables import mirror_smpl_pose
from pmmd.data import Step1CropDataset, Step2Dataset
from pmmd.geometry import project, whole_body_box
from pmmd.shards import ShardDataset
from pmmd.shards.writer import decode_jpeg
from pmmd.threads import torch_threads
from timing import deferred_draw_ms, run_times

CANVAS = (512, 832)


class BaselineLoader(torch.utils.data.Dataset):
    """ROMP / mmhuman3d-style sample from a release image and its SMPL parameters (see the module docstring)."""

    def __init__(self, pngs: list[Path], params: Path, K_key: str, seed: int = 0) -> None:
        self.pngs = list(pngs)
        p = np.load(params)
        self.params = {k: p[k] for k in ("betas", "global_orient", "body_pose", "transl")}
        self.K = p[K_key]
        self.model = model()
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.pngs)

    def __getitem__(self, i: int):
        with open(self.pngs[i], "rb") as f:
            buf = np.frombuffer(f.read(), np.uint8)
        img = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        h, w = img.shape[:2]
        go, bp = self.params["global_orient"][i], self.params["body_pose"][i]
        tr, K = self.params["transl"][i].copy(), self.K.copy()
        if self.rng.random() < 0.5:
            img = np.ascontiguousarray(img[:, ::-1])
            go, bp = mirror_smpl_pose(go, bp)
            tr[:, 0] *= -1
            K[0, 2] = w - K[0, 2]
        with torch.no_grad(), torch_threads():
            out = self.model(self.params["betas"][i].astype(np.float32), go.astype(np.float32),
                             bp.astype(np.float32), tr.astype(np.float32))
        verts, joints = out["vertices"].double().numpy(), out["joints"].double().numpy()
        j2d, boxes = project(joints, K), whole_body_box(verts, K)
        s = min(CANVAS[0] / h, CANVAS[1] / w)
        nh, nw = round(h * s), round(w * s)
        top, left = (CANVAS[0] - nh) // 2, (CANVAS[1] - nw) // 2
        canvas = np.zeros(CANVAS + (3,), np.uint8)
        canvas[top:top + nh, left:left + nw] = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
        off = np.array([left, top], np.float64)
        sc = np.array([nw / w, nh / h])
        target = {"boxes": torch.from_numpy((boxes.reshape(-1, 2, 2) * sc + off).reshape(-1, 4).astype(np.float32)),
                  "joints2d": torch.from_numpy((j2d * sc + off).astype(np.float32)),
                  "global_orient": torch.from_numpy(go), "body_pose": torch.from_numpy(bp),
                  "betas": torch.from_numpy(self.params["betas"][i]), "transl": torch.from_numpy(tr)}
        return torch.from_numpy(canvas.transpose(2, 0, 1).copy()), target


def draw_row(ds: Step2Dataset, jpeg: list[float], loader: list[float], reps: int, batch: int = 8) -> None:
    """maps: deferred's other half, the step's draw (pmmd.augment.deferred.DeferredMaps: pose + z-buffer in torch) of
    a batch on this CPU, 1 thread, as its own figure, and loader + draw on one core as a ratio to the JPEG decode;
    on CUDA too when there is one."""
    for dev, per in deferred_draw_ms(ds, reps, batch).items():
        line = f"maps: deferred, the step's draw on {dev}: {min(per):.1f} / {statistics.median(per):.1f} ms per sample"
        if dev == "cpu":
            eq = [1e3 / (1e3 / r + p) / j for r, p, j in zip(loader, per, jpeg)]
            line += f"; loader + draw on one core: {min(eq):.3f} / {statistics.median(eq):.3f} of the JPEG decode rate"
        print(line)


def parts(blob: np.ndarray, reps: int, clock) -> None:
    """Two steps of Step-2 measured alone against the JPEG decode, min / median of ``reps`` x 20 calls: the
    colour jitter on the 512 x 832 canvas and the image warp of the fitted 0.65 scale with its anti-aliasing
    (the functions the loader calls), beside the previous pre-shrink (cv2 INTER_AREA to 832 x 468) and a bare
    bilinear warp."""
    from pmmd.augment import ColorJitter
    from pmmd.augment.warp import antialias, warp_image

    img = decode_jpeg(blob)
    s = 832 / 1280
    A = np.array([[s, 0, 0], [0, s, 22.0], [0, 0, 1]])
    canvas = warp_image(img, A, CANVAS)
    valid = np.zeros(CANVAS, bool)
    valid[22:490] = True
    jitter = ColorJitter(p=1.0)
    g = np.random.default_rng(0)

    def jit():
        for _ in range(20):
            jitter({"image": canvas.copy(), "valid": valid, "augment": {"ops": []}}, g)

    rows = {"JPEG decode (1280x720)": lambda: [cv2.imdecode(blob, cv2.IMREAD_COLOR) for _ in range(20)],
            "ColorJitter p=1 on the 512x832 canvas (with its copy)": jit,
            "anti-aliasing of x0.65 (warp.antialias: Gaussian)": lambda: [antialias(img, A, CANVAS) for _ in range(20)],
            "warp_image 1280x720 -> 512x832 (antialias + bilinear)":
                lambda: [warp_image(img, A, CANVAS) for _ in range(20)],
            "previous pre-shrink 1280x720 -> 832x468 (INTER_AREA)":
                lambda: [cv2.resize(img, (832, 468), interpolation=cv2.INTER_AREA) for _ in range(20)],
            "bilinear warp 1280x720 -> 512x832 (no anti-aliasing)":
                lambda: [cv2.warpAffine(img, A[:2], CANVAS[::-1]) for _ in range(20)]}
    ms = {k: [1e3 * t / 20 for t in run_times(f, reps, clock=clock)] for k, f in rows.items()}
    jpeg = ms["JPEG decode (1280x720)"]
    print(f"{'step alone (1 thread)':58} {'ms min / med':>14} {'/ JPEG decode':>14}")
    for k, v in ms.items():
        r = [x / j for x, j in zip(v, jpeg)]
        print(f"{k:58} {min(v):6.2f} / {statistics.median(v):5.2f} {min(r):6.2f} / {statistics.median(r):5.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--persons", type=int, default=10)
    ap.add_argument("--images", type=int, default=4)
    ap.add_argument("--n", type=int, default=24, help="samples per timed repetition and row")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--keep", help="folder to keep the scene in (reused when it is there)")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall time (default) or this process's CPU time (steadier on a loaded machine)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    tmp = Path(a.keep or tempfile.mkdtemp(prefix="bench-loaders-"))
    if not (tmp / "scene.h5").is_file():
        write_scene(tmp, a.persons, a.images)
    shard = tmp / "scene.h5"
    png720, png4k = sorted((tmp / "png720").glob("*.png")), sorted((tmp / "png4k").glob("*.png"))
    d = ShardDataset(shard, decode_image=False, maps=False)
    blobs = [np.frombuffer(d[i]["image_jpeg"], np.uint8) for i in range(len(d))]
    kb = np.mean([len(b) for b in blobs]) / 1e3
    print(f"scene: {len(blobs)} images of {a.persons} stand-in bodies (NOT SMPL), 1280x720; stored JPEG q95 "
          f"{kb:.0f} kB; release PNGs {np.mean([p.stat().st_size for p in png720]) / 1e6:.1f} MB (1280x720), "
          f"{np.mean([p.stat().st_size for p in png4k]) / 1e6:.1f} MB (3840x2160)")

    def rate(get, count):
        return lambda: [get(k % count) for k in range(a.n)]

    deferred = Step2Dataset(shard, dict(load_config(None, 2), maps="deferred"))
    rows = {
        "JPEG decode of the stored image (bound)": rate(lambda k: cv2.imdecode(blobs[k], cv2.IMREAD_COLOR), len(blobs)),
        "Step2Dataset 512x832, maps re-rendered": rate(Step2Dataset(shard).__getitem__, len(blobs)),
        "Step2Dataset 512x832, maps: deferred": rate(deferred.__getitem__, len(blobs)),
        "Step1CropDataset 256x256, maps re-rendered": None,
        "baseline: 1280x720 PNG, pose, project, resize/pad": None,
        "baseline: 3840x2160 PNG, pose, project, resize/pad": None,
    }
    s1 = Step1CropDataset(shard)
    rows["Step1CropDataset 256x256, maps re-rendered"] = rate(s1.__getitem__, len(s1))
    rows["baseline: 1280x720 PNG, pose, project, resize/pad"] = rate(
        BaselineLoader(png720, tmp / "params.npz", "K720").__getitem__, len(png720))
    rows["baseline: 3840x2160 PNG, pose, project, resize/pad"] = rate(
        BaselineLoader(png4k, tmp / "params.npz", "K4k").__getitem__, len(png4k))
    for fn in rows.values():  # warm: models loaded, numba kernels compiled, caches filled
        fn()
    load0 = os.getloadavg()
    clock = time.process_time if a.clock == "cpu" else time.perf_counter
    rates: dict[str, list[float]] = {k: [] for k in rows}
    for _ in range(a.reps):
        for name, fn in rows.items():
            rates[name].append(a.n / run_times(fn, 1, warmup=False, clock=clock)[0])
    load1 = os.getloadavg()
    print(f"load average before {' '.join(f'{x:.2f}' for x in load0)}, after {' '.join(f'{x:.2f}' for x in load1)}"
          f" ({os.cpu_count()} cores); {a.clock} time; {a.n} samples per row and repetition, min / median of "
          f"{a.reps} repetitions")
    jpeg = rates["JPEG decode of the stored image (bound)"]
    base = {k: v for k, v in rates.items() if k.startswith("baseline")}
    print(f"{'loader (1 thread, in-process = per worker)':52} {'samples/s min / med':>20} {'/ JPEG decode':>16}"
          f" {'target':>7}")
    targets = {"Step2Dataset 512x832, maps: deferred": 0.35, "Step2Dataset": 0.15, "Step1CropDataset": 0.3}
    for name, r in rates.items():
        ratio = [x / j for x, j in zip(r, jpeg)]
        t = next((f">= {v}" for k, v in targets.items() if name.startswith(k)), "")
        print(f"{name:52} {min(r):9.1f} / {statistics.median(r):6.1f} {min(ratio):7.3f} / "
              f"{statistics.median(ratio):5.3f} {t:>7}")
    draw_row(deferred, jpeg, rates["Step2Dataset 512x832, maps: deferred"], a.reps)
    parts(blobs[0], a.reps, clock)
    step2 = rates["Step2Dataset 512x832, maps re-rendered"]
    for name, r in base.items():
        ratio = [x / y for x, y in zip(step2, r)]
        print(f"Step-2 from shards / {name[10:]}: {min(ratio):.2f} / {statistics.median(ratio):.2f}x")
    if not a.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
