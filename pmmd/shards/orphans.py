"""Pool processes that go when the converting process goes: the kernel's parent-death signal (Linux).

A pool worker watches the converting process from a Python thread (:func:`pmmd.shards.runner._watch_parent`),
which runs only when the worker's main thread lets go of the GIL: a worker inside a long C call that keeps it (a
big ``json.loads`` or unpickling, ``list.sort``) converts on as an orphan until the call returns.
``prctl(PR_SET_PDEATHSIG, SIGKILL)`` asks the kernel instead, which kills the process when the thread that forked
it exits, GIL or not. The chain under the forkserver start method: converting process -> forkserver (started by
it; this module is among its preloads, and importing it there sets the signal, :func:`guard_forkserver`) -> pool
workers (:func:`die_with_parent` in the pool initializer). Under fork and spawn the workers are the converting
process's own children.

A process killed so leaves its temporary files; the next run of the same units removes them
(:func:`pmmd.shards.runner.run_conversion`).

The signal follows the forking *thread*: a server started from a thread that then ends dies with that thread
(multiprocessing starts a new one for the next pool), and a server that other code started before, without this
module among its preloads, has no signal: its workers are stopped by their watcher thread alone.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent() -> bool:
    """Have the kernel SIGKILL this process when the thread that forked it exits. True if set (Linux and a libc
    with ``prctl``); False elsewhere, where nothing changes."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def in_forkserver() -> bool:
    """True while ``multiprocessing.forkserver.main`` runs in this process, i.e. in a forkserver importing its
    preload modules (the only code of pmmd a forkserver runs itself)."""
    fs = sys.modules.get("multiprocessing.forkserver")
    code = getattr(getattr(fs, "main", None), "__code__", None)
    frame = sys._getframe()
    while frame is not None:
        if frame.f_code is code:
            return True
        frame = frame.f_back
    return False


def guard_forkserver() -> bool:
    """In a forkserver: the parent-death signal, so that the server, and with it every worker it forked, dies with
    the converting process that started it (the server would otherwise wait for its workers: each holds a copy of
    the pipe whose end tells it that process is gone). True if set. Elsewhere nothing is done."""
    return in_forkserver() and die_with_parent()


def orphaned(expected_parent: int | None) -> bool:
    """After :func:`die_with_parent`: whether the OS parent had already gone before the signal was set (its pid is
    no longer this process's parent). None: not known, never orphaned here."""
    return expected_parent is not None and os.getppid() != expected_parent


guard_forkserver()
