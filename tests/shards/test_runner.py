"""Conversion runner: resume after SIGKILL, worker / part invariance, failures, merge, ledger reconciliation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pmmd.shards import ShardDataset, ShardSpec, merge, read_ledger, run_conversion
from pmmd.shards import runner as R

from tests.helpers import shards as H

ROOT = Path(__file__).resolve().parents[2]  # the repository: tests.helpers imports from here


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    manifest = run_conversion(H.make_units(), H.process_unit, out, H.SPEC, progress=False)
    return out, manifest


def test_workers_and_parts_give_the_same_content(reference, tmp_path):
    ref, ref_manifest = reference
    two = tmp_path / "workers2"
    m2 = run_conversion(H.make_units(), H.process_unit, two, H.SPEC, workers=2, progress=False)
    parts = tmp_path / "parts"
    assert run_conversion(H.make_units(), H.process_unit, parts, H.SPEC, part=(1, 3), progress=False) is None
    assert run_conversion(H.make_units(), H.process_unit, parts, H.SPEC, part="0/3", progress=False) is None
    assert sorted(p.name for p in parts.glob("shard-*.h5")) == [f"shard-{i:05d}.h5" for i in (0, 1, 3, 4)]
    m3 = run_conversion(H.make_units(), H.process_unit, parts, H.SPEC, part="2/3", progress=False)
    assert m2 == ref_manifest and m3 == ref_manifest  # includes every shard's sha256: files are byte-identical
    H.assert_same_content(H.content(two), H.content(ref))
    H.assert_same_content(H.content(parts), H.content(ref))
    assert (parts / "rejects.jsonl").read_text() == (ref / "rejects.jsonl").read_text()


def test_ledger_and_manifest_reconcile(reference):
    out, manifest = reference
    units = H.make_units()
    t = manifest["totals"]
    expect = H.expected_totals(units)
    assert {k: t[k] for k in expect} == expect
    assert t["images_seen"] == t["images_written"] + t["images_rejected"]
    assert t["persons_seen"] == t["persons_written"] + t["persons_rejected"] + t["persons_in_rejected_images"]
    rows = read_ledger(out / "rejects.jsonl")
    assert len(rows) == t["images_rejected"] + t["persons_rejected"]
    base = {"unit", "source", "person_id", "reason", "message", "num_persons"}
    assert all(set(r) == (base if r["person_id"] is None else base | {"mark", "box"}) for r in rows)
    # every source image is written or rejected, exactly once
    written = [ShardDataset(out)[i]["source"] for i in range(len(ShardDataset(out)))]
    rejected = [r["source"] for r in rows if r["person_id"] is None]
    every = [item.source if hasattr(item, "reason") else item["source"]
             for u in units for item in H.unit_items(u) if not (hasattr(item, "reason") and item.person_id is not None)]
    assert sorted(written + rejected) == sorted(every)
    assert manifest["totals"]["rejects_by_reason"] == {"behind_camera": 4, "missing_image": 6, "reprojection": 4}
    assert len(manifest["shards"]) == 6 and sum(s["images"] for s in manifest["shards"]) == t["images_written"]
    assert manifest["body_model"]["standin"] is True and manifest["options"]["jpeg_quality"] == 90
    for key in ("reproj_error_px", "joints3d_error_m"):
        rs = manifest["selfcheck"][key]
        assert rs["count"] > 0 and rs["max"] >= rs["p90"] >= rs["median"], key
    assert json.loads((out / "manifest.json").read_text()) == manifest


def test_workers_are_single_threaded_by_default_and_restore_the_process(tmp_path):
    import cv2
    import torch

    from pmmd.threads import default_threads

    before = (default_threads(), torch.get_num_threads(), cv2.getNumThreads())
    for name, workers, threads, want in (("w2", 2, None, 1), ("w2t2", 2, 2, 2), ("w1", 1, None, 1),
                                         ("w1t2", 1, 2, 2)):
        kw = {} if threads is None else {"threads": threads}
        run_conversion(["a", "b"], H.threads_process_unit, tmp_path / name, H.SPEC, workers=workers, progress=False,
                       **kw)
        sources = {ShardDataset(tmp_path / name)[i]["source"].split("/")[1] for i in range(2)}
        assert sources == {f"torch{want}-pmmd{want}-cv{want}.jpg"}, name
        assert (default_threads(), torch.get_num_threads(), cv2.getNumThreads()) == before, name
    times = R.RUN_TIMES  # the last run's unit timings, as benchmarks read them
    assert times["pool_created"] is None and sorted(u[0] for u in times["units"]) == [0, 1]
    assert all(t0 <= t1 for _, _, t0, t1 in times["units"])


def test_selfcheck_description_travels_in_the_spec_to_a_manual_merge(tmp_path):
    from dataclasses import replace

    spec = replace(H.SPEC, selfcheck={"joints3d_error_m": {"what": "mean over 4 joints, m"}, "note": 1})
    run_conversion(H.make_units(2), H.process_unit, tmp_path, spec, progress=False)
    first = json.loads((tmp_path / "manifest.json").read_text())
    (tmp_path / "manifest.json").unlink()
    sc = merge(tmp_path, progress=False)["selfcheck"]
    assert sc == first["selfcheck"] and sc["note"] == 1 and sc["joints3d_error_m"]["what"] == "mean over 4 joints, m"
    assert sc["joints3d_error_m"]["count"] > 0 and "what" not in sc["reproj_error_px"]
    with pytest.raises(ValueError, match="merge computes"):
        replace(H.SPEC, selfcheck={"reproj_error_px": {"max": 1.0}})


def test_sigkill_mid_shard_then_resume_matches_uninterrupted_run(tmp_path):
    units = H.make_units(4, 4)
    ref = tmp_path / "ref"
    run_conversion(units, H.process_unit, ref, H.SPEC, progress=False)
    out = tmp_path / "out"
    code = (
        "from tests.helpers import shards as H\n"
        "from pmmd.shards import run_conversion\n"
        f"run_conversion(H.make_units(4, 4), H.slow_process_unit, {str(out)!r}, H.SPEC, progress=False)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "PMMD_TEST_DELAY": "0.15"}
    child = subprocess.Popen([sys.executable, "-c", code], env=env, start_new_session=True)
    try:
        H.wait_for(lambda: list(out.glob(".shard-00001.*.h5.tmp")) or child.poll() is not None)
        time.sleep(0.35)  # a couple of records of unit 1 are in the temporary file
        assert child.poll() is None, "the conversion ended before it could be killed"
        os.killpg(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL
    assert [p.name for p in out.glob("shard-*.h5")] == ["shard-00000.h5"]
    assert list(out.glob(".shard-00001.*.h5.tmp")) and not (out / "manifest.json").exists()
    H.assert_same_content(H.content(out, allow_unmerged=True), H.content(ref / "shard-00000.h5"))  # the partial shard is never read
    before = (out / "shard-00000.h5").stat()

    manifest = run_conversion(units, H.process_unit, out, H.SPEC, progress=False)
    after = (out / "shard-00000.h5").stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)  # unit 0 was not redone
    assert not list(out.glob("*.tmp"))
    H.assert_same_content(H.content(out), H.content(ref))
    assert manifest == json.loads((ref / "manifest.json").read_text())


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_unit_stops_the_run_loudly_and_keeps_finished_shards(tmp_path, workers):
    with pytest.raises(RuntimeError, match=r"unit 3 \(unit-03:3\) failed.*boom"):
        run_conversion(H.make_units(), H.failing_process_unit, tmp_path, H.SPEC, workers=workers, progress=False)
    names = {p.name for p in tmp_path.glob("shard-*.h5")}
    assert "shard-00003.h5" not in names and {"shard-00000.h5", "shard-00001.h5", "shard-00002.h5"} <= names
    assert not list(tmp_path.glob(".shard-00003.*")) and not (tmp_path / "manifest.json").exists()
    with pytest.raises(ValueError, match=r"missing units \[3"):
        merge(tmp_path, progress=False)


def test_a_different_conversion_in_the_same_folder_is_refused(reference, tmp_path):
    run_conversion(H.make_units(2), H.process_unit, tmp_path, H.SPEC, progress=False)
    other = ShardSpec(**{**H.SPEC.__dict__, "jpeg_quality": 80})
    with pytest.raises(ValueError, match="different conversion"):
        run_conversion(H.make_units(2), H.process_unit, tmp_path, other, progress=False)
    with pytest.raises(ValueError, match="different conversion"):
        run_conversion(H.make_units(3), H.process_unit, tmp_path, H.SPEC, progress=False)
