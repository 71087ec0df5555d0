"""Generated AGORA-format sets (``pmmd-prepare agora --sample --images N --seed S``): the same N and S give the
same bytes, the scenes vary as AGORA's do, the options are checked."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pmmd.cli.prepare import main
from pmmd.converters.agora import reader as F
from pmmd.converters.agora.scenes import FEATURES, write_scenes
from pmmd.shards import ShardDataset, read_ledger, read_manifest

DATA = "agora_sample_data"


def _generate(out: Path, images: int, seed: int, *, subprocess_run: bool = False) -> Path:
    argv = ["agora", "--sample", "--images", str(images), "--seed", str(seed), "--out", str(out), "--no-progress"]
    if subprocess_run:  # a fresh interpreter: nothing in the bytes may depend on this process's memory
        subprocess.run([sys.executable, "-m", "pmmd.cli.prepare", *argv], check=True, capture_output=True,
                       timeout=600)
    else:
        assert main(argv) == 0
    return out


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _rows(root: Path) -> pd.DataFrame:
    return pd.concat([pd.read_pickle(p) for p in sorted((root / "camera_dataframe_smpl").glob("*.pkl"))])


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    """24 generated images (seed 3), converted."""
    return _generate(tmp_path_factory.mktemp("agora_scenes") / "out", 24, 3)


@pytest.mark.slow
def test_same_images_and_seed_give_the_same_bytes_another_seed_other_scenes(tmp_path):
    a = _generate(tmp_path / "a", 6, 5)
    b = _generate(tmp_path / "b", 6, 5, subprocess_run=True)
    data_a, data_b = _files(a / DATA), _files(b / DATA)
    assert len(data_a) > 30 and any(n.startswith("smpl_gt/") for n in data_a)
    assert [n for n in data_a if data_b.get(n) != data_a[n]] == [] and set(data_a) == set(data_b)
    shards = [p.name for p in sorted(a.glob("shard-*.h5*"))] + ["rejects.jsonl"]
    assert len(shards) >= 3 and [n for n in shards if (a / n).read_bytes() != (b / n).read_bytes()] == []
    manifest_a, manifest_b = read_manifest(a), read_manifest(b)
    assert manifest_a == manifest_b and manifest_a["options"]["generated_sample"]["seed"] == 5
    other = _files(write_scenes(tmp_path / "c", 6, 6))
    differ = [n for n in data_a if n.endswith((".pkl", ".png")) and other.get(n) != data_a[n]]
    assert any(n.endswith(".png") for n in differ) and any(n.startswith("camera_dataframe") for n in differ)


def test_every_feature_in_any_six_images_and_n_and_s_are_recorded(tmp_path):
    root = write_scenes(tmp_path / "data", 6, 11)
    # gt_path_smpl: smpl_gt/trainset_pmmd_<group>_bfh/pmmd_<image>_<person>_<role>_0_0.obj
    roles = {"_".join(Path(g).stem.split("_")[3:-2]) for paths in _rows(root)["gt_path_smpl"] for g in paths}
    assert {"near", "far", "truncated", "hidden_kid", "crowd", "kid"} <= roles and len(FEATURES) == 6
    assert "6 images of scenes drawn from seed 11" in (root / "README.txt").read_text()


def test_a_smaller_set_leaves_nothing_of_a_larger_one(tmp_path):
    write_scenes(tmp_path / "data", 3, 1)
    again = set(_files(write_scenes(tmp_path / "data", 2, 1)))
    assert again == set(_files(write_scenes(tmp_path / "fresh", 2, 1)))


def test_generated_scenes_vary_like_agora(generated):
    ds = ShardDataset(generated)
    recs = [ds[i] for i in range(len(ds))]
    manifest = read_manifest(generated)
    assert len(recs) == 24 and manifest["options"]["generated_sample"] == dict(
        images=24, seed=3, writer="pmmd.converters.agora.scenes.write_scenes")
    z = np.concatenate([r["transl"][:, 2] for r in recs])
    pelvis = np.concatenate([r["pelvis"][:, 2] for r in recs])
    assert z.min() < 2.5 and z.max() > 20 and pelvis.min() >= 1.7 and pelvis.max() <= 27.1
    kids = np.concatenate([r["is_kid"] for r in recs])
    assert 0.05 < kids.mean() < 0.6
    trunc = np.concatenate([r["truncation"] for r in recs])
    occl = np.concatenate([r["occlusion"] for r in recs])
    assert (trunc > 0.2).sum() >= 5 and (trunc == 0).mean() > 0.5 and (occl > 0.3).sum() >= 5
    focal_mm = {round(float(r["K"][0, 0]) / 1280 * 36) for r in recs}
    assert focal_mm == {18, 28, 50}
    kinds = {F.camera_for_image(Path(r["source"]).name, 0, 0, 0, 0).kind for r in recs}
    assert len(kinds) >= 6
    counts = [len(r["person_id"]) for r in recs]
    assert len(set(counts)) >= 5 and min(counts) <= 4 and max(counts) >= 10
    reasons = {e["reason"] for e in read_ledger(generated / "rejects.jsonl")}
    assert {"invalid", "outside_image"} <= reasons  # a hidden kid; a person wholly across the border
    assert manifest["selfcheck"]["reproj_error_px"]["max"] < 0.01


@pytest.mark.parametrize("argv, message", [
    (["--images", "3"], "--images and --seed generate a sample: give them with --sample"),
    (["--sample", "--seed", "2"], "--seed needs --images N"),
])
def test_sample_option_mistakes_are_one_line(argv, message, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["agora", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_help_names_the_sample_options(capsys):
    with pytest.raises(SystemExit):
        main(["agora", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--images N" in text and "--seed S" in text and "--sample-images" not in text
