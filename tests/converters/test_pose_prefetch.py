"""Bodies posed ahead in batches (conversion fixed costs): ``PosePrefetch`` hands out exactly what posing
each body alone gives, and ``pmmd-prepare 3dpw`` poses only in such batches yet writes the same shards."""

from __future__ import annotations

import argparse
import traceback

import numpy as np
import pytest

from pmmd.body import standin_dir
from pmmd.converters import posing
from pmmd.converters.pw3d.arguments import add_arguments
from pmmd.converters.pw3d import command as pw3d
from pmmd.converters.pw3d.sample import write_sample
from pmmd.shards import read_manifest


def _bodies(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    betas = np.zeros((n, 11))
    betas[:, :10] = rng.normal(0, 1, (n, 10))
    return (betas, rng.normal(0, 0.3, (n, 3)), rng.normal(0, 0.2, (n, 69)), rng.normal(0, 0.5, (n, 3)) + [0, 0, 5])


def _equal(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in ("vertices", "joints", "pelvis"))


def test_prefetched_rows_are_the_bodies_posed_alone():
    model = posing.cached_body_model(standin_dir(), "female")
    betas, go, bp, tr = _bodies(20)
    go[4] = np.nan  # not posed ahead (build_record rejects it before posing)
    poses = posing.PosePrefetch()
    poses.add(model, betas, go, bp, tr, mirrored=True)
    assert len(poses) == 2 * 19
    stored = [posing.as_stored(a, n) for a, n in zip((betas, go, bp, tr), posing.POSE_PARAMS)]
    for idx in ([3], [0, 5, 7, 19], [6, 5, 100]):  # 100: not prefetched -> posed on the spot
        idx = np.array(idx)
        if 100 in idx:
            extra = _bodies(1, seed=1)
            sel = [np.concatenate([s[idx[:2]], posing.as_stored(e, n)])
                   for s, e, n in zip(stored, extra, posing.POSE_PARAMS)]
        else:
            sel = [s[idx] for s in stored]
        got = poses.pose(model, *sel)
        alone = [posing.pose_bodies(model, *(s[q:q + 1] for s in sel)) for q in range(len(idx))]
        assert _equal(got, {k: np.concatenate([a[k] for a in alone]) for k in got})
    assert len(poses) == 2 * 19 - 6  # rows are handed out once
    # the mirrored bodies flipped_boxes poses for written persons are there too
    persons = {n: s[[8, 9]] for s, n in zip(stored, posing.POSE_PARAMS)}
    persons["pelvis"] = posing.as_stored(posing.pose_bodies(model, *(s[[8, 9]] for s in stored))["pelvis"], "pelvis")
    mgo, mbp, mtr, _ = posing.mirrored_bodies(persons)
    before = len(poses)
    assert _equal(poses.pose(model, persons["betas"], mgo, mbp, mtr),
                  posing.pose_bodies(model, persons["betas"], mgo, mbp, mtr))
    assert len(poses) == before - 2
    poses.clear()
    assert len(poses) == 0


@pytest.fixture(scope="module")
def bad_sample(tmp_path_factory):
    return write_sample(tmp_path_factory.mktemp("pw3d_prefetch") / "data", bad_inputs=True)


def _convert(root, out, *argv: str) -> dict:
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    args = ap.parse_args(["--root", str(root), "--out", str(out), "--split", "train", "--no-progress",
                          "--smpl-dir", str(standin_dir()), *argv])
    assert pw3d.run(args) == 0
    return read_manifest(out)


def test_3dpw_poses_in_batches_and_writes_the_same_shards(bad_sample, tmp_path, monkeypatch):
    calls: list[tuple[str, int]] = []
    pose_bodies = posing.pose_bodies

    def counted(model, betas, *a, **k):
        calls.append((traceback.extract_stack()[-2].name, len(betas)))
        return pose_bodies(model, betas, *a, **k)

    monkeypatch.setattr(posing, "pose_bodies", counted)
    fast = _convert(bad_sample, tmp_path / "fast", "--frames-per-unit", "4")
    assert calls and {name for name, _ in calls} == {"add"}, calls  # no body posed outside the batches
    n_fast = len(calls)
    calls.clear()
    monkeypatch.setattr(pw3d, "_prefetch", lambda *a, **k: None)  # every body posed on the spot, as before
    slow = _convert(bad_sample, tmp_path / "slow", "--frames-per-unit", "4")
    assert len(calls) > 2 * n_fast
    assert [s["sha256"] for s in fast["shards"]] == [s["sha256"] for s in slow["shards"]]
    assert fast["totals"] == slow["totals"] and fast["totals"]["rejects_by_reason"]["nan_params"] == 1
