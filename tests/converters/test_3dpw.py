"""pmmd-prepare 3dpw on the built-in 3DPW-format sample (stand-in bodies): format, camera-frame parameters,
self-checks, gender mix-ups, validity protocols, bad inputs. References come from the raw pickles, read here with
plain ``pickle.load(encoding='latin1')``, never from the converter's own reader."""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from pmmd.converters import load_arguments, load_converter
from pmmd.converters.pw3d.arguments import add_arguments
from pmmd.converters.pw3d import command as pw3d
from pmmd.converters.pw3d.reader import Pw3dFormatError
from pmmd.converters.pw3d.sample import BAD_SEQUENCE, SEQUENCES, write_sample
from pmmd.shards import ShardDataset, read_ledger, read_manifest

from tests.helpers.pw3d import convert


def raw(root: Path, split: str, name: str) -> dict:
    with open(root / "sequenceFiles" / split / f"{name}.pkl", "rb") as f:
        return pickle.load(f, encoding="latin1")


def records(out: Path) -> list[dict]:
    ds = ShardDataset(str(out))
    return [ds[i] for i in range(len(ds))]


def frame_of(source: str) -> tuple[str, int]:
    _, name, image = source.split("/")
    return name, int(image[len("image_"):-len(".jpg")])


def expected_valid(root: Path, split: str) -> tuple[int, int]:
    """(official-valid, all) person-frames of a split, from the raw pickles (3dpw-eval's check_valid_inds)."""
    valid = total = 0
    for spec in (s for s in SEQUENCES if s.split == split):
        d = raw(root, split, spec.name)
        for i in range(len(d["genders"])):
            p2d = np.asarray(d["poses2d"][i])
            ok = (np.abs(p2d).mean((1, 2)) != 0) & np.asarray(d["campose_valid"][i]).astype(bool)
            valid += int(ok.sum())
            total += ok.size
    return valid, total


@pytest.fixture(scope="session")
def sample(pw3d_release) -> Path:
    return pw3d_release


@pytest.fixture(scope="session")
def official(pw3d_official) -> Path:
    return pw3d_official


# --------------------------------------------------------------------------------------------- the sample
def test_sample_is_in_the_release_format(sample):
    seq = SEQUENCES[0]
    path = sample / "sequenceFiles" / seq.split / f"{seq.name}.pkl"
    assert path.read_bytes()[:2] == b"\x80\x02"  # protocol 2: Python 2 can read it
    d = raw(sample, seq.split, seq.name)
    n, a = seq.frames, len(seq.genders)
    assert d["sequence"] == seq.name and d["genders"] == ["m", "f"]
    assert np.asarray(d["cam_poses"]).shape == (n, 4, 4) and np.asarray(d["cam_intrinsics"]).shape == (3, 3)
    assert np.asarray(d["img_frame_ids"]).dtype == np.uint16 and list(d["img_frame_ids"][:3]) == [0, 2, 4]
    for key, shape in (("poses", (n, 72)), ("trans", (n, 3)), ("poses2d", (n, 3, 18)), ("jointPositions", (n, 72)),
                       ("campose_valid", (n,)), ("poses_60Hz", (2 * n, 72)), ("trans_60Hz", (2 * n, 3)),
                       ("v_template_clothed", (6890, 3)), ("betas_clothed", (10,))):
        assert len(d[key]) == a and all(np.asarray(v).shape == shape for v in d[key]), key
    assert np.asarray(d["campose_valid"][0]).dtype == np.uint8
    assert [len(b) for b in d["betas"]] == [10, 300] and not np.any(d["betas"][1][10:])
    # image size is the images': one portrait and one landscape sequence
    import cv2

    sizes = {s.name: cv2.imread(str(sample / "imageFiles" / s.name / "image_00000.jpg")).shape[:2] for s in SEQUENCES}
    assert sizes["courtyard_sample_00"] == (960, 540) and sizes["outdoors_sample_01"] == (540, 960)


def test_sample_male_and_female_templates_differ():
    from pmmd.body import standin_body_model

    m, f = (standin_body_model(g, kid=False) for g in ("male", "female"))
    d = (m.smpl.v_template - f.smpl.v_template).norm(dim=-1)
    assert float(d.max()) > 0.02  # so a gender mix-up changes joints by centimetres


def test_registry_and_help():
    assert load_converter("3dpw") is pw3d and load_arguments("3dpw").HELP


