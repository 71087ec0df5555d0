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


def prepare_command(dataset: str, *args: str) -> list[str]:
    """``pmmd-prepare DATASET ARGS`` as a fresh process of this interpreter."""
    import sys

    return [sys.executable, "-m", "pmmd.cli.prepare", dataset, *args]


def fresh_process_rates(label: str, command: Callable[[int], list[str]], n: int, startup: float, reps: int,
                        what: str, decode_rate: float) -> None:
    """Print the end-to-end rate of ``command(rep)`` (a conversion of ``n`` items as a fresh process, median of
    ``reps``), the rate without the parent's ``startup`` seconds, and how many times faster decoding alone is."""
    import statistics

    dt = statistics.median(command_seconds(command(r)) for r in range(reps))
    rate = n / dt
    print(f"convert {label}: {rate:6.2f} {what}/s end to end ({dt:.1f} s for {n} {what}), "
          f"{n / max(dt - startup, 1e-9):6.2f} {what}/s without the parent's start-up; "
          f"decode-only / convert = {decode_rate / rate:.1f}")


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


# (label, --workers, --threads) of the conversion benchmarks (bench_agora.py, bench_3dpw.py)
WORKER_CONFIGS = (("1 worker", 1, 1), ("1 worker, 2 threads", 1, 2), ("2 workers", 2, 1))


def _load() -> str:
    import os

    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def compare_workers(convert: Callable[[int, int, str], object], items_of_unit: Callable[[int], int],
                    decode_ms: Callable[[], float], reps: int, what: str, spawn: bool = True) -> None:
    """Time ``convert(workers, threads, mp_context)`` (a conversion into a fresh folder) in every
    :data:`WORKER_CONFIGS`, ``reps`` times, each rep after ``decode_ms()`` (the bound: ms per item decoding the
    source images alone), and print per-rep lines and the summary the conversion benchmarks share: 1-worker steady
    ms per item and its ratio to the bound, 2 threads vs 1, 2 workers vs 1 (steady state and end to end), pool
    start-up (first pool of the process, later pools, a spawn pool) and each worker's first-unit warm-up. The
    caller has run one conversion already (imports, numba cache, body model of this process)."""
    import time

    from pmmd.shards import runner as R
    from pmmd.shards.arguments import DEFAULT_MP_CONTEXT

    res: dict[str, dict[str, list]] = {name: {} for name, _, _ in WORKER_CONFIGS}
    bound, startups, warmups = [], [], []
    for rep in range(reps):
        load0 = _load()
        bound.append(decode_ms())
        for name, workers, threads in WORKER_CONFIGS:
            t0, c0 = time.perf_counter(), time.process_time()
            convert(workers, threads, DEFAULT_MP_CONTEXT)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            ct = conversion_times(R.RUN_TIMES, items_of_unit)
            for k, v in (("steady", ct["steady_per_s"]), ("wall", wall), ("cpu", cpu)):
                res[name].setdefault(k, []).append(v)
            if workers > 1:
                startups.append(ct["startup_s"])
                warmups.append(first_unit_extra(R.RUN_TIMES))
        one, two = res["1 worker"]["steady"][-1], res["2 workers"]["steady"][-1]
        if one is None or two is None:
            raise SystemExit("a worker ran a single unit: no steady state to measure (more frames or smaller units)")
        print(f"rep {rep}: load {load0} -> {_load()}; decode {bound[-1]:.1f} ms/{what}; 1 worker {1000 / one:.1f} "
              f"ms/{what} ({1000 / one / bound[-1]:.2f}x decode); 1 worker 2 threads "
              f"{1000 / res['1 worker, 2 threads']['steady'][-1]:.1f} ms/{what}; 2 workers {two:.2f} {what}s/s "
              f"({two / one:.2f}x 1 worker); pool start-up {startups[-1]:.2f} s", flush=True)
    spawned = None
    if spawn:
        convert(2, 1, "spawn")
        spawned = conversion_times(R.RUN_TIMES, items_of_unit)["startup_s"]
    one, two, thr = res["1 worker"], res["2 workers"], res["1 worker, 2 threads"]
    ms = lambda r: [1000 / s for s in r["steady"]]  # noqa: E731
    ratio = lambda a, b: [x / y for x, y in zip(a, b)]  # noqa: E731
    print(f"\nsummary over {reps} reps (min / median), load now {_load()}:")
    print(f"  decode alone (cv2.imread, 1 thread)    ms/{what}  {min_median(bound)}")
    print(f"  1 worker, steady state                 ms/{what}  {min_median(ms(one))}")
    print(f"  1 worker / decode, same rep            ratio     {min_median(ratio(ms(one), bound))}   "
          f"(target: <= 3.0)")
    print(f"  1 worker, 2 threads, steady state      ms/{what}  {min_median(ms(thr))}; speed vs 1 thread "
          f"{min_median(ratio(thr['steady'], one['steady']))}; CPU per {what} vs 1 thread "
          f"{min_median(ratio(thr['cpu'], one['cpu']))}")
    print(f"  2 workers, steady state                {what}s/s  {min_median(two['steady'])}")
    print(f"  2 workers / 1 worker, steady, same rep ratio     {min_median(ratio(two['steady'], one['steady']))}   "
          f"(target: >= 1.8)")
    print(f"  2 workers / 1 worker, end to end       ratio     {min_median(ratio(one['wall'], two['wall']))}   "
          f"(start-up, warm-up and merge included)")
    later = min_median(startups[1:]) if startups[1:] else "-"
    print(f"  pool start-up (forkserver, preloaded)  s         first pool of the process {startups[0]:.2f} "
          f"(forkserver start + imports, once per process); later pools {later}"
          + (f"; a spawn pool {spawned:.2f}" if spawned is not None else ""))
    print(f"  worker warm-up (first unit - a later)  s         {min_median(warmups)}   (body model load, first "
          f"dataframe / sequence)")


