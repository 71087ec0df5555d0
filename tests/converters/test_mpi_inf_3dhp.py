"""pmmd-prepare mpi-inf-3dhp on the built-in MPI-INF-3DHP-format sample (stand-in bodies): release file kinds,
frame <-> label pairing (also under shuffled directory listings, §6.3), the transl solve and its self-check,
joints-only persons, short / long videos, corrupt MAT / video files, the test split. References come from the raw
files read here with scipy.io.loadmat / h5py / cv2, never from the converter's reader."""

from __future__ import annotations

import argparse
import glob
import os
import random
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import scipy.io

from pmmd.converters import load_arguments, load_converter
from pmmd.converters.records import box_from_joints2d, build_joints_record
from pmmd.converters.rejected import mark_unlabelled
from pmmd.converters.mpi_inf_3dhp.arguments import add_arguments
from pmmd.converters.mpi_inf_3dhp import command as M
from pmmd.converters.mpi_inf_3dhp.sample import TEST, TRAIN, read_frame_code, write_sample
from pmmd.record import BOX_SOURCES, INSTANCE_UNLABELLED, PSEUDO_GT
from pmmd.shards import ShardDataset, read_ledger, read_manifest

J17 = [4, 18, 19, 20, 23, 24, 25, 3, 5, 6, 7, 9, 10, 11, 14, 15, 16]  # SPIN's train subset (formats doc §6.1)
TJ17 = [14, 11, 12, 13, 8, 9, 10, 15, 1, 16, 0, 5, 6, 7, 2, 3, 4]  # SPIN's test subset
FITS = "spin_fits/mpi_inf_3dhp_train.npz"


def convert(root: Path, out: Path, *argv: str, code: int = 0) -> dict | None:
    """pmmd-prepare mpi-inf-3dhp as a user runs it (exit status and one-line errors from pmmd.cli.prepare)."""
    from pmmd.body import standin_dir
    from pmmd.cli.prepare import main as prepare

    assert prepare(["mpi-inf-3dhp", "--root", str(root), "--out", str(out), "--no-progress", *argv, "--smpl-dir",
                    str(standin_dir())]) == code
    return read_manifest(out) if code == 0 else None


def records(out: Path) -> list[dict]:
    ds = ShardDataset(str(out))
    return [ds[i] for i in range(len(ds))]


def frame_of(source: str) -> tuple[int, int, int, int]:
    video, k = source.split("#")
    parts = video.split("/")
    return int(parts[0][1:]), int(parts[1][3:]), int(parts[3][len("video_"):-4]), int(k)


def raw_annot(root: Path, s: int, q: int) -> dict:
    return scipy.io.loadmat(root / f"S{s}/Seq{q}/annot.mat")


@pytest.fixture(scope="session")
def sample(tmp_path_factory) -> Path:
    return write_sample(tmp_path_factory.mktemp("mpi3dhp") / "data", bad_inputs=True)


