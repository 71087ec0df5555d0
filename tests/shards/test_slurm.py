"""Scale-out on Slurm: ``--part auto`` from the array variables, and the documented sbatch scripts run as Slurm
would run them (array tasks, then the dependent merge job)."""

from __future__ import annotations

import json
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from pmmd.shards import parse_part, read_manifest, run_conversion
from pmmd.shards.slurm import VARIABLES, slurm_array_part

from tests.helpers import shards as H

ROOT = Path(__file__).resolve().parents[2]
ARRAY_SCRIPT = ROOT / "docs" / "slurm" / "prepare_array.sbatch"
MERGE_SCRIPT = ROOT / "docs" / "slurm" / "prepare_merge.sbatch"


def array_env(indices: list[int], task: int, *, step: int | None = None, maximum: int | None = None,
              with_step: bool = True) -> dict[str, str]:
    """The SLURM_ARRAY_* variables Slurm sets in task ``task`` of an array with these indices."""
    env = dict(SLURM_ARRAY_TASK_ID=str(task), SLURM_ARRAY_TASK_COUNT=str(len(indices)),
               SLURM_ARRAY_TASK_MIN=str(min(indices)), SLURM_ARRAY_TASK_MAX=str(max(indices) if maximum is None
                                                                                  else maximum))
    if with_step:
        env["SLURM_ARRAY_TASK_STEP"] = str(step if step is not None else
                                           (indices[1] - indices[0] if len(indices) > 1 else 1))
    return env


@pytest.mark.parametrize("indices, kw", [
    (list(range(0, 8)), {}),                      # --array=0-7
    (list(range(1, 9)), {}),                      # --array=1-8%2: the throttle changes no variable
    (list(range(0, 16, 4)), {}),                  # --array=0-15:4 -> 0, 4, 8, 12
    (list(range(0, 16, 4)), {"maximum": 15}),     # ... should MAX name the range's end
    (list(range(3, 10, 3)), {}),                  # --array=3-9:3
    ([5], {}),                                    # --array=5
    (list(range(2, 7)), {"with_step": False}),    # a Slurm without SLURM_ARRAY_TASK_STEP
    (list(range(1, 8, 2)), {"with_step": False}),
])
def test_every_task_of_a_range_array_gets_its_own_part(indices, kw):
    parts = [slurm_array_part(array_env(indices, t, **kw)) for t in indices]
    n = len(indices)
    assert parts == [(i, n) for i in range(n)]  # a bijection onto 0..N-1, in index order


@pytest.mark.parametrize("env, message", [
    ({}, r"SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN not set \(not a Slurm array task\)"),
    ({"SLURM_ARRAY_TASK_ID": "3"}, r"SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN not set"),
    (array_env([1, 4, 9], 4, step=1), r"the array's 3 tasks are not the range 1-9:1 .*--array=1,4,9"),  # a list
    (array_env([1, 4, 9], 4, with_step=False), r"task 4 is not one of the array's indices 1-9:4"),
    (array_env([0, 3, 6], 2), r"task 2 is not one of the array's indices 0-6:3"),
    (array_env([0, 3, 6], 9), r"task 9 is not one of the array's indices 0-6:3"),
    ({**array_env([0, 1], 0), "SLURM_ARRAY_TASK_COUNT": "two"}, r"SLURM_ARRAY_TASK_COUNT='two' is not an integer"),
    ({**array_env([0, 1], 0), "SLURM_ARRAY_TASK_STEP": "0"}, r"not the range"),
])
def test_part_auto_outside_an_array_or_for_an_irregular_one_is_one_line(env, message):
    with pytest.raises(ValueError, match=message) as e:
        slurm_array_part(env)
    assert "\n" not in str(e.value) and str(e.value).startswith("--part auto: ")


def _clear_slurm(monkeypatch):
    for k in VARIABLES:
        monkeypatch.delenv(k, raising=False)


