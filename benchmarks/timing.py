"""Wall-clock samples of a callable, shared by the benchmark scripts (each prints its own statistics)."""

from __future__ import annotations

import time
from typing import Callable


def run_times(fn: Callable[[], object], reps: int, warmup: bool = True,
              sync: Callable[[], object] | None = None) -> list[float]:
    """Seconds of ``reps`` calls of ``fn`` (after one untimed call when ``warmup``); ``sync`` (e.g.
    ``torch.cuda.synchronize``) runs before and after each timed call, so asynchronous work is counted."""
    if warmup:
        fn()
    out = []
    for _ in range(reps):
        if sync:
            sync()
        t = time.perf_counter()
        fn()
        if sync:
            sync()
        out.append(time.perf_counter() - t)
    return out


def wall(cmd: list[str]) -> float:
    """Seconds a command takes as a fresh process (stdout discarded; a failure raises)."""
    import subprocess

    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0