@pytest.fixture(scope="session")
def fitted(sample, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mpi3dhp_fits")
    convert(sample, out, "--split", "train", "--smpl-fits", str(sample / FITS))
    return out


@pytest.fixture(scope="session")
def joints_only(sample, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mpi3dhp_joints")
    convert(sample, out, "--split", "train")
    return out


@pytest.fixture(scope="session")
def test_split(sample, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mpi3dhp_test")
    convert(sample, out, "--split", "test")
    return out


# --------------------------------------------------------------------------------------------- the sample
def test_sample_is_in_the_release_format(sample):
    spec = TRAIN[0]
    mat = raw_annot(sample, 1, 1)
    for key, width in (("annot2", 56), ("annot3", 84), ("univ_annot3", 84)):
        assert mat[key].shape == (14, 1) and mat[key].dtype == object, key
        assert all(mat[key][c, 0].shape == (spec.frames, width) for c in range(14)), key
    assert mat["frames"].dtype == np.uint16 and mat["cameras"].dtype == np.uint8
    assert (sample / "S1/Seq1/annot.mat").read_bytes()[:10] == b"MATLAB 5.0"
    calib = open(sample / "S1/Seq1/camera.calibration").readlines()
    assert calib[0] == "Skeletool Camera Calibration File V1.0\n" and len(calib) == 1 + 7 * 14
    assert calib[5].startswith("  intrinsic   ") and calib[5].endswith(" \n")  # SPIN reads line 7v+5 [11:-2]
    K = np.array([float(v) for v in calib[5][11:-2].split()]).reshape(4, 4)
    assert K[0, 0] > 0 and K[3, 3] == 1
    cap = cv2.VideoCapture(str(sample / "S1/Seq1/imageSequence/video_0.avi"))
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode()
    assert fourcc == "MJPG" and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == spec.frames
    assert (sample / "S1/Seq1/imageSequence/video_0.avi").read_bytes()[8:12] == b"AVI "
    assert sorted(p.name for p in (sample / "S1/Seq1/imageSequence").iterdir()) == sorted(
        f"video_{c}.avi" for c in range(14))
    p = sample / "mpi_inf_3dhp_test_set/TS1/annot_data.mat"
    head = p.read_bytes()[:128]
    assert head.startswith(b"MATLAB 7.3 MAT-file") and head[-4:] == b"\x00\x02IM"
    with pytest.raises(NotImplementedError):  # scipy refuses v7.3 files as it does the real ones
        scipy.io.loadmat(p)
    with h5py.File(p, "r") as f:
        n = TEST[0][1]
        assert f["annot2"].shape == (n, 1, 17, 2) and f["univ_annot3"].shape == (n, 1, 17, 3)
        assert f["valid_frame"].shape == (n, 1) and f["annot2"].attrs["MATLAB_class"] == b"double"
    assert (sample / "mpi_inf_3dhp_test_set/TS1/imageSequence/img_000001.jpg").is_file()  # 1-based


def test_registry_and_help():
    assert load_converter("mpi-inf-3dhp") is M and load_arguments("mpi-inf-3dhp").HELP


def test_box_from_joints2d():
    j = np.array([[10.0, 20.0, 1.0], [30.0, 60.0, 1.0], [500.0, 500.0, 0.0]])
    np.testing.assert_allclose(box_from_joints2d(j, 0.1), [8, 16, 32, 64])
    assert box_from_joints2d(j, 0.0).dtype == np.float32
    assert np.isnan(box_from_joints2d(np.zeros((1, 3, 3)), 0.1)).all()


def test_read_frames_semantics(sample, tmp_path):
    from pmmd.converters.video import VideoError, frame_count, read_frames

    v = sample / "S1/Seq1/imageSequence/video_2.avi"  # the short video: 28 frames
    assert frame_count(v) == TRAIN[0].frames - 4
    got = list(read_frames(v, [27, 3, 3, 40, -1]))
    assert [k for k, _ in got] == [3, 27] and got[0][1].dtype == np.uint8 and got[0][1].shape == (192, 192, 3)
    assert [read_frame_code(img) for _, img in got] == [3, 27]
    bad = tmp_path / "x.avi"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(VideoError, match="cannot open"):
        list(read_frames(bad, [0]))
    with pytest.raises(VideoError, match="not found"):
        frame_count(tmp_path / "missing.avi")


# -------------------------------------------------------------------------------------- frame <-> label
def _check_pairing(sample: Path, recs: list[dict]) -> int:
    mats = {}
    for r in recs:
        s, q, c, k = frame_of(r["source"])
        mat = mats.setdefault((s, q), raw_annot(sample, s, q))
        assert read_frame_code(r["image"]) == k, r["source"]  # the decoded frame is frame k
        a3 = mat["annot3"][c, 0][k].reshape(28, 3)[J17] / 1000
        a2 = mat["annot2"][c, 0][k].reshape(28, 2)[J17] + 0.5
        np.testing.assert_allclose(r["joints3d"][0], a3, atol=1e-6)
        np.testing.assert_allclose(r["joints2d"][0][:, :2], a2, atol=1e-4)
    return len(recs)


def test_frames_are_paired_with_their_labels(sample, joints_only):
    recs = records(joints_only)
    assert _check_pairing(sample, recs) == read_manifest(joints_only)["totals"]["images_written"] > 20


def test_shuffled_directory_listing_changes_nothing(sample, joints_only, tmp_path, monkeypatch):
    """§6.3: SPIN pairs frames with labels in unsorted-glob order. Every listing the converter could use comes back
    reversed or shuffled here; the output must not change."""
    rng = random.Random(3)

    def shuffled(seq):
        seq = list(seq)
        rng.shuffle(seq)
        return seq[::-1] if seq == sorted(seq) else seq

    real_listdir, real_iterdir, real_glob = os.listdir, Path.iterdir, glob.glob
    monkeypatch.setattr(os, "listdir", lambda *a: shuffled(real_listdir(*a)))
    monkeypatch.setattr(Path, "iterdir", lambda self: iter(shuffled(real_iterdir(self))))
    monkeypatch.setattr(glob, "glob", lambda *a, **k: shuffled(real_glob(*a, **k)))
    assert list(Path(sample / "S1/Seq1/imageSequence").iterdir()) != sorted((sample / "S1/Seq1/imageSequence").iterdir())
    convert(sample, tmp_path, "--split", "train")
    monkeypatch.undo()
    a, b = records(joints_only), records(tmp_path)
    assert [r["source"] for r in a] == [r["source"] for r in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x["joints3d"], y["joints3d"])
        np.testing.assert_array_equal(x["image"], y["image"])
    _check_pairing(sample, b)


def test_joints_only_persons(sample, joints_only):
    m = read_manifest(joints_only)
    assert m["body_model"] is None and m["options"]["select"] == "step"  # joints only: no body model
    recs = records(joints_only)
    for r in recs:
        assert not r["has_smpl"].any() and not r["has_transl"].any() and r["pseudo_gt"][0] == 0
        assert r["box_source"][0] == BOX_SOURCES.index("joints2d")
        np.testing.assert_allclose(r["bbox_body"][0], box_from_joints2d(r["joints2d"][0], 0.1), atol=1e-4)
        np.testing.assert_allclose(r["pelvis"][0], r["joints3d"][0][0], atol=1e-6)
        # no mesh: no depth, and the person's box is unlabelled (a body present, not a pixel target)
        assert not r["depth"].any() and set(np.unique(r["instance"]).tolist()) <= {0, INSTANCE_UNLABELLED}
        assert (r["instance"] == mark_unlabelled(np.zeros_like(r["instance"]), r["bbox_body"])).all()
        assert (r["instance"] == INSTANCE_UNLABELLED).any()
        assert r["reproj_error"][0] < 1e-3  # the sample's annot2 is annot3 projected exactly
    # expected frames from the raw files: every 10th of cameras 0,1,2,4..8 with all 17 joints inside 192 x 192
    mat = raw_annot(sample, 1, 1)
    want = set()
    for c in (0, 1, 2, 4, 5, 6, 7, 8):
        for k in range(0, TRAIN[0].frames, 10):
            uv = mat["annot2"][c, 0][k].reshape(28, 2)[J17]
            if ((uv >= 0) & (uv < 192)).all() and not (c == 2 and k >= TRAIN[0].frames - 4):
                want.add(f"S1/Seq1/imageSequence/video_{c}.avi#{k:06d}")
    assert {r["source"] for r in recs if r["source"].startswith("S1/")} == want
    assert m["totals"]["rejects_by_reason"]["joints_outside_image"] >= 1


def test_short_and_long_videos(sample, fitted):
    """Video shorter than annot.mat: the frames past its end are rejected 'missing_frame'. Video longer: only
    annotated frames are read, each paired with its own row."""
    led = read_ledger(fitted / "rejects.jsonl")
    missing = [r for r in led if r["reason"] == "missing_frame"]
    assert [r["source"] for r in missing] == ["S1/Seq1/imageSequence/video_2.avi#000030"]
    assert "ends before frame 30" in missing[0]["message"]
    long_ = [r for r in records(fitted) if "/video_4.avi" in r["source"]]
    assert {frame_of(r["source"])[3] for r in long_} == set(range(0, TRAIN[0].frames, 5))
    _check_pairing(sample, long_)


# ------------------------------------------------------------------------------------------ SPIN fits
def test_fits_give_camera_frame_smpl_with_solved_transl(sample, fitted, standin_model):
    from pmmd.body import standin_body_model

    m = read_manifest(fitted)
    sc = m["selfcheck"]["joints3d_error_m"]
    assert sc["count"] >= 40 and sc["max"] < 1e-5  # metres: float32 round-off only
    model = standin_body_model("neutral", kid=False)
    smpl = [r for r in records(fitted) if r["has_smpl"].any()]
    assert len(smpl) == sc["count"]
    for r in smpl[:6]:
        assert r["pseudo_gt"][0] == PSEUDO_GT.index("spin") and r["has_transl"][0]
        assert r["box_source"][0] == BOX_SOURCES.index("mesh") and r["instance"].max() == 1
        out = model(r["betas"], r["global_orient"], r["body_pose"], r["transl"])
        joints = out["joints"].double().numpy()[0]
        np.testing.assert_allclose(out["pelvis"].double().numpy()[0], r["pelvis"][0], atol=1e-5)
        sel = [i for i, _ in M.reader.SMPL_MAP]
        np.testing.assert_allclose(joints[[j for _, j in M.reader.SMPL_MAP]], r["joints3d"][0][sel], atol=1e-5)
    # the solve is pelvis-aware: transl is not annot3's pelvis minus anything rotation-free
    r = smpl[0]
    assert np.abs(r["transl"][0] - r["joints3d"][0][0]).max() > 0.01


def test_mismatched_and_flagged_fits(fitted):
    led = read_ledger(fitted / "rejects.jsonl")
    bad = [r for r in led if r["reason"] == "fit_mismatch"]
    assert [r["source"] for r in bad] == ["S1/Seq1/imageSequence/video_0.avi#000010"]
    assert "cm" in bad[0]["message"] and "beyond 10.0 cm" in bad[0]["message"]
    flagged = [r for r in records(fitted) if r["source"] == "S1/Seq1/imageSequence/video_5.avi#000015"]
    assert len(flagged) == 1 and not flagged[0]["has_smpl"][0]  # has_smpl 0 in SPIN's file: joints only
    assert flagged[0]["box_source"][0] == BOX_SOURCES.index("joints2d")
    t = read_manifest(fitted)["totals"]
    assert t["persons_seen"] == t["persons_written"] + t["persons_rejected"] + t["persons_in_rejected_images"]


def test_camera_mistakes_in_fits_are_caught(sample, tmp_path):
    """SPIN's poses are camera-frame already. Rotating them into the camera once more (treating them as world
    frame), or pairing one camera's fit with another camera's frame, fails the transl self-check."""
    from pmmd.converters.mpi_inf_3dhp.reader import read_calibration
    from scipy.spatial.transform import Rotation

    z = dict(np.load(sample / FITS))
    cams = read_calibration(sample / "S1/Seq1/camera.calibration")
    cam_of = [int(str(n).split("video_")[1].split("/")[0]) for n in z["imgname"]]
    twice = dict(z, pose=z["pose"].copy())
    for i, c in enumerate(cam_of):
        twice["pose"][i, :3] = (Rotation.from_matrix(cams[c].R) * Rotation.from_rotvec(z["pose"][i, :3])).as_rotvec()
    swapped = dict(z, imgname=np.array([str(n).replace("video_0/", "video_X/").replace("video_4/", "video_0/")
                                        .replace("video_X/", "video_4/") for n in z["imgname"]]))
    for name, fits in (("twice", twice), ("swapped", swapped)):
        np.savez(tmp_path / f"{name}.npz", **fits)
        m = convert(sample, tmp_path / name, "--split", "train", "--smpl-fits", str(tmp_path / f"{name}.npz"),
                    "--cameras", "0,4")
        assert m["totals"]["persons_written"] == 0 and m["totals"]["rejects_by_reason"]["fit_mismatch"] > 10, name
        assert m["selfcheck"]["joints3d_error_m"]["count"] == 0, name


def test_fits_without_imgname_need_the_names_file(sample, tmp_path):
    z = dict(np.load(sample / FITS))
    names = {"imgname": z.pop("imgname")}
    np.savez(tmp_path / "mview_fits.npz", **z)
    np.savez(tmp_path / "train.npz", **names)
    convert(sample, tmp_path / "o", "--split", "train", "--smpl-fits", str(tmp_path / "mview_fits.npz"), code=2)
    m = convert(sample, tmp_path / "o2", "--split", "train", "--cameras", "0", "--smpl-fits",
                str(tmp_path / "mview_fits.npz"), "--smpl-fits-names", str(tmp_path / "train.npz"))
    assert m["selfcheck"]["joints3d_error_m"]["count"] >= 5


# ------------------------------------------------------------------------------------------ bad inputs
def test_corrupt_files_are_rejected_with_their_reason(joints_only, test_split):
    led = read_ledger(joints_only / "rejects.jsonl")
    by = {}
    for r in led:
        by.setdefault(r["reason"], []).append(r)
    assert {r["source"] for r in by["unreadable_annotation"]} == {
        f"S2/Seq2/imageSequence/video_{c}.avi" for c in (0, 1, 2, 4, 5, 6, 7, 8)}
    assert "not a readable MATLAB v5 file" in by["unreadable_annotation"][0]["message"]
    video = [r for r in by["unreadable_video"]]
    assert video and all(r["source"].startswith("S2/Seq1/imageSequence/video_0.avi#") for r in video)
    assert len(video) == 2  # its frames 0 and 10 (11 annotated frames)
    t = read_ledger(test_split / "rejects.jsonl")
    assert [(r["source"], r["reason"]) for r in t] == [("mpi_inf_3dhp_test_set/TS2/annot_data.mat",
                                                        "unreadable_annotation")]


def test_broken_calibration_is_rejected(sample, tmp_path):
    from pmmd.converters.mpi_inf_3dhp.reader import MpiFormatError, read_calibration

    bad = tmp_path / "camera.calibration"
    bad.write_text("Some Other Calibration\nname 0\n")
    with pytest.raises(MpiFormatError, match="first line"):
        read_calibration(bad)
    text = (sample / "S1/Seq1/camera.calibration").read_text().replace("  animated    0", "  animated    1", 1)
    bad.write_text(text)
    with pytest.raises(MpiFormatError, match="animated"):
        read_calibration(bad)


def test_user_errors_are_one_line(sample, tmp_path, capsys):
    convert(sample, tmp_path / "a", "--split", "test", "--smpl-fits", str(sample / FITS), code=2)
    assert "training set only" in capsys.readouterr().err
    convert(tmp_path, tmp_path / "b", "--split", "train", code=2)
    assert "no S*/Seq* folders" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ test split
def test_test_split(sample, test_split):
    recs = records(test_split)
    valid = {}
    for name, _n, size, _invalid in TEST:
        with h5py.File(sample / f"mpi_inf_3dhp_test_set/{name}/annot_data.mat", "r") as f:
            valid[name] = (np.asarray(f["valid_frame"]).ravel() != 0, np.asarray(f["univ_annot3"])[:, 0],
                           np.asarray(f["annot2"])[:, 0], size)
    assert len(recs) == sum(int(v[0].sum()) for v in valid.values())
    for r in recs:
        name, k = r["source"].split("/")[1], int(r["source"][-10:-4]) - 1
        ok, u3, a2, size = valid[name]
        assert ok[k] and tuple(r["image_size"]) == size and read_frame_code(r["image"]) == k
        np.testing.assert_allclose(r["joints3d"][0], u3[k][TJ17] / 1000, atol=1e-6)
        np.testing.assert_allclose(r["joints2d"][0][:, :2], a2[k][TJ17] + 0.5, atol=1e-4)
        assert r["reproj_error"][0] < 1e-3  # fitted K reproduces annot2 from annot3
    assert read_manifest(test_split)["options"]["test_intrinsics"] == "fitted"


def test_nominal_test_intrinsics_show_in_the_selfcheck(sample, tmp_path):
    m = convert(sample, tmp_path, "--split", "test", "--test-intrinsics", "nominal", "--test-joints3d", "annot3")
    assert m["selfcheck"]["reproj_error_px"]["median"] > 1.0  # the sample's principal point is off-centre


def test_parts_then_merge_equal_one_run(sample, test_split, tmp_path):
    from pmmd.shards import merge

    ap = argparse.ArgumentParser()
    add_arguments(ap)
    for part in ("0/2", "1/2"):
        args = ap.parse_args(["--root", str(sample), "--out", str(tmp_path), "--split", "test", "--no-progress",
                              "--part", part, "--frames-per-unit", "5"])
        assert (M.convert(args) is None) == (part == "0/2")  # the part completing the set merges
    (tmp_path / "manifest.json").unlink()
    m = merge(tmp_path, progress=False)
    assert m["totals"] == read_manifest(test_split)["totals"]


def test_pipeline_yaml_equals_cli_defaults():
    import yaml

    cfg = yaml.safe_load((Path(__file__).resolve().parents[2] / "pipelines" / "prepare_mpi_inf_3dhp.yaml").read_text())
    assert cfg["converter"] == "mpi-inf-3dhp"
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    defaults = vars(ap.parse_args(["--out", "x"]))
    assert cfg["options"] == {k: defaults[k] for k in cfg["options"]}
    assert defaults["split"] is None and defaults["cameras"] == (0, 1, 2, 4, 5, 6, 7, 8)


def test_build_joints_record_rejects():
    img = np.zeros((100, 200, 3), np.uint8)
    j2 = np.ones((4, 17, 3)) * np.array([50.0, 50.0, 1.0])
    j2[:, 1, :2] = [60.0, 80.0]
    j3 = np.ones((4, 17, 3)) * np.array([0.0, 0.0, 3.0])
    j3[1, 5, 0] = np.nan  # nan_joints
    j3[2, 0, 2] = -1.0  # behind_camera (pelvis)
    j2[3, :, 0] += 500  # outside_image
    rec, rej = build_joints_record(img, np.eye(3), np.arange(4), j2, j3, dataset="d", split="s", source="x.jpg")
    assert [r.reason for r in rej] == ["nan_joints", "behind_camera", "outside_image"]
    assert list(rec["person_id"]) == [0] and rec["box_source"][0] == BOX_SOURCES.index("joints2d")
    np.testing.assert_allclose(rec["bbox_body"][0], [49, 47, 61, 83])
    assert np.isnan(rec["truncation"]).all() and not rec["has_smpl"].any() and not rec["depth"].any()
    from pmmd.record import validate_record

    validate_record(rec)


def test_resume_redoes_only_the_lost_unit(sample, test_split, tmp_path):
    import shutil

    out = tmp_path / "o"
    shutil.copytree(test_split, out)
    (out / "shard-00001.h5").unlink()
    (out / "shard-00001.h5.sha256").unlink()
    (out / "manifest.json").unlink()
    before = (out / "shard-00000.h5").stat().st_mtime_ns
    m = convert(sample, out, "--split", "test")
    assert m["totals"] == read_manifest(test_split)["totals"]
    assert (out / "shard-00000.h5").stat().st_mtime_ns == before  # finished units are not redone