# ------------------------------------------------------------------------------------------- conversion
def test_pelvis_is_the_rigidly_moved_world_pelvis(sample, official):
    recs = records(official)
    assert recs
    seen = 0
    for r in recs:
        name, k = frame_of(r["source"])
        d = raw(sample, "train", name)
        T = np.asarray(d["cam_poses"][k])
        for i, pelvis in zip(r["person_id"], r["pelvis"]):
            pelvis_w = np.asarray(d["jointPositions"][i][k][:3])  # joint 0 of the world-frame forward
            assert np.abs(pelvis - (T[:3, :3] @ pelvis_w + T[:3, 3])).max() < 1e-5
            seen += 1
    assert seen == read_manifest(official)["totals"]["persons_written"]


def test_transl_keeps_the_pelvis_offset(sample, official):
    """transl_c = R(J0 + trans) + t - J0, which differs from the naive R trans + t by (R - I) J0."""
    r = records(official)[0]
    name, k = frame_of(r["source"])
    d = raw(sample, "train", name)
    T = np.asarray(d["cam_poses"][k])
    i = int(r["person_id"][0])
    naive = T[:3, :3] @ np.asarray(d["trans"][i][k]) + T[:3, 3]
    assert np.abs(r["transl"][0] - naive).max() > 0.01
    assert r["betas"].shape[1] == 11 and not np.any(r["betas"][:, 10])
    np.testing.assert_allclose(r["betas"][0, :10], np.asarray(d["betas"][i])[:10], atol=1e-6)


def test_selfcheck_residuals_in_manifest(official):
    sc = read_manifest(official)["selfcheck"]
    assert sc["joints3d_error_m"]["count"] == read_manifest(official)["totals"]["persons_written"]
    assert sc["joints3d_error_m"]["max"] < 1e-5  # metres: float32 round-off only
    assert "24 SMPL joints" in sc["joints3d_error_m"]["what"] and sc["reproj_error_px"]["conf_min"] == 0.3
    assert 0.2 < sc["reproj_error_px"]["median"] < 1.5  # the sample's 0.5 px detection noise
    assert all(np.all(r["joints3d_error"] < 1e-5) for r in records(official))


def test_manual_merge_after_parts_reproduces_the_selfcheck(sample, official, tmp_path):
    """Two --part runs, then ``pmmd.shards.merge`` (manifest deleted): the same self-check as a one-go run."""
    from pmmd.body import standin_dir
    from pmmd.shards import merge

    ap = argparse.ArgumentParser()
    add_arguments(ap)
    runs = []
    for part in ("0/2", "1/2"):
        args = ap.parse_args(["--root", str(sample), "--out", str(tmp_path), "--split", "train", "--no-progress",
                              "--part", part, "--frames-per-unit", "3", "--smpl-dir", str(standin_dir())])
        runs.append(pw3d.convert(args))
    assert runs[0] is None and runs[1] is not None  # the run completing the set merges
    (tmp_path / "manifest.json").unlink()
    m = merge(tmp_path, progress=False)
    assert read_manifest(tmp_path) == m
    ref = read_manifest(official)["selfcheck"]
    assert m["selfcheck"].keys() == ref.keys()
    for key, fig in ref.items():  # other units, same persons: same figures up to summation order
        num = {k: v for k, v in fig.items() if isinstance(v, float)}
        assert {k: v for k, v in m["selfcheck"][key].items() if k not in num} == {k: v for k, v in fig.items()
                                                                                 if k not in num}, key
        assert {k: m["selfcheck"][key][k] for k in num} == pytest.approx(num, rel=1e-6), key


def test_records_fields(sample, official):
    recs = {r["source"]: r for r in records(official)}
    r = recs["imageFiles/courtyard_sample_00/image_00000.jpg"]
    d = raw(sample, "train", "courtyard_sample_00")
    K = np.asarray(d["cam_intrinsics"])
    np.testing.assert_allclose(r["K"][:2, 2], K[:2, 2] + 0.5)  # pixel-centre -> pixel-corner convention
    assert tuple(r["image_size"]) == (960, 540)
    assert list(r["gender"]) == [1, 2] and list(r["person_id"]) == [0, 1]  # male, female; actor index
    p2d = np.asarray(d["poses2d"][0][0]).T
    found = p2d[:, 2] > 0
    np.testing.assert_allclose(r["joints2d"][0][found, :2], p2d[found, :2] + 0.5, atol=1e-4)
    assert not np.any(r["joints2d"][0][~found])
    jp = np.asarray(d["jointPositions"][1][0]).reshape(24, 3)
    T = np.asarray(d["cam_poses"][0])
    np.testing.assert_allclose(r["joints3d"][1], jp @ T[:3, :3].T + T[:3, 3], atol=1e-5)
    # both actors rendered together: ids 1 and 2, boxes, visibility
    assert set(np.unique(r["instance"])) >= {1, 2}
    assert np.all(r["visible_pixels"] > 0) and np.all((r["occlusion"] >= 0) & (r["occlusion"] <= 1))
    assert np.all(r["bbox_visible"][:, :2] >= r["bbox_body"][:, :2] - 1)
    assert np.all(r["bbox_visible"][:, 2:] <= r["bbox_body"][:, 2:] + 1)
    assert tuple(recs["imageFiles/outdoors_sample_01/image_00000.jpg"]["image_size"]) == (540, 960)
    # a person rejected by the validity filter is still rendered, as 255 (present but not labelled)
    r2 = recs["imageFiles/courtyard_sample_00/image_00002.jpg"]
    assert list(r2["person_id"]) == [0] and 255 in np.unique(r2["instance"])


