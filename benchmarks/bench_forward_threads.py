"""Why converters pose bodies with one fixed torch thread count (pmmd.threads.FORWARD_THREADS).

Run: ``.venv/bin/python benchmarks/bench_forward_threads.py [--bodies 8] [--reps 10]``. Poses the same bodies
(stand-in model, SMPL's shapes) with torch limited to 1 and to 2 intra-op threads, in float32 (what converters
store) and float64, and prints whether the results are bit-identical across thread counts (they are not, so
converter output would depend on ``--workers`` and the machine's cores) and the ms per forward of each, with the
ratio 2 threads / 1 thread measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from pmmd.body import standin_body_model
from pmmd.converters.posing import pose_bodies
from pmmd.threads import torch_threads


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bodies", type=int, default=8)
    ap.add_argument("--reps", type=int, default=10)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    p = a.bodies
    betas = np.concatenate([rng.normal(size=(p, 10)), np.zeros((p, 1))], 1).astype(np.float32)
    go, bp = (rng.normal(size=(p, 3)) * 0.3).astype(np.float32), (rng.normal(size=(p, 69)) * 0.2).astype(np.float32)
    tr = (rng.normal(size=(p, 3)) + [0, 0, 5]).astype(np.float32)
    for dtype in (torch.float32, torch.float64):
        model = standin_body_model("neutral", kid=True).to(dtype)
        out, ms = {}, {}
        for n in (1, 2):
            torch.set_num_threads(n)
            with torch.no_grad():  # the plain forward at n threads (pose_bodies itself pins the count)
                out[n] = model(betas, go, bp, tr)["vertices"].numpy()
                t = time.perf_counter()
                for _ in range(a.reps):
                    model(betas, go, bp, tr)
                ms[n] = (time.perf_counter() - t) / a.reps * 1e3
        diff = float(np.abs(out[1] - out[2]).max())
        print(f"{str(dtype)[6:]}: {p} bodies, 1 vs 2 threads bit-identical: {np.array_equal(out[1], out[2])} "
              f"(max |diff| {diff:.2e} m); ms per forward: 1 thread {ms[1]:.1f}, 2 threads {ms[2]:.1f}, "
              f"ratio 2/1 {ms[2] / ms[1]:.2f}")
    model = standin_body_model("neutral", kid=True)
    with torch_threads(2):
        a2 = pose_bodies(model, betas, go, bp, tr)["vertices"]
    with torch_threads(1):
        a1 = pose_bodies(model, betas, go, bp, tr)["vertices"]
    print(f"pose_bodies (fixed thread count) bit-identical whatever the caller's threads: {np.array_equal(a1, a2)}")


if __name__ == "__main__":
    main()
