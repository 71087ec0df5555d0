"""Integrity of shard folders: recorded checksums are the reference, readers check what they can cheaply,
output folders are never overwritten or shared by two converters, faults (full disk, killed parent) are clean."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from pmmd.shards import (OutputFolderError, ShardDataset, ShardError, describe_sources, merge, read_manifest,
                         run_conversion)
from pmmd.shards import inspect as I
from pmmd.shards.__main__ import main as merge_main
from pmmd.cli.inspect import main as inspect_main
from pmmd.shards.files import sha256_file, write_checksum

from tests.helpers import shards as H

ROOT = Path(__file__).resolve().parents[2]  # the repository: tests.helpers imports from here
UNITS = H.make_units(4, 3)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("integrity") / "ref"
    run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
    return out


@pytest.fixture
def folder(reference, tmp_path):
    """A private copy of the finished reference output."""
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    return out


def _shard_with_persons(out: Path) -> Path:
    return next(p for p in sorted(out.glob("shard-*.h5")) if h5py.File(p, "r").attrs["num_persons"] > 0)


def _bump_transl(path: Path) -> None:
    with h5py.File(path, "r+") as f:
        f["persons/transl"][0, 0] += np.float32(0.25)


# ------------------------------------------------------------------------------------------------ corrupted shards
def test_resume_and_merge_refuse_a_corrupted_shard_instead_of_blessing_it(folder, capsys):
    bad = _shard_with_persons(folder)
    before = (folder / "manifest.json").read_text()
    _bump_transl(bad)
    with pytest.raises(OutputFolderError, match=rf"{bad.name}: sha256 differs from the checksum recorded"):
        run_conversion(UNITS, H.process_unit, folder, H.SPEC, progress=False)  # complete folder: re-merge
    (folder / "manifest.json").unlink()
    (folder / "shard-00002.h5").unlink()  # and as a resume that has a unit to do
    with pytest.raises(OutputFolderError, match=rf"{bad.name}: sha256 differs"):
        run_conversion(UNITS, H.process_unit, folder, H.SPEC, progress=False)
    assert not (folder / "shard-00002.h5").exists()  # refused before converting anything
    with pytest.raises(OutputFolderError, match=rf"{bad.name}: sha256 differs"):  # its unit is done, the merge refused
        run_conversion(UNITS, H.process_unit, folder, H.SPEC, part=(2, 4), progress=False)
    assert (folder / "shard-00002.h5").exists()
    with pytest.raises(ValueError, match=rf"{bad.name}: sha256 differs"):
        merge(folder, progress=False)
    assert merge_main(["merge", str(folder)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and bad.name in err
    assert not (folder / "manifest.json").exists()
    (folder / "manifest.json").write_text(before)
    problems, _ = I.verify(folder, progress=False)
    assert any(bad.name in p and "recorded when it was written" in p for p in problems)
    assert any(bad.name in p and "differs from the manifest" in p for p in problems)


# ----------------------------------------------------------------------------------------------- reading
def test_dataset_refuses_a_missing_listed_shard_and_an_unmerged_folder(folder):
    (folder / "shard-00001.h5").unlink()
    with pytest.raises(ShardError, match=r"1 of 4 shards listed in manifest.json are missing: shard-00001.h5"):
        ShardDataset(folder)
    (folder / "manifest.json").unlink()
    with pytest.raises(ShardError, match=r"no manifest.json.*allow_unmerged=True"):
        ShardDataset(folder)
    ds = ShardDataset(folder, allow_unmerged=True)
    assert len(ds) == sum(h5py.File(p, "r").attrs["num_images"] for p in folder.glob("shard-*.h5"))


def test_dataset_on_an_empty_folder_or_a_parent_of_outputs_says_so(reference, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no shards in"):
        ShardDataset(tmp_path / "empty")
    parent = tmp_path / "runs"
    for name in ("a", "b"):
        shutil.copytree(reference, parent / name)
    with pytest.raises(FileNotFoundError, match=r"holds no shards itself but 2 shard folder\(s\) below it \(a, b\)"):
        ShardDataset(parent)
    n = len(ShardDataset(reference))
    assert len(ShardDataset(parent, recursive=True)) == len(ShardDataset([parent / "a", parent / "b"])) == 2 * n


def test_truncated_or_unreadable_shards_are_errors_naming_the_file(folder):
    p = folder / "shard-00000.h5"
    with open(p, "r+b") as f:
        f.truncate(p.stat().st_size // 2)
    with pytest.raises(ShardError, match=r"shard-00000.h5"):
        ShardDataset(folder)
    with pytest.raises(ShardError, match=r"shard-00000.h5: not a readable HDF5 file"):
        ShardDataset(p)
    q = folder / "shard-00001.h5"
    with h5py.File(q, "r+") as h:  # break the first JPEG in place: the file still opens
        h["images/jpeg"][0] = np.zeros(h["images/jpeg"][0].size, np.uint8)
    ds = ShardDataset(q)
    with pytest.raises(ShardError, match=r"shard-00001.h5: image 0's JPEG: CRC-32 differs"):
        ds[0]



def _flip_jpeg_byte(h: h5py.File) -> None:
    blob = h["images/jpeg"][0].copy()
    blob[len(blob) // 2] ^= 0x10  # inside the entropy-coded data: the JPEG still decodes, to other pixels
    h["images/jpeg"][0] = blob


@pytest.mark.parametrize("change, what", [
    (_flip_jpeg_byte, r"image 0's JPEG"),
    (lambda h: h["persons/transl"].__setitem__((0, 0), h["persons/transl"][0, 0] + np.float32(0.25)),
     r"persons/transl"),
    (lambda h: h["images/K"].__setitem__((0, 0, 0), h["images/K"][0, 0, 0] * 1.01), r"images/K"),
    (lambda h: h.attrs.__setitem__("split", "val"), r"root attributes"),
])
def test_dataset_refuses_changed_bytes_of_a_shard_on_read(folder, change, what):
    """A changed JPEG byte, transl, K or attribute of a finished shard is a ShardError naming the shard and what
    changed when it is read (CRC-32s recorded by the writer), not a sample that silently differs; --verify names
    it too."""
    bad = _shard_with_persons(folder)
    with h5py.File(bad, "r+") as h:
        change(h)
    with pytest.raises(ShardError, match=rf"{bad.name}: {what}: CRC-32 differs from the one recorded"):
        ShardDataset(bad)[0]  # the file alone: no manifest entry whose byte count could tell
    problems, _ = I.verify(folder, progress=False)
    assert any(bad.name in p and "CRC-32 differs" in p for p in problems)


def test_older_shards_are_checked_against_their_sidecar_once_per_process(folder, monkeypatch):
    """A shard of an older schema has no CRC-32s: the dataset hashes it at construction, once per process for an
    unchanged file, and refuses it when the sha256 differs from its sidecar."""
    import pmmd.io

    for p in folder.glob("shard-*.h5"):
        with h5py.File(p, "r+") as h:  # the schema-6 layout of the same shard
            for name in ("images/crc32",):
                if name in h:
                    del h[name]
            if "crc32" in h.attrs:
                del h.attrs["crc32"]
            h.attrs["schema_version"] = 6
        p.with_name(p.name + ".sha256").unlink()
        write_checksum(p, sha256_file(p))
    manifest = json.loads((folder / "manifest.json").read_text())
    for e in manifest["shards"]:
        e["bytes"], e["sha256"] = (folder / e["file"]).stat().st_size, sha256_file(folder / e["file"])
    (folder / "manifest.json").write_text(json.dumps(manifest))
    hashed = []
    real = pmmd.io.sha256_file
    monkeypatch.setattr(pmmd.io, "sha256_file", lambda p, *a: hashed.append(Path(p).name) or real(p, *a))
    n = len(ShardDataset(folder))
    assert len(ShardDataset(folder)) == n and sorted(hashed) == sorted(p.name for p in folder.glob("shard-*.h5"))
    bad = _shard_with_persons(folder)
    _bump_transl(bad)
    with pytest.raises(ShardError, match=rf"{bad.name}: sha256 differs from the checksum recorded"):
        ShardDataset(folder)

def test_verify_names_every_bad_file_and_checks_the_ledger_content(folder, capsys):
    t = folder / "shard-00000.h5"
    with open(t, "r+b") as f:
        f.truncate(t.stat().st_size // 2)
    _bump_transl(folder / "shard-00001.h5")
    rows = (folder / "rejects.jsonl").read_text().splitlines()
    row = json.loads(rows[0])
    row["reason"] = "edited"
    rows[0] = json.dumps(row, sort_keys=True)
    (folder / "rejects.jsonl").write_text("\n".join(rows) + "\n")  # same row count, other content
    problems, _ = I.verify(folder, progress=False)
    assert any("shard-00000.h5" in p and "does not open" in p for p in problems)
    assert any("shard-00001.h5" in p and "recorded when it was written" in p for p in problems)
    assert any("rejects.jsonl" in p and "ledger_sha256" in p for p in problems)
    assert inspect_main([str(folder), "--verify", "--no-progress"]) == 1
    text = " ".join(capsys.readouterr().out.split())
    assert "shard-00000.h5" in text and "shard-00001.h5" in text and "problem(s)" in text


# ------------------------------------------------------------------------------------------ output folders
def test_files_pmmd_did_not_write_are_never_overwritten(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "shard-00001.h5").write_bytes(b"my own notes")
    with pytest.raises(OutputFolderError, match=r"shard-00001.h5 is not a readable pmmd shard.*does not overwrite"):
        run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
    assert (out / "shard-00001.h5").read_bytes() == b"my own notes"
    (out / "shard-00001.h5").unlink()
    for junk in ("shard-00099.h5", "shard-old.h5"):
        (out / junk).write_bytes(b"x")
        with pytest.raises(OutputFolderError, match=rf"{junk} \((beyond the 4 units|not a name pmmd writes)"):
            run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
        assert not list(out.glob("shard-0000*.h5")) and (out / junk).read_bytes() == b"x"
        (out / junk).unlink()


def test_a_run_with_other_inputs_is_refused(tmp_path):
    for name in ("a", "b"):
        (tmp_path / name / "fits").mkdir(parents=True)
        (tmp_path / name / "train.pkl").write_bytes(b"annotations v1")
    src = lambda r, fits="fits": describe_sources(tmp_path / r, folders={"fits": [tmp_path / r / fits]},  # noqa: E731
                                                  files=[tmp_path / r / "train.pkl"])
    out = tmp_path / "out"
    run_conversion(UNITS, H.process_unit, out, H.SPEC, part=(0, 2), progress=False, sources=src("a"))
    assert json.loads((out / "sources.json").read_text())["files_sha256"] == {
        "train.pkl": __import__("hashlib").sha256(b"annotations v1").hexdigest()}
    with pytest.raises(OutputFolderError, match=r"other inputs \(differs in \['folders', 'root'\]"):
        run_conversion(UNITS, H.process_unit, out, H.SPEC, part=(1, 2), progress=False, sources=src("b"))
    (tmp_path / "a" / "fits2").mkdir()
    with pytest.raises(OutputFolderError, match=r"differs in \['folders'\]"):
        run_conversion(UNITS, H.process_unit, out, H.SPEC, part=(1, 2), progress=False, sources=src("a", "fits2"))
    (tmp_path / "a" / "train.pkl").write_bytes(b"annotations v2")  # another dataset version
    with pytest.raises(OutputFolderError, match=r"differs in \['files_sha256'\]"):
        run_conversion(UNITS, H.process_unit, out, H.SPEC, part=(1, 2), progress=False, sources=src("a"))
    assert sorted(p.name for p in out.glob("shard-*.h5")) == ["shard-00000.h5", "shard-00002.h5"]


def test_the_agora_converter_refuses_another_root_into_an_existing_output(agora_sample, tmp_path, capsys):
    from pmmd.body.standin import standin_dir
    from pmmd.cli.prepare import main

    out = tmp_path / "out"
    shutil.copytree(agora_sample, out, ignore=shutil.ignore_patterns("agora_sample_data"))
    shutil.copytree(agora_sample / "agora_sample_data", tmp_path / "elsewhere")
    rc = main(["agora", "--root", str(tmp_path / "elsewhere"), "--split", "train", "--smpl-dir", str(standin_dir()),
               "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "converted from other inputs" in err and "'root'" in err


def test_a_complete_read_only_output_is_a_no_op(folder, capsys):
    stats = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.iterdir()}
    for p in [folder, *folder.iterdir()]:
        p.chmod(0o555 if p.is_dir() else 0o444)
    try:
        manifest = run_conversion(UNITS, H.process_unit, folder, H.SPEC, progress=False)
    finally:
        for p in [folder, *folder.iterdir()]:
            p.chmod(0o755 if p.is_dir() else 0o644)
    assert manifest == read_manifest(folder)
    assert "is complete (4 units); nothing to convert" in capsys.readouterr().out
    assert {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.iterdir()} == stats  # nothing rewritten


def _alive(pid: int) -> bool:
    from pmmd.locks import pid_alive

    return pid_alive(pid)


def _gone(pids: list[int], within: float) -> bool:
    """Whether every process of ``pids`` has exited within ``within`` seconds (polled)."""
    t0 = time.monotonic()
    while any(_alive(w) for w in pids) and time.monotonic() - t0 < within:
        time.sleep(0.05)
    return not any(_alive(w) for w in pids)


@pytest.mark.slow
def test_second_converter_refuses_and_workers_of_a_killed_parent_exit(reference, tmp_path, capsys):
    """A live owner's lock refuses a second converter (its temp files untouched); SIGKILL of the owner makes its
    pool workers exit at once; the next run takes the stale lock over and finishes with the reference content."""
    out = tmp_path / "out"
    code = ("from tests.helpers import shards as H\nfrom pmmd.shards import run_conversion\n"
            f"run_conversion(H.make_units(4, 3), H.slow_process_unit, {str(out)!r}, H.SPEC, workers=2, "
            "progress=False)\n")  # the default start method: workers forked by the forkserver, not by the parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "PMMD_TEST_DELAY": "3.0"}  # 3 records per unit: a unit takes 9 s
    child = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        H.wait_for(lambda: len(list(out.glob(".shard-*.h5.tmp"))) >= 2 or child.poll() is not None)
        assert child.poll() is None
        temps = sorted(out.glob(".shard-*.h5.tmp"))
        lock = json.loads((out / ".pmmd-lock.all").read_text())
        assert lock["pid"] == child.pid
        with pytest.raises(OutputFolderError, match=rf"being written by another converter \(pid {child.pid} on "):
            run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
        with pytest.raises(OutputFolderError, match="being written by another converter"):
            run_conversion(UNITS, H.process_unit, out, H.SPEC, part=(1, 2), progress=False)  # overlapping part
        assert all(t.exists() for t in temps)
        workers = [int(t.name.rsplit("-", 1)[1].split(".")[0]) for t in temps]
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        assert _gone(workers, within=5), "pool workers outlived their killed parent"
        assert not list(out.glob("shard-*.h5"))  # they stopped converting: no unit finished
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    manifest = run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
    assert "taking over the stale lock .pmmd-lock.all" in capsys.readouterr().err
    assert manifest["shards"] == read_manifest(reference)["shards"]
    assert not list(out.glob(".shard-*")) and not list(out.glob(".pmmd-lock*"))



@pytest.mark.slow
@pytest.mark.parametrize("start_method", ["forkserver", "fork"])
def test_workers_inside_a_c_call_that_keeps_the_gil_exit_with_their_killed_parent(reference, tmp_path, start_method):
    """Workers whose main thread is in one C call that keeps the GIL for a minute cannot run their watcher thread;
    the kernel's parent-death signal ends them with the killed converter all the same (under the forkserver: with
    the server, which dies with the converter). Their temporary files are left; the next run removes them."""
    out = tmp_path / "out"
    code = ("from tests.helpers import shards as H\nfrom pmmd.shards import run_conversion\n"
            f"run_conversion(H.make_units(4, 3), H.gil_holding_process_unit, {str(out)!r}, H.SPEC, workers=2, "
            f"progress=False, mp_context={start_method!r})\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "PMMD_TEST_DELAY": "60"}
    child = subprocess.Popen([sys.executable, "-c", code], env=env)
    workers: list[int] = []
    try:
        H.wait_for(lambda: len(list(out.glob(".shard-*.h5.tmp"))) >= 2 or child.poll() is not None)
        assert child.poll() is None
        workers = [int(t.name.rsplit("-", 1)[1].split(".")[0]) for t in out.glob(".shard-*.h5.tmp")]
        time.sleep(0.5)  # both workers are inside the call (it starts right after the temporary file)
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        assert _gone(workers, within=10), "pool workers in a GIL-holding call outlived their killed parent"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
    manifest = run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
    assert manifest["shards"] == read_manifest(reference)["shards"]
    assert not list(out.glob(".shard-*")) and not list(out.glob(".pmmd-lock*"))

# --------------------------------------------------------------------------------------------------- faults
def _one_line_disk_full(e: OutputFolderError, out: Path) -> None:
    msg = str(e)
    assert "\n" not in msg and msg.startswith(f"disk full writing {out}") and "run the same command again" in msg
    assert not list(out.glob(".*tmp")), "temporary files left behind"


def test_disk_full_is_one_line_removes_temp_files_and_resumes(reference, tmp_path, monkeypatch):
    from pmmd.shards.files import GuardedFile

    out = tmp_path / "out"
    real_write = GuardedFile._write_at_pos
    budget = {"bytes": 70_000}  # about two shards (each ~20-35 kB; before schema 4 each was over 1 MiB)

    def write(self, view):  # the file system's write(2): short, then ENOSPC, once the budget is spent
        n = min(len(view), max(0, budget["bytes"]))
        budget["bytes"] -= n
        if n == 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, view[:n])

    monkeypatch.setattr(GuardedFile, "_write_at_pos", write)
    with pytest.raises(OutputFolderError) as e:
        run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
    _one_line_disk_full(e.value, out)
    kept = sorted(p.name for p in out.glob("shard-*.h5"))
    assert kept and len(kept) < 4
    monkeypatch.setattr(GuardedFile, "_write_at_pos", real_write)
    manifest = run_conversion(UNITS, H.process_unit, out, H.SPEC, progress=False)
    assert manifest["shards"] == read_manifest(reference)["shards"]


@pytest.mark.slow
def test_disk_full_on_a_real_small_tmpfs(reference, tmp_path):
    """A 64 KiB tmpfs (needs root; about two shards): HDF5 sees no failed write (it would segfault on close), the run stops with one
    line, and resumes once there is space."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        code = ("import sys\nfrom tests.helpers import shards as H\nfrom pmmd.shards import run_conversion\n"
                "from pmmd.shards.outdir import WriteFailed\ntry:\n"
                f"    run_conversion(H.make_units(4, 3), H.process_unit, {str(mnt / 'out')!r}, H.SPEC, progress=False)\n"
                "except WriteFailed as e:\n    print(f'error: {e}', file=sys.stderr)\n    sys.exit(3)\n")
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 3, (r.returncode, r.stderr[-2000:])  # WriteFailed (pmmd-prepare: exit 1), not -11
        assert len(r.stderr.strip().splitlines()) == 1 and "disk full writing" in r.stderr
        assert not list((mnt / "out").glob(".*tmp"))
        subprocess.run(["mount", "-o", "remount,size=16m", str(mnt)], check=True)
        manifest = run_conversion(UNITS, H.process_unit, mnt / "out", H.SPEC, progress=False)
        assert manifest["shards"] == read_manifest(reference)["shards"]
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