# ------------------------------------------------------------------------------------------ validity
def test_validity_protocols(sample, official, tmp_path):
    valid, total = expected_valid(sample, "train")
    assert 0 < valid < total
    m = read_manifest(official)
    t = m["totals"]
    assert m["options"]["validity"] == "official"
    assert t["persons_written"] == valid and t["persons_seen"] == total
    assert t["rejects_by_reason"] == {"campose_invalid": 3, "no_poses2d": 1}
    assert all(r["is_valid"].all() for r in records(official))
    m_all = convert(sample, tmp_path, "--split", "train", "--validity", "all")
    t = m_all["totals"]
    assert t["persons_written"] == total and t["persons_rejected"] == 0
    flags = np.concatenate([r["is_valid"] for r in records(tmp_path)])
    assert int(flags.sum()) == valid
    m_spin = convert(sample, tmp_path / "campose", "--split", "train", "--validity", "campose")
    assert m_spin["totals"]["persons_written"] == total - 3
    assert m_spin["totals"]["rejects_by_reason"] == {"campose_invalid": 3}


def test_pipeline_yaml_equals_cli_defaults():
    import yaml

    cfg = yaml.safe_load((Path(__file__).resolve().parents[2] / "pipelines" / "prepare_3dpw.yaml").read_text())
    assert cfg["converter"] == "3dpw"
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    defaults = vars(ap.parse_args(["--out", "x"]))
    assert cfg["options"] == {k: defaults[k] for k in cfg["options"]}
    assert defaults["split"] is None  # no silent default split


# ---------------------------------------------------------------------------------------- gender mix-up
def test_neutral_model_option_is_recorded_and_visible_in_the_residual(sample, tmp_path):
    m = convert(sample, tmp_path, "--split", "test", "--model", "neutral")
    assert m["options"]["model"] == "neutral" and set(m["body_model"]["files"]) == {"neutral"}
    assert all(set(r["gender"]) == {0} for r in records(tmp_path))
    assert m["selfcheck"]["joints3d_error_m"]["mean"] > 5e-3


def test_swapped_genders_are_detected(sample, tmp_path):
    data = tmp_path / "data"
    spec = next(s for s in SEQUENCES if s.split == "test")
    d = raw(sample, "test", spec.name)
    d["genders"] = [{"m": "f", "f": "m"}[g] for g in d["genders"]]
    (data / "sequenceFiles" / "test").mkdir(parents=True)
    with open(data / "sequenceFiles" / "test" / f"{spec.name}.pkl", "wb") as f:
        pickle.dump(d, f, protocol=2)
    (data / "imageFiles").symlink_to(sample / "imageFiles")
    ok = convert(sample, tmp_path / "ok", "--split", "test")["selfcheck"]["joints3d_error_m"]
    bad = convert(data, tmp_path / "bad", "--split", "test")["selfcheck"]["joints3d_error_m"]
    assert ok["max"] < 1e-5 and bad["mean"] > 5e-3  # metres