def test_part_auto_array_tasks_convert_the_whole_folder(tmp_path, monkeypatch, capsys):
    """Tasks 1, 3, 5 of --array=1-5:2 (run one after another, like nodes) convert every unit once; the last one
    merges; the result is the uninterrupted run's."""
    ref = tmp_path / "ref"
    want = run_conversion(H.make_units(), H.process_unit, ref, H.SPEC, progress=False)
    out = tmp_path / "out"
    _clear_slurm(monkeypatch)
    results = []
    for task in (3, 1, 5):
        for k, v in array_env([1, 3, 5], task).items():
            monkeypatch.setenv(k, v)
        assert parse_part("auto") == ((task - 1) // 2, 3)
        results.append(run_conversion(H.make_units(), H.process_unit, out, H.SPEC, part="auto", progress=False))
        i = (task - 1) // 2
        assert all((out / f"shard-{k:05d}.h5").exists() for k in range(i, 6, 3))
    assert results[:2] == [None, None] and results[2]["shards"] == want["shards"]
    assert read_manifest(out) == read_manifest(ref)


def test_an_array_with_more_tasks_than_units_says_so_for_the_idle_ones(tmp_path, capsys):
    assert run_conversion(H.make_units(), H.process_unit, tmp_path, H.SPEC, part=(7, 8), progress=False) is None
    assert "part 7/8 has no units (the conversion has 6: more parts than units)" in capsys.readouterr().out
    assert not list(tmp_path.glob("shard-*.h5"))


def test_pmmd_prepare_part_auto_outside_slurm_is_one_line(tmp_path, monkeypatch, capsys):
    from pmmd.cli.prepare import main

    _clear_slurm(monkeypatch)
    with pytest.raises(SystemExit) as e:
        main(["3dpw", "--sample", "--out", str(tmp_path / "o"), "--part", "auto"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and "\n" not in err and "not a Slurm array task" in err
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------------------------- sbatch scripts
def _sbatch_options(script: Path) -> dict[str, str]:
    return dict(re.findall(r"^#SBATCH --([\w-]+)(?:=(\S+))?$", script.read_text(), re.M))


def test_the_sbatch_scripts_are_valid_bash_and_pass_the_right_options():
    for script in (ARRAY_SCRIPT, MERGE_SCRIPT):
        r = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        lines = script.read_text().splitlines()
        first_command = next(i for i, l in enumerate(lines) if l.strip() and not l.startswith("#"))
        assert all(not l.startswith("#SBATCH") for l in lines[first_command:]), "sbatch ignores #SBATCH after a command"
    opts = _sbatch_options(ARRAY_SCRIPT)
    assert {"job-name", "ntasks", "cpus-per-task", "requeue", "output"} <= set(opts) and "%A_%a" in opts["output"]
    text = ARRAY_SCRIPT.read_text()
    run_line = next(l for l in text.splitlines() if l.startswith("srun "))
    assert '"$@" --part auto ${workers[@]+"${workers[@]}"} --no-progress' in run_line
    assert "sbatch --parsable --array=" in text and "--dependency=afterok:$jid" in text
    assert '-m pmmd.shards merge "$1" --no-progress' in MERGE_SCRIPT.read_text()
    readme = (ROOT / "README.md").read_text()
    assert "sbatch --parsable --array=0-15%8 docs/slurm/prepare_array.sbatch" in readme
    assert "sbatch --dependency=afterok:$jid docs/slurm/prepare_merge.sbatch" in readme


@pytest.mark.slow
def test_the_sbatch_scripts_convert_across_array_tasks_and_merge(pw3d_sample, tmp_path):
    """prepare_array.sbatch run as tasks 0 and 1 of --array=0-1 (srun a pass-through), then prepare_merge.sbatch:
    the shards and manifest entries of a one-process conversion."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    srun = bin_dir / "srun"
    srun.write_text('#!/bin/bash\n[ "$1" = --ntasks=1 ] && shift\nexec "$@"\n')
    srun.chmod(srun.stat().st_mode | stat.S_IXUSR)
    out = tmp_path / "shared" / "pw3d"
    base = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    base.update(PATH=f"{bin_dir}{os.pathsep}{base['PATH']}", PMMD_PREPARE=f"{sys.executable} -m pmmd.cli.prepare",
                PMMD_PYTHON=sys.executable, SLURM_CPUS_PER_TASK="1")
    args = ["3dpw", "--sample", "--out", str(out)]
    for task in (1, 0):
        env = {**base, **array_env([0, 1], task), "SLURM_JOB_ID": f"10{task}"}
        own = ["--workers", "1"] if task == 0 else []  # the script then adds none
        r = subprocess.run(["bash", str(ARRAY_SCRIPT), *args, *own], env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        if task == 1:
            assert sorted(p.name for p in out.glob("shard-*.h5")) == ["shard-00001.h5"]  # part 1/2 only
    r = subprocess.run(["bash", str(MERGE_SCRIPT), str(out)], env=base, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout)["images_written"] == read_manifest(pw3d_sample)["totals"]["images_written"]
    got, want = read_manifest(out), read_manifest(pw3d_sample)
    assert got["shards"] == want["shards"] and got["totals"] == want["totals"]
    r = subprocess.run(["bash", str(ARRAY_SCRIPT), *args, "--part", "0/2"], env=base, capture_output=True, text=True)
    assert r.returncode == 2 and "do not pass --part" in r.stderr
