"""pmmd.locks: a stale lock is taken over only while it still holds the owner judged gone (the converters' and
pmmd-train's uses: tests/shards/test_nfs.py, tests/train/test_run_folder.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from pmmd.locks import LockFile, machine


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_takeover_never_removes_a_lock_made_meanwhile(tmp_path, capsys):
    """Two runs judge one stale lock at once; the first takes it over and creates its own. The second's takeover
    must leave that new lock in place (a plain unlink would remove it, and both runs would write the folder)."""
    path = tmp_path / ".pmmd-lock.train"
    stale = dict(machine(), pid=_dead_pid(), start="1", slurm=None, since="2026-01-01 00:00:00")
    path.write_text(json.dumps(stale))
    lock = LockFile(path)
    why = lock.gone(stale)
    assert why == f"pid {stale['pid']}, no longer running"
    newer = dict(stale, pid=os.getpid(), since="2026-01-01 00:00:01")  # the first run's lock
    path.write_text(json.dumps(newer))
    assert not lock.take_over(path, stale, why, "pmmd-train: run")
    assert json.loads(path.read_text()) == newer and "taking over" not in capsys.readouterr().err
    path.write_text(json.dumps(stale))
    assert lock.take_over(path, stale, why, "pmmd-train: run") and not path.exists()
    assert capsys.readouterr().err == f"pmmd-train: run: taking over the stale lock {path.name} ({why})\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing left aside
