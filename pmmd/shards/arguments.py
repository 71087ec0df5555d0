"""The conversion runner's command-line options (:func:`add_runner_arguments`: workers, threads, ``--part``, start
method, renderer) and their parsers. Light on purpose: ``pmmd-prepare DATASET --help`` builds them without
importing h5py, OpenCV or a renderer."""

from __future__ import annotations

import argparse
import multiprocessing as mp
from typing import Any, Callable

from pmmd.render.api import DEFAULT_RENDERER, RENDERERS
from pmmd.threads import WORKER_THREADS

DEFAULT_MP_CONTEXT = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"


def parse_part(text: str | None) -> tuple[int, int] | None:
    """'i/N' -> (i, N) with 0 <= i < N; 'auto' -> this Slurm array task's part (:mod:`pmmd.shards.slurm`); None
    stays None."""
    if text is None:
        return None
    if str(text).strip() == "auto":
        from pmmd.shards.slurm import slurm_array_part

        return slurm_array_part()
    try:
        i, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise ValueError(f"--part must look like i/N, got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        hint = f" (e.g. --part {n - 1}/{n} for the last one)" if n >= 1 and i == n else ""
        raise ValueError(f"--part {text}: parts are numbered 0..N-1, so i must be in 0..{max(n, 1) - 1}{hint}")
    return i, n


def argparse_type(fn: Callable[[str], Any]) -> Callable[[str], Any]:
    """``fn`` with its ValueError shown by argparse (argparse hides a type function's ValueError text)."""
    def wrapped(text: str) -> Any:
        try:
            return fn(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    wrapped.__name__ = fn.__name__
    return wrapped


def whole_number(lowest: int) -> Callable[[str], int]:
    """An argparse type (wrapped by :func:`argparse_type`) for a whole number >= ``lowest``; its errors name the
    rule (``must be >= 1, got 0``, ``expected a whole number, got 'x'``)."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise ValueError(f"expected a whole number, got {text!r}") from None
        if n < lowest:
            raise ValueError(f"must be >= {lowest}, got {n}")
        return n
    parse.__name__ = f"whole_number_from_{lowest}"
    return argparse_type(parse)


def add_runner_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers``, ``--part``, ``--threads``, ``--mp-context`` and ``--renderer`` to a converter's command
    line."""
    parser.add_argument("--workers", type=whole_number(1), default=1,
                        help="worker processes (default 1: in-process)")
    parser.add_argument("--part", type=argparse_type(parse_part), default=None, metavar="i/N|auto",
                        help="convert only units with index %% N == i; 'auto': this Slurm array task's part "
                             "(docs/slurm/prepare_array.sbatch)")
    parser.add_argument("--threads", type=whole_number(1), default=WORKER_THREADS,
                        help="threads of each worker process (default %(default)s: --workers is the parallelism)")
    parser.add_argument("--mp-context", default=DEFAULT_MP_CONTEXT, choices=("spawn", "forkserver", "fork"),
                        help="start method of the worker processes (default %(default)s, with the converter "
                             "preloaded)")
    parser.add_argument("--renderer", choices=RENDERERS, default=DEFAULT_RENDERER,
                        help="depth / instance / visibility renderer: the exact z-buffer or open3d ray casting "
                             "(docs/rendering.md; recorded in the manifest's options; default %(default)s)")
