"""Wall-clock samples of a callable, shared by the benchmark scripts (each prints its own statistics)."""

from __future__ import annotations

import time
from typing import Callable


def run_times(fn: Callable[[], object], reps: int, warmup: bool = True,
              sync: Callable[[], object] | None = None,
              clock: Callable[[], float] = time.perf_counter) -> list[float]:
    """Seconds of ``reps`` calls of ``fn`` (after one untimed call when ``warmup``); ``sync`` (e.g.
    ``torch.cuda.synchronize``) runs before and after each timed call, so asynchronous work is counted.
    ``clock``: wall time by default; ``time.process_time`` gives the CPU seconds this process got (for
    single-threaded work on a loaded machine)."""
    if warmup:
        fn()
    out = []
    for _ in range(reps):
        if sync:
            sync()
        t = clock()
        fn()
        if sync:
            sync()
        out.append(clock() - t)
    return out


def command_seconds(cmd: list[str]) -> float:
    """Wall-clock seconds of running ``cmd`` to completion in a fresh process (stdout discarded; fails loudly)."""
    import subprocess

    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t
