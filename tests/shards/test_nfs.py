"""Shared (network) storage: locks judged only where their pid means something, NFS's lost LINK replies, no
rename across folders, and a merge killed at any point that ends correct when run again."""

from __future__ import annotations

import errno
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pmmd.shards import OutputFolderError, ShardDataset, ShardError, read_manifest, run_conversion
from pmmd.shards import files as F
from pmmd.shards.__main__ import main as shards_main
from pmmd.locks import machine
from pmmd.shards.outdir import record_sources

from tests.helpers import shards as H

ROOT = Path(__file__).resolve().parents[2]  # the repository: tests.helpers imports from here


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    run_conversion(H.make_units(), H.process_unit, out, H.SPEC, progress=False)
    return out


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _write_lock(out: Path, part: tuple[int, int], **info) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f".pmmd-lock.part-{part[0]}-of-{part[1]}"
    path.write_text(json.dumps(dict(part=list(part), num_units=6, start="1", since="2026-01-01 00:00:00", **info)))
    return path


@pytest.mark.parametrize("who", ["another host", "another container with this host name"])
def test_a_lock_whose_pid_cannot_be_checked_here_is_never_taken_over(tmp_path, who, capsys):
    """The pid of another host's (or another pid namespace's) lock is dead *here*; that proves nothing."""
    out = tmp_path / "out"
    here = machine()
    owner = dict(host="node-17", boot="b", pid_ns="1") if who == "another host" else dict(here, pid_ns="999")
    lock = _write_lock(out, (0, 2), pid=_dead_pid(), slurm=None, **owner)
    before = lock.read_bytes()
    with pytest.raises(OutputFolderError, match=rf"being written by another converter \(pid \d+ on {owner['host']} "):
        run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(0, 2), progress=False)
    assert lock.read_bytes() == before and "taking over" not in capsys.readouterr().err
    assert not list(out.glob("shard-*.h5"))


@pytest.mark.parametrize("case", ["this host, pid gone", "this host name, earlier boot", "requeued Slurm job"])
def test_a_lock_whose_owner_is_proven_gone_is_taken_over(reference, tmp_path, monkeypatch, capsys, case):
    out = tmp_path / "out"
    here = machine()
    if case == "this host, pid gone":
        info = dict(here, pid=_dead_pid(), slurm=None)
        said = "no longer running"
    elif case == "this host name, earlier boot":
        info = dict(here, boot="an-earlier-boot", pid=os.getpid(), slurm=None)  # that pid is alive now: reused
        said = "of an earlier boot of this host"
    else:  # the node died; Slurm ended the task and started it again (same job id, restart count + 1) elsewhere
        monkeypatch.setenv("SLURM_JOB_ID", "4242")
        monkeypatch.setenv("SLURM_CLUSTER_NAME", "c1")
        monkeypatch.setenv("SLURM_RESTART_COUNT", "1")
        info = dict(host="node-3", boot="b", pid_ns="1", pid=os.getpid(),
                    slurm=dict(job="4242", cluster="c1", restart=0))
        said = "Slurm job 4242 on node-3 before its requeue (restart 0)"
    _write_lock(out, (0, 2), **info)
    assert run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(0, 2), progress=False) is None
    err = capsys.readouterr().err
    assert "taking over the stale lock .pmmd-lock.part-0-of-2 (" in err and f"{said})" in err
    assert sorted(p.name for p in out.glob("shard-*.h5")) == [f"shard-{i:05d}.h5" for i in (0, 2, 4)]
    for name in ("shard-00000.h5", "shard-00004.h5"):
        assert (out / name).read_bytes() == (reference / name).read_bytes()
    assert not list(out.glob(".pmmd-lock*"))


def test_another_slurm_job_or_the_same_run_of_it_keeps_its_lock(tmp_path, monkeypatch):
    monkeypatch.setenv("SLURM_JOB_ID", "4242")
    monkeypatch.setenv("SLURM_RESTART_COUNT", "1")
    monkeypatch.delenv("SLURM_CLUSTER_NAME", raising=False)
    for theirs in (dict(job="4243", cluster=None, restart=0), dict(job="4242", cluster=None, restart=1)):
        out = tmp_path / theirs["job"] / str(theirs["restart"])
        _write_lock(out, (1, 2), host="node-3", boot="b", pid_ns="1", pid=7, slurm=theirs)
        with pytest.raises(OutputFolderError, match=rf"pid 7 on node-3 since .*, Slurm job {theirs['job']}, lock "):
            run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(1, 2), progress=False)


@pytest.mark.parametrize("fs", ["NFS: LINK replies lost", "no hard links, no folder fsync"])
def test_locks_shards_and_sources_publish_on_odd_file_systems(reference, tmp_path, monkeypatch, fs):
    """NFS retries a LINK whose reply was lost and reports EEXIST although it linked (open(2), O_EXCL): that is
    success, not 'a file of that name appeared'. Without hard links (some FUSE / SMB mounts) the exclusive-create
    and rename fallbacks publish the same bytes."""
    real_link, real_fsync = os.link, os.fsync
    calls = {"link": 0}

    def lost_reply(src, dst, *a, **k):
        real_link(src, dst, *a, **k)
        calls["link"] += 1
        raise FileExistsError(errno.EEXIST, "File exists", str(dst))

    def no_link(src, dst, *a, **k):
        raise OSError(errno.EPERM, "Operation not permitted", str(dst))

    def fsync(fd):
        if os.path.isdir(f"/proc/self/fd/{fd}"):
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_fsync(fd)

    if fs.startswith("NFS"):
        monkeypatch.setattr(os, "link", lost_reply)
    else:
        monkeypatch.setattr(os, "link", no_link)
        monkeypatch.setattr(os, "fsync", fsync)
    out = tmp_path / "out"
    run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(0, 2), progress=False)
    manifest = run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(1, 2), progress=False)
    assert manifest["shards"] == read_manifest(reference)["shards"]
    assert not list(out.glob(".*tmp")) and not list(out.glob(".pmmd-lock*"))
    if fs.startswith("NFS"):
        assert calls["link"] >= 6 + 2  # every shard and both locks went through a "lost" reply