# ------------------------------------------------------------------------------------------- bad inputs
def test_bad_inputs_give_their_reject_reasons(tmp_path):
    data = write_sample(tmp_path / "data", sequences=(), bad_inputs=True)
    m = convert(data, tmp_path / "out", "--split", "train")
    t = m["totals"]
    assert t["images_seen"] == BAD_SEQUENCE.frames and t["images_rejected"] == 2
    assert t["rejects_by_reason"] == {"behind_camera": 1, "missing_image": 1, "nan_params": 1, "unreadable_image": 1}
    assert t["persons_seen"] == t["persons_written"] + t["persons_rejected"] + t["persons_in_rejected_images"]
    assert t["persons_in_rejected_images"] == 2 * len(BAD_SEQUENCE.genders)
    rows = {(r["source"], r["reason"], r["person_id"]) for r in read_ledger(tmp_path / "out" / "rejects.jsonl")}
    name = BAD_SEQUENCE.name
    assert (f"imageFiles/{name}/image_00001.jpg", "missing_image", None) in rows
    assert (f"imageFiles/{name}/image_00002.jpg", "unreadable_image", None) in rows
    assert (f"imageFiles/{name}/image_00003.jpg", "nan_params", 0) in rows
    assert (f"imageFiles/{name}/image_00004.jpg", "behind_camera", 1) in rows
    assert m["selfcheck"]["joints3d_error_m"]["max"] < 1e-5


def test_missing_key_names_key_and_file(sample, tmp_path, capsys):
    data = tmp_path / "data"
    (data / "sequenceFiles" / "validation").mkdir(parents=True)
    d = raw(sample, "validation", "outdoors_sample_00")
    del d["poses2d"]
    with open(data / "sequenceFiles" / "validation" / "broken_00.pkl", "wb") as f:
        pickle.dump(d, f, protocol=2)
    with pytest.raises(Pw3dFormatError, match=r"broken_00\.pkl.*'poses2d'"):
        pw3d.list_units(data, "validation")
    from pmmd.cli.prepare import main as prepare

    assert prepare(["3dpw", "--root", str(data), "--split", "validation", "--out", str(tmp_path / "o")]) == 2
    assert "poses2d" in capsys.readouterr().err


def test_sequence_pickle_may_only_hold_numpy(tmp_path):
    import os

    folder = tmp_path / "sequenceFiles" / "test"
    folder.mkdir(parents=True)
    (folder / "evil.pkl").write_bytes(pickle.dumps({"x": os.system}, protocol=2))
    with pytest.raises(Pw3dFormatError, match="refusing"):
        pw3d.list_units(tmp_path, "test")


def test_downscaled_images_scale_K_and_joints(sample, tmp_path):
    m = convert(sample, tmp_path, "--split", "validation", "--max-long-side", "480")
    d = raw(sample, "validation", "outdoors_sample_00")
    r = records(tmp_path)[0]
    assert tuple(r["image_size"]) == (270, 480)
    K = np.asarray(d["cam_intrinsics"])
    np.testing.assert_allclose(r["K"][0], [K[0, 0] / 2, 0, (K[0, 2] + 0.5) / 2])
    assert m["selfcheck"]["reproj_error_px"]["median"] < 0.75  # the 0.5 px noise, halved
    assert json.loads(json.dumps(m["options"]))["max_long_side"] == 480


def test_pmmd_prepare_cli_sample_with_config(tmp_path):
    from pmmd.cli.prepare import main

    cfg = Path(__file__).resolve().parents[2] / "pipelines" / "prepare_3dpw.yaml"
    out = tmp_path / "out"
    assert main(["3dpw", "--config", str(cfg), "--sample", "--split", "validation", "--out", str(out),
                 "--no-progress"]) == 0
    m = read_manifest(out)
    assert m["dataset"] == "3dpw" and m["split"] == "validation" and m["body_model"]["standin"]
    assert (out / "3dpw_sample_data" / "sequenceFiles" / "validation" / "outdoors_sample_00.pkl").is_file()


def test_training_loaders_read_3dpw_shards(official):
    """Step-2 and Step-1 loaders over 3DPW shards (OpenPose joints flipped with their own table, frames whose actors
    were all rejected carry only unlabelled pixels): every sample's mesh still reprojects onto its box."""
    from pmmd.data import Step1CropDataset, Step2Dataset
    from pmmd.geometry import project

    ds = Step2Dataset(official, {"maps": "render", "ops": [{"type": "HorizontalFlip", "p": 0.5},
                                                           {"type": "Padding3D", "p": 1.0}]})
    flipped = 0
    for i in range(len(ds)):
        rec = ds.record(i)
        flipped += any(o["op"] == "flip" for o in rec["augment"]["ops"])
        for k in range(len(rec["global_orient"])):
            v = ds.bodies.forward(rec, np.array([k]))["vertices"][0].astype(np.float64)
            uv = project(v, rec["K"])
            np.testing.assert_allclose(np.r_[uv.min(0), uv.max(0)], rec["bbox_body"][k], atol=0.01)
    assert flipped and len(Step1CropDataset(official, "augment_step1")[0][1]["boxes"]) >= 1
