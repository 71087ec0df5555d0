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


def conversion_times(run_times: dict, items_of_unit: Callable[[int], int]) -> dict:
    """Start-up and steady state of the last :func:`pmmd.shards.run_conversion` (its ``RUN_TIMES``):

    - ``startup_s``: pool creation to the last worker starting its first unit (None for an in-process run);
    - ``steady_per_s``: items per second once every worker runs: per worker, the items of its units after its
      first over the time from the end of its first unit to the end of its last, summed over workers (None if a
      worker ran a single unit);
    - ``span_s``: first unit start to last unit end (no start-up, no merge).
    """
    by_pid: dict[int, list] = {}
    for index, pid, t0, t1 in run_times["units"]:
        by_pid.setdefault(pid, []).append((t0, t1, items_of_unit(index)))
    rate = 0.0
    for units in by_pid.values():
        units.sort()
        if len(units) < 2:
            return dict(startup_s=None, steady_per_s=None, span_s=None)
        rate += sum(n for _, _, n in units[1:]) / (units[-1][1] - units[0][1])
    first = [u[0][0] for u in by_pid.values()]
    created = run_times["pool_created"]
    return dict(startup_s=None if created is None else max(first) - created, steady_per_s=rate,
                span_s=max(u[-1][1] for u in by_pid.values()) - min(first))


def min_median(values: list[float]) -> str:
    """'min / median' of samples, for the closing lines of a benchmark."""
    import statistics

    return f"{min(values):.2f} / {statistics.median(values):.2f}"
