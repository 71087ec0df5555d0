"""Threads per process: how many cores one pmmd process lets its ray casting, torch and OpenCV use.

A process uses every core it may run on unless told otherwise. A conversion (:func:`pmmd.shards.run_conversion`)
runs each worker -- the converting process itself with ``workers=1`` -- with :data:`WORKER_THREADS` (1) threads
unless given ``threads``: the worker count is the parallelism, because a converter's stages (PNG / JPEG codecs,
the z-buffer, a fixed-thread body-model forward) hardly use a second thread, while a second process doubles the
throughput (benchmarks/bench_agora.py measures both). :func:`set_process_threads` (a pool's initializer) and
:func:`process_threads` (in-process, restored after) set torch's intra-op threads, OpenCV's threads and
:func:`default_threads`, which :class:`pmmd.render.RayRenderer` reads when it is given no ``threads``.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

_LIMIT: int | None = None  # set by set_process_threads; None = every core


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def default_threads() -> int:
    """Threads a pmmd stage uses by default: this process's limit if one was set, else every core it may use."""
    return _LIMIT or available_cores()


WORKER_THREADS = 1  # threads of each conversion worker by default (module docstring)


def training_threads(threads: int | None, loader_workers: int, processes: int = 1) -> int:
    """Torch intra-op threads of one training process: ``threads`` if given, else the cores this process may use
    shared by the ``processes`` training processes of the machine (torchrun's ``LOCAL_WORLD_SIZE``), less the
    process's ``loader_workers`` (each a process of its own that keeps a core busy), at least 1: every core for
    torch beside a busy loader worker makes the two wait on each other (docs/training.md, "Torch threads")."""
    if threads:
        return int(threads)
    return max(1, available_cores() // max(1, int(processes)) - max(0, int(loader_workers)))


def threads_per_worker(workers: int) -> int:
    """Threads for each of ``workers`` processes sharing this machine's cores evenly."""
    return max(1, available_cores() // max(1, int(workers)))


def set_process_threads(n: int) -> None:
    """Limit this process to ``n`` threads: pmmd's default (ray casting), torch's intra-op threads and OpenCV's."""
    global _LIMIT
    import cv2
    import torch

    _LIMIT = max(1, int(n))
    if torch.get_num_threads() != _LIMIT:
        torch.set_num_threads(_LIMIT)
    cv2.setNumThreads(_LIMIT)


@contextlib.contextmanager
def process_threads(n: int) -> Iterator[None]:
    """:func:`set_process_threads` for the block, then this process's previous limits again."""
    global _LIMIT
    import cv2
    import torch

    before = (_LIMIT, torch.get_num_threads(), cv2.getNumThreads())
    set_process_threads(n)
    try:
        yield
    finally:
        _LIMIT = before[0]
        if torch.get_num_threads() != before[1]:
            torch.set_num_threads(before[1])
        cv2.setNumThreads(before[2])


# Threads of the body-model forward in conversions. A float32 (and even float64) torch forward gives results that
# depend on the intra-op thread count (reductions are split differently), so converter output would depend on
# --workers and on the machine's cores; one fixed count makes it a function of the inputs and options only.
# Measured by benchmarks/bench_forward_threads.py: one thread is not slower than two for a converter's batches.
FORWARD_THREADS = 1


@contextlib.contextmanager
def torch_threads(n: int = FORWARD_THREADS) -> Iterator[None]:
    """Run the block with torch limited to ``n`` intra-op threads, restoring the previous count after."""
    import torch

    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if before != n:
            torch.set_num_threads(before)
