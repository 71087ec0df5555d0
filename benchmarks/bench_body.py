"""Body-model speed: ms per forward (stand-in model, the same array shapes as SMPL) for 1, 10, 16 and 64 bodies.

Run: ``.venv/bin/python benchmarks/bench_body.py [--reps 15]``. One torch thread (the forward's fixed count,
:data:`pmmd.threads.FORWARD_THREADS`). Rows, medians of ``--reps`` calls:

- smplx's torch forward (``BodyModel.forward``, no grad);
- the CPU forward the loaders and converters pose with (``BodyModel.pose``, :mod:`pmmd.body.lbs`);
- the bound both must pay: the pose-corrective product (B x 207) @ (207 x 20670) alone;
- ``BodyModel.pose`` and the bound again with a cold cache (240 MB read between calls), as in a loader, whose
  other work evicts the 17 MB pose-corrective matrix between samples.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from pmmd.body import standin_body_model
from timing import run_times  # benchmarks/timing.py (scripts run from this folder)

_FLUSH = np.ones(60_000_000, np.float32)  # 240 MB, more than a 2-core VM's share of the cache


def _median_ms(fn, reps: int, cold: bool = False) -> float:
    def call():
        if cold:
            _FLUSH.sum()
        return run_times(fn, 1, warmup=False)[0]

    fn()
    return 1000 * float(np.median([call() for _ in range(reps)]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=15)
    a = ap.parse_args()
    torch.set_num_threads(1)
    bm = standin_body_model()
    g = np.random.default_rng(0)
    print(f"{'bodies':>6} {'smplx':>8} {'pose':>8} {'bound':>8} {'pose/smplx':>10} {'pose/bound':>10} "
          f"{'pose cold':>10} {'bound cold':>10}   (ms per call, median of {a.reps})")
    for batch in (1, 10, 16, 64):
        betas = g.normal(0, 1, (batch, 11)).astype(np.float32)
        betas[:, 10] = 0
        go = g.normal(0, 1, (batch, 3)).astype(np.float32)
        bp = (0.3 * g.normal(0, 1, (batch, 69))).astype(np.float32)
        tr = g.normal(0, 1, (batch, 3)).astype(np.float32)
        feat = torch.randn(batch, bm.smpl.posedirs.shape[0])
        with torch.no_grad():
            fwd = _median_ms(lambda: bm(betas, go, bp, tr), a.reps)
            bound = _median_ms(lambda: feat @ bm.smpl.posedirs, a.reps)
            bound_cold = _median_ms(lambda: feat @ bm.smpl.posedirs, a.reps, cold=True)
        pose = _median_ms(lambda: bm.pose(betas, go, bp, tr), a.reps)
        pose_cold = _median_ms(lambda: bm.pose(betas, go, bp, tr), a.reps, cold=True)
        print(f"{batch:6d} {fwd:8.2f} {pose:8.2f} {bound:8.2f} {pose / fwd:10.2f} {pose / bound:10.2f} "
              f"{pose_cold:10.2f} {bound_cold:10.2f}")


if __name__ == "__main__":
    main()