def test_sources_of_two_parts_starting_at_once_are_never_replaced(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    record_sources(out, {"root": "/data/a"})
    record_sources(out, {"root": "/data/a"})
    with pytest.raises(OutputFolderError, match="converted from other inputs"):
        record_sources(out, {"root": "/data/b"})  # lost the race: refused, the first run's file stays
    assert json.loads((out / "sources.json").read_text()) == {"root": "/data/a"} and not list(out.glob(".*tmp"))


def test_nothing_is_published_by_a_rename_across_folders(tmp_path, monkeypatch):
    """Every rename and link of a split conversion and its merge stays within the output folder (atomic on NFS;
    a rename across folders is not guaranteed to be)."""
    seen = []
    for name in ("replace", "rename", "link"):
        real = getattr(os, name)

        def spy(src, dst, *a, _real=real, _name=name, **k):
            seen.append((_name, Path(src).parent, Path(dst).parent))
            return _real(src, dst, *a, **k)

        monkeypatch.setattr(os, name, spy)
    out = tmp_path / "out"
    for part in ((0, 2), (1, 2)):
        run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=part, progress=False)
    assert shards_main(["merge", str(out), "--no-progress"]) == 0
    assert len(seen) > 10 and all(src == dst == out for _, src, dst in seen), seen
    with pytest.raises(ValueError, match="is not beside"):
        F.atomic_publish(tmp_path / "x.tmp", out / "x")


_KILL = {
    "ledger": ("import pmmd.shards.manifest as M\nreal = M.write_ledger\n"
               "def write_ledger(path, rows):\n"
               "    rows = list(rows)\n"
               "    real(path, rows[: len(rows) // 2])\n"
               "    os.kill(os.getpid(), signal.SIGKILL)\n"
               "M.write_ledger = write_ledger\n"),
    "manifest": ("import pmmd.io as IO\nreal = IO.atomic_publish\n"
                 "def atomic_publish(tmp, final):\n"
                 "    if final.name == 'manifest.json':\n"
                 "        os.kill(os.getpid(), signal.SIGKILL)\n"
                 "    real(tmp, final)\n"
                 "IO.atomic_publish = atomic_publish\n"),
}


@pytest.mark.parametrize("at", ["ledger", "manifest"])
def test_a_merge_killed_midway_then_run_again_ends_correct(reference, tmp_path, at):
    """SIGKILL while the ledger is half written, or after the new ledger is published but before the manifest:
    the folder stays unmerged (no manifest: loaders refuse it), and the same merge run again writes exactly the
    uninterrupted run's manifest and ledger and removes the killed merge's temporary file. Another host's
    temporary file is left alone (its pid cannot be checked here)."""
    out = tmp_path / "out"
    run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(0, 2), progress=False)
    run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(1, 2), progress=False)
    (out / "manifest.json").unlink()
    (out / "rejects.jsonl").write_text("stale\n")  # e.g. of an earlier merge
    foreign = out / ".manifest.json.node-9-777.tmp"
    foreign.write_text("{}")
    code = f"import os, signal, sys\n{_KILL[at]}from pmmd.shards.__main__ import main\nmain(['merge', {str(out)!r}])\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == -9, r.stderr[-2000:]
    host = socket.gethostname()
    left = sorted(p.name for p in out.glob(f".*.{host}-*.tmp"))
    assert len(left) == 1 and left[0].startswith(f".{'rejects.jsonl' if at == 'ledger' else 'manifest.json'}.{host}-")
    assert not (out / "manifest.json").exists()
    with pytest.raises(ShardError, match="no manifest"):
        ShardDataset(out)
    assert shards_main(["merge", str(out), "--no-progress"]) == 0
    assert (out / "manifest.json").read_text() == (reference / "manifest.json").read_text()
    assert (out / "rejects.jsonl").read_bytes() == (reference / "rejects.jsonl").read_bytes()
    assert not list(out.glob(f".*.{host}-*.tmp")) and foreign.exists()
    assert len(ShardDataset(out)) == len(ShardDataset(reference))


def test_the_merge_only_command_is_one_line_when_it_cannot_merge(reference, tmp_path, capsys):
    out = tmp_path / "out"
    run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part=(0, 2), progress=False)
    capsys.readouterr()
    empty = tmp_path / "empty"
    empty.mkdir()
    for folder, says, status in ((out, r"shards incomplete: missing units \[1, 3, 5\] of 6", 1),
                                 (empty, r"no shard-\*\.h5 in ", 1),
                                 (tmp_path / "nowhere", r"nowhere is not a folder", 2)):  # nothing to merge: usage
        assert shards_main(["merge", str(folder), "--no-progress"]) == status
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("merge failed: ") and re.search(says, err), err
    assert not (out / "manifest.json").exists()