def first_unit_extra(run_times: dict) -> float:
    """Mean over workers of (first unit's duration - median duration of its later units), seconds."""
    import statistics

    by_pid: dict[int, list] = {}
    for _, pid, t0, t1 in run_times["units"]:
        by_pid.setdefault(pid, []).append((t0, t1 - t0))
    extra = [sorted(u)[0][1] - statistics.median(d for _, d in sorted(u)[1:]) for u in by_pid.values() if len(u) > 1]
    return statistics.mean(extra) if extra else float("nan")


def time_shard_writer() -> None:
    """Add the shard writer's time (per record: validation, JPEG and depth encoding, HDF5 appends; per shard: close,
    fsync, checksum, publish) to ``pmmd.converters.timers.TIMES`` as 'shard_write' / 'shard_close', for a
    benchmark's in-process stage breakdown (benchmark-only instrumentation)."""
    from pmmd.converters.timers import Timer
    from pmmd.shards import writer as W

    for name, stage in (("write", "shard_write"), ("close", "shard_close")):
        def timed(self, *a, _fn=getattr(W.ShardWriter, name), _stage=stage, **k):
            with Timer(_stage):
                return _fn(self, *a, **k)

        setattr(W.ShardWriter, name, timed)


def deferred_draw_ms(ds, reps: int, batch: int = 8) -> dict[str, list[float]]:
    """{device: ms per sample of each of ``reps`` draws}: the training step's draw (pose + torch z-buffer,
    :class:`pmmd.augment.deferred.DeferredMaps`) of a batch of ``batch`` samples of a ``maps: deferred`` dataset
    ``ds``, on the CPU and on CUDA when there is one (the batch moved to the device inside the timed call)."""
    import torch

    from pmmd.data import collate
    from pmmd.train.targets import maps_for

    items = [ds[k % len(ds)] for k in range(batch)]
    maps = maps_for(torch.nn.Module(), {"x": ds})
    out = {}
    for dev in ["cpu"] + (["cuda"] if torch.cuda.is_available() else []):
        def draw():
            images, targets = collate(items)
            targets = [{k: v.to(dev) if torch.is_tensor(v) else v for k, v in t.items()} for t in targets]
            maps(images.to(dev), targets, dev)

        sync = torch.cuda.synchronize if dev == "cuda" else None
        out[dev] = [1e3 * t / batch for t in run_times(draw, reps, sync=sync)]
    return out
