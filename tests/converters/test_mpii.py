"""pmmd-prepare mpii on the built-in MPII-format sample: pose-hg-train's h5 layout, MATLAB's 1-based coordinates,
fits matched by the nearest-centre rule, every annotated person accounted for, loaders. References come from the raw
files (h5py / json / np.load)."""

from __future__ import annotations

import argparse
import json

import h5py
import numpy as np
import pytest
import torch

from pmmd.body import standin_body_model, standin_dir
from pmmd.converters.mpii.arguments import add_arguments
from pmmd.converters.mpii import command as mpii
from pmmd.converters.mpii import reader as F
from pmmd.converters.mpii.sample import write_sample
from pmmd.record import PSEUDO_GT
from pmmd.shards import ShardDataset, read_ledger, read_manifest

LIMBS = [0, 1, 2, 3, 4, 5, 10, 11, 12, 13, 14, 15]
SMPL_LIMBS = [8, 5, 2, 1, 4, 7, 21, 19, 17, 16, 18, 20]  # written out independently of the reader


def convert(paths, out, *argv):
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    args = ap.parse_args(["--root", str(paths["root"]), "--split", "train", "--out", str(out), "--no-progress",
                          "--eft", str(paths["eft"]), "--cliff", str(paths["cliff"]), *argv])
    args.smpl_dir = str(standin_dir())
    mpii.prepare.cache_clear()
    assert mpii.run(args) == 0
    return read_manifest(out)


@pytest.fixture(scope="session")
def sample(tmp_path_factory):
    return write_sample(tmp_path_factory.mktemp("mpii") / "data")


@pytest.fixture(scope="session")
def converted(sample, tmp_path_factory):
    out = tmp_path_factory.mktemp("mpii_out")
    convert(sample, out)
    return out


def signed_offset(out) -> np.ndarray:
    """Mean (x, y) of (projected mesh joint - stored joints2d) over the CLIFF persons' annotated limb joints: the
    sample's joints are the meshes' projections (+ noise, rounding), and a CLIFF mesh does not depend on how the
    coordinates are read, so this is 0 when they are read right."""
    model = standin_body_model("neutral")
    ds = ShardDataset(str(out))
    d = []
    for i in range(len(ds)):
        r = ds[i]
        for k in np.flatnonzero(r["pseudo_gt"] == PSEUDO_GT.index("cliff")):
            with torch.no_grad():
                j = model(r["betas"][k:k + 1], r["global_orient"][k:k + 1], r["body_pose"][k:k + 1],
                          r["transl"][k:k + 1])["joints"][0].double().numpy()[SMPL_LIMBS]
            uv = (j @ r["K"].T)[:, :2] / j[:, 2:]
            j2 = r["joints2d"][k][LIMBS]
            lab = j2[:, 2] > 0
            d.append(uv[lab] - j2[lab, :2])
    return np.concatenate(d).mean(0)


def test_sample_is_in_pose_hg_trains_layout(sample):
    with h5py.File(sample["annot"], "r") as f:
        assert set(f) == {"center", "imgname", "index", "normalize", "part", "person", "scale", "torsoangle",
                          "visible"}
        assert f["imgname"].dtype == np.dtype("S13") and f["part"].dtype == np.float64
        assert f["part"].shape[1:] == (16, 2) and f.attrs["name"] == "mpii"
        part = f["part"][()]
        assert np.array_equal(part, np.round(part)) and part.min() >= 0
    assert "annot_id" not in np.load(sample["cliff"]).files
    assert all("annotId" not in e for e in json.loads(sample["eft"].read_text())["data"])


def test_matlab_one_based_coordinates_are_corrected(sample, converted, tmp_path, monkeypatch):
    with h5py.File(sample["annot"], "r") as f:
        part = f["part"][()]
    ds = ShardDataset(str(converted))
    for i in range(len(ds)):
        r = ds[i]
        for k, pid in enumerate(r["person_id"].tolist()):
            lab = (part[pid] != 0).any(1)
            assert np.allclose(r["joints2d"][k][lab, :2], part[pid][lab] - 0.5)  # x - 1 + 0.5
    ok = signed_offset(converted)
    assert np.all(np.abs(ok) < 0.35), ok  # rounding and 0.7 px noise only
    monkeypatch.setattr(F, "MATLAB_TO_PMMD", 0.5)  # reading the coordinates as 0-based pixel indices
    convert(sample, tmp_path / "zero_based")
    wrong = signed_offset(tmp_path / "zero_based")
    assert np.all(np.abs(wrong + 1) < 0.35), wrong  # every joint one pixel off


def test_every_row_is_accounted_for_and_fits_matched_by_centre(sample, converted):
    with h5py.File(sample["annot"], "r") as f:
        n = len(f["imgname"])
    m = read_manifest(converted)
    assert m["totals"]["persons_seen"] == n == 5 and m["totals"]["persons_written"] == 4
    files = {f["source"]: f for f in m["options"]["pseudo_gt"]["files"]}
    assert files["cliff"]["matched_by_centre"] == 2 and files["cliff"]["unmatched"] == {}
    assert files["eft"]["matched"] == 2 and files["eft"]["superseded"] == 1
    ledger = read_ledger(converted / "rejects.jsonl")
    assert [(r["reason"], r["person_id"]) for r in ledger] == [("few_keypoints", 4)]
    kinds = {}
    ds = ShardDataset(str(converted))
    for i in range(len(ds)):
        r = ds[i]
        for k, pid in enumerate(r["person_id"].tolist()):
            kinds[pid] = PSEUDO_GT[r["pseudo_gt"][k]] if r["has_smpl"][k] else "2d"
    assert kinds == {0: "cliff", 1: "eft", 2: "2d", 3: "cliff"}
    assert sum(len(ds[i]["ignore_boxes"]) for i in range(len(ds))) == 1
    assert m["selfcheck"]["reproj_error_px"]["median"] < 1.6


def test_step2_loader_runs_on_mpii_shards(converted):
    from pmmd.data.datasets import Step2Dataset

    ds = Step2Dataset(str(converted), seed=0)
    _, t = ds[0]
    assert t["joints2d_format"] == "mpii16" and t["joints2d_common_valid"].any()
    assert t["ignore_boxes"].shape[1] == 4
