"""pmmd-train's run folder under faults: a second run into it, a stale lock, resume over damaged, hostile or
foreign checkpoints, and a disk that fills up while the run writes checkpoints and its log.

The model is tests.helpers.train.TinyRegressor, as in tests/train/test_train.py.
"""

import builtins
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from pmmd.cli.train import main
from pmmd.locks import machine
from pmmd.train.config import config_sha256, load_recipe

from tests.helpers import train as H

pytestmark = pytest.mark.usefixtures("one_thread")

LOCK = ".pmmd-lock.train"


def write_recipe(path: Path, **over) -> Path:
    path.write_text(yaml.safe_dump(H.recipe(**over)))
    return path


def data_args(agora, pw3d):
    return ["--data", f"agora={agora}", "--data", f"3dpw={pw3d}"]


def events(run: Path) -> list[dict]:
    """The events of a run's log.jsonl (a line cut short by a full disk passed over)."""
    out = []
    for line in (run / "log.jsonl").read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if "event" in rec:
            out.append(rec)
    return out


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# ---- one run at a time ---------------------------------------------------------------------------------------

def _files(run: Path) -> dict[Path, bytes]:
    return {p.relative_to(run): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_second_run_into_a_folder_another_run_holds_is_refused(tmp_path, capsys, monkeypatch, agora_sample,
                                                                 pw3d_sample):
    """While a run trains (between its steps 2 and 3, before its first checkpoint), the same command again is one
    line, exit 2, and touches none of the run's files; the run ends alone. A lock left by a dead process of this
    host is taken over by --resume with a message."""
    from pmmd.train.loop import Trainer

    recipe = write_recipe(tmp_path / "r.yaml", max_steps=4, checkpoint={"every_steps": 0})
    run = tmp_path / "run"
    args = [str(recipe), *data_args(agora_sample, pw3d_sample), "--out", str(run), "--no-progress"]
    real, second = Trainer.train_step, {}

    def train_step(self, batches):
        if self.global_step == 2 and not second:
            second["rc"] = None
            assert not (run / "checkpoints").exists()  # so nothing refuses the second run but the lock
            before = _files(run)
            second["rc"] = main(args)
            second["err"], second["untouched"] = capsys.readouterr().err, _files(run) == before
        return real(self, batches)

    monkeypatch.setattr(Trainer, "train_step", train_step)
    assert main(args) == 0
    line = one_line(second["err"])
    assert second["rc"] == 2 and f"{run} is in use by another pmmd-train (pid {os.getpid()} on " in line, line
    assert f"lock file {LOCK}); wait for it to finish, or delete {run / LOCK} if that run is dead" in line
    assert second["untouched"] and [e["event"] for e in events(run)] == ["start", "checkpoint", "finished"]
    assert not (run / LOCK).exists()

    monkeypatch.undo()
    pid = _dead_pid()
    (run / LOCK).write_text(json.dumps(dict(machine(), pid=pid, start="1", slurm=None, since="2026-01-01 00:00:00")))
    capsys.readouterr()
    assert main([str(recipe), "--resume", "--out", str(run), "--no-progress"]) == 0  # finished: nothing to do
    err = capsys.readouterr().err
    assert f"pmmd-train: {run}: taking over the stale lock {LOCK} (pid {pid}, no longer running)" in err, err
    assert not (run / LOCK).exists()


@pytest.mark.parametrize("owner", ["the same Slurm job before its requeue, on another node",
                                   "the same Slurm job before its requeue, in another container here",
                                   "another Slurm job on another node", "another node, no Slurm"])
def test_a_lock_is_taken_over_only_from_an_owner_proven_gone(tmp_path, capsys, monkeypatch, agora_sample,
                                                             pw3d_sample, owner):
    monkeypatch.setenv("SLURM_JOB_ID", "4242")
    monkeypatch.setenv("SLURM_CLUSTER_NAME", "c1")
    monkeypatch.setenv("SLURM_RESTART_COUNT", "1")
    here = machine()
    node = dict(host="node-3", boot="b", pid_ns="1") if "here" not in owner else dict(here, pid_ns="999")
    slurm = None if "no Slurm" in owner else dict(job="4242" if "same" in owner else "4243", cluster="c1", restart=0)
    run = tmp_path / "run"
    run.mkdir()
    lock = run / LOCK
    lock.write_text(json.dumps(dict(**node, pid=7, start="1", slurm=slurm, since="2026-01-01 00:00:00")))
    before = lock.read_bytes()
    recipe = write_recipe(tmp_path / "r.yaml", max_steps=1)
    rc = main([str(recipe), *data_args(agora_sample, pw3d_sample), "--out", str(run), "--no-progress"])
    err = capsys.readouterr().err
    if "same" in owner:
        assert rc == 0, err
        assert f"taking over the stale lock {LOCK} (Slurm job 4242 on {node['host']} before its requeue (restart 0))" \
            in err
        assert not lock.exists()
    else:
        line = one_line(err)
        assert rc == 2 and "in use by another pmmd-train (pid 7 on node-3 since 2026-01-01 00:00:00" in line, line
        assert lock.read_bytes() == before and not (run / "config.yaml").exists()


# ---- resume ------------------------------------------------------------------------------------------------

def test_resume_skips_broken_hostile_foreign_and_stale_checkpoints_and_stays_exact(tmp_path, capsys, agora_sample,
                                                                                   pw3d_sample):
    """The newest checkpoints of a run: a byte changed since it was written, another run's, a pickle that would run
    code, another config's, a file whose name says another step than it holds, a truncated one. --resume names each
    with its reason, resumes from the newest good one (step 2), and ends where an uninterrupted run ends, bit for
    bit; the skipped files stay as they were until the run writes that step itself."""
    from pmmd.model.checkpoint import with_sha256

    recipe = write_recipe(tmp_path / "r.yaml", max_steps=6, checkpoint={"every_steps": 2, "keep_last": 3})
    data = data_args(agora_sample, pw3d_sample)
    full, run = tmp_path / "full", tmp_path / "run"
    assert main([str(recipe), *data, "--out", str(full), "--no-progress"]) == 0
    assert main([str(recipe), *data, "--out", str(run), "--no-progress", "max_steps=4"]) == 0
    ck = run / "checkpoints"
    good = (ck / "step-00000002.pt").read_bytes()
    own = torch.load(ck / "step-00000002.pt", weights_only=True)
    assert own["run_id"] == json.loads((run / "run.json").read_text())["run_id"] != \
        torch.load(full / "checkpoints" / "final.pt", weights_only=True)["run_id"]
    assert own["config_sha256"] == config_sha256(load_recipe(run / "config.yaml"))

    class Hostile:
        def __reduce__(self):
            return os.mkdir, (str(tmp_path / "ran"),)

    changed = torch.load(ck / "step-00000004.pt", weights_only=True)
    next(iter(changed["model"].values())).view(-1)[0] += 1.0  # one weight, its sha256 kept
    (ck / "step-00000004.pt").unlink()  # final.pt is a hard link of it: write a new file, keep final.pt
    torch.save(changed, ck / "step-00000004.pt")
    shutil.copyfile(full / "checkpoints" / "step-00000006.pt", ck / "step-00000006.pt")  # another run's
    torch.save({**own, "model": Hostile()}, ck / "step-00000008.pt")
    torch.save(with_sha256({**own, "step": 10, "config_sha256": config_sha256(load_recipe(H.recipe(seed=4)))}),
               ck / "step-00000010.pt")
    (ck / "step-00000012.pt").write_bytes(good)  # holds step 2
    (ck / "step-00000014.pt").write_bytes(good[:5000])
    kept = {n: (ck / n).read_bytes() for n in ("step-00000008.pt", "step-00000010.pt", "step-00000012.pt",
                                                "step-00000014.pt")}
    capsys.readouterr()

    assert main([str(recipe), "--resume", "--out", str(run), "--no-progress", "max_steps=6"]) == 0
    err = capsys.readouterr().err
    for name, why in [("step-00000014.pt", "cannot read checkpoint ("),
                      ("step-00000012.pt", "stale: it holds step 2, its name says step 12"),
                      ("step-00000010.pt", "made with another config (config sha256 "),
                      ("step-00000008.pt", "refused: its pickle names posix.mkdir"),
                      ("step-00000006.pt", "another run's (run id "),
                      ("step-00000004.pt", "its content does not match the 'sha256' written with it")]:
        assert f"pmmd-train: --resume: skipped {ck / name}: {why}" in err, (name, err)
    assert not (tmp_path / "ran").exists()
    resume = next(e for e in events(run) if e["event"] == "resume")
    assert resume["step"] == 2 and len(resume["skipped"]) == 6
    want, got = H.losses_by_step(full), H.losses_by_step(run)
    assert sorted(want) == list(range(1, 7)) and got == want  # bitwise
    a = torch.load(full / "checkpoints" / "final.pt", weights_only=True)["model"]
    b = torch.load(ck / "final.pt", weights_only=True)
    assert b["step"] == 6 and all(torch.equal(a[k], b["model"][k]) for k in a)
    assert {n: (ck / n).read_bytes() for n in kept} == kept  # skipped, not deleted nor counted by the rotation
    assert {p.name for p in ck.glob("step-0000000[246].pt")} == {"step-00000002.pt", "step-00000004.pt",
                                                                  "step-00000006.pt"}

    for name in ("step-00000002.pt", "step-00000004.pt", "step-00000006.pt"):  # the uninterrupted run: none usable
        data = (full / "checkpoints" / name).read_bytes()
        (full / "checkpoints" / name).unlink()
        (full / "checkpoints" / name).write_bytes(data[:5000])
    assert main([str(recipe), "--resume", "--out", str(full), "--no-progress", "max_steps=8"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"pmmd-train: error: --resume: no step checkpoint in {full / 'checkpoints'} is this "
                           f"run's and loads (step-00000006.pt: cannot read checkpoint (") and "move them away" in line


# ---- a full disk -------------------------------------------------------------------------------------------

class FullDisk:
    """The files pmmd's writers open (``open`` of pmmd.io and pmmd.train.logging, monkeypatched): once
    ``fills(path, data)`` is true for a write, that write stores half its data and raises ENOSPC, and so does
    every later one -- write(2) on a file system that has filled up."""

    def __init__(self, fills) -> None:
        self.fills, self.full = fills, False

    def open(self, file, mode="r", *a, **kw):
        f = builtins.open(file, mode, *a, **kw)
        return f if mode in ("r", "rb") else _OnDisk(f, Path(file), self)


class _OnDisk:
    def __init__(self, f, path: Path, disk: FullDisk) -> None:
        self._f, self._path, self._disk = f, path, disk

    def write(self, data):
        if self._disk.full or self._disk.fills(self._path, data):
            self._disk.full = True
            self._f.write(data[: len(data) // 2])
            self._f.flush()
            raise OSError(errno.ENOSPC, "No space left on device")
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self._f.__exit__(*exc)


@pytest.mark.parametrize("fills", ["checkpoint", "log"])
def test_a_full_disk_stops_with_one_line_and_keeps_the_last_good_checkpoint(tmp_path, capsys, monkeypatch,
                                                                            agora_sample, pw3d_sample, fills):
    """The disk fills while the step-4 checkpoint is written, or the log line of step 3: exit 1, one line naming
    the file and the last good checkpoint (step 2, intact); --resume continues once there is space."""
    import pmmd.io
    import pmmd.train.logging

    if fills == "checkpoint":
        disk = FullDisk(lambda path, data: path.name.startswith(".step-00000004.pt."))
        where = "checkpoints/step-00000004.pt"
    else:
        disk = FullDisk(lambda path, data: path.name == "log.jsonl" and '"step": 3,' in data)
        where = "log.jsonl"
    monkeypatch.setattr(pmmd.io, "open", disk.open, raising=False)
    monkeypatch.setattr(pmmd.train.logging, "open", disk.open, raising=False)
    recipe = write_recipe(tmp_path / "r.yaml", max_steps=6, checkpoint={"every_steps": 2})
    run = tmp_path / "run"
    rc = main([str(recipe), *data_args(agora_sample, pw3d_sample), "--out", str(run), "--no-progress"])
    line = one_line(capsys.readouterr().err)
    ck = run / "checkpoints"
    assert rc == 1 and line == (f"pmmd-train: error: disk full writing {run / where} (No space left on device); "
                                f"last good checkpoint: {ck / 'step-00000002.pt'}; free space and continue with "
                                f"--resume"), line
    assert sorted(p.name for p in ck.iterdir()) == ["step-00000002.pt"]  # no temporary file left behind
    assert torch.load(ck / "step-00000002.pt", weights_only=True)["step"] == 2
    assert not (run / LOCK).exists()

    monkeypatch.undo()  # space again
    assert main([str(recipe), "--resume", "--out", str(run), "--no-progress"]) == 0
    assert "finished after 6 steps" in capsys.readouterr().out
    assert next(e for e in events(run) if e["event"] == "resume")["step"] == 2
    assert sorted(H.losses_by_step(run)) == list(range(1, 7))


def test_a_full_disk_before_the_first_step_is_one_line(tmp_path, capsys, monkeypatch, agora_sample, pw3d_sample):
    import pmmd.io

    monkeypatch.setattr(pmmd.io, "open", FullDisk(lambda path, data: path.name.startswith(".run.json.")).open,
                        raising=False)
    run = tmp_path / "run"
    rc = main([str(write_recipe(tmp_path / "r.yaml")), *data_args(agora_sample, pw3d_sample), "--out", str(run)])
    line = one_line(capsys.readouterr().err)
    assert rc == 1 and line == (f"pmmd-train: error: disk full writing {run / 'run.json'} (No space left on device); "
                                f"nothing was trained"), line
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml"]  # no lock, no temporary file left
