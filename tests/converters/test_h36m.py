"""pmmd-prepare h36m on the built-in Human3.6M-format sample (stand-in bodies, MP4 + CDF + metadata.xml): cameras,
camera-frame SMPL from NeuralAnnot and MoSh, joints-only persons, self-checks catching world->camera mistakes,
frame-count mismatches and broken files. References come from the raw files, read here with cdflib, json,
pickle and the XML text directly, never through the converter's reader."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import cdflib
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pmmd.body import standin_body_model, standin_dir
from pmmd.converters.records import box_from_joints2d
from pmmd.converters.h36m.arguments import add_arguments
from pmmd.converters.h36m import command as h36m
from pmmd.converters.h36m import reader as F
from pmmd.converters.h36m.sample import SampleSequence, frame_size, write_sample
from pmmd.converters.video import VideoError, frame_count, read_frames
from pmmd.record import BOX_SOURCES, PSEUDO_GT
from pmmd.shards import ShardDataset, read_ledger, read_manifest

# The SPIN / mmhuman3d 17 of the 32 CDF joints, and the SMPL joint each is compared with (datasets/h36m.md).
SPIN17 = [11, 6, 7, 8, 1, 2, 3, 12, 24, 14, 15, 17, 18, 19, 25, 26, 27]
SMPL17 = [0, 1, 4, 7, 2, 5, 8, 6, 12, 24, 15, 16, 18, 20, 17, 19, 21]
# (H, W) of the release's frames, which metadata.xml's intrinsics and D2 are for (datasets/h36m.md); the sample's
# videos hold them re-encoded smaller.
RELEASE_HW = {"54138969": (1002, 1000), "55011271": (1000, 1000), "58860488": (1000, 1000), "60457274": (1002, 1000)}


@pytest.fixture(scope="module")
def sample(tmp_path_factory) -> Path:
    return write_sample(tmp_path_factory.mktemp("h36m_raw"), bad_inputs=True)


def convert(root: Path, out: Path, *argv: str, fits: str = "neuralannot") -> dict:
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    extra = ["--smpl-fits-dir", str(root / "fits" / fits)] if fits != "none" else []
    args = ap.parse_args(["--root", str(root), "--out", str(out), "--no-progress", "--smpl-fits", fits,
                          "--smpl-dir", str(standin_dir()), *extra, *argv])
    assert h36m.run(args) == 0
    return read_manifest(out) if (out / "manifest.json").exists() else {}


@pytest.fixture(scope="module")
def neural(sample, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("h36m_neural")
    convert(sample, out, "--split", "train")
    return out


def records(out: Path) -> list[dict]:
    ds = ShardDataset(str(out))
    return [ds[i] for i in range(len(ds))]


def raw_pose(root: Path, rel: str) -> np.ndarray:
    return np.asarray(cdflib.CDF(str(root / rel)).varget("Pose"))[0]


def split_source(source: str) -> tuple[str, str, str, int]:
    video, frame = source.split("#")
    subject, _, name = video.split("/")
    seq, cam, _ = name.rsplit(".", 2)
    return subject, seq, cam, int(frame)


def raw_joints(root: Path, source: str) -> tuple[np.ndarray, np.ndarray]:
    """(17, 3) D3 joints in metres and (17, 2) D2 joints in release-frame pixels of the frame ``source``."""
    s, seq, cam, f = split_source(source)
    d3 = raw_pose(root, f"{s}/MyPoseFeatures/D3_Positions_mono/{seq}.{cam}.cdf")[f].reshape(32, 3)[SPIN17] / 1000
    d2 = raw_pose(root, f"{s}/MyPoseFeatures/D2_Positions/{seq}.{cam}.cdf")[f].reshape(32, 2)[SPIN17]
    return d3, d2


def release_to_stored(rec: dict) -> np.ndarray:
    """(2,) factors (x, y) from the release frame's pixels to the record's stored pixels."""
    return rec["image_size"][::-1] / np.array(RELEASE_HW[split_source(rec["source"])[2]][::-1], float)


def standin_joints(rec: dict) -> np.ndarray:
    m = standin_body_model("neutral", kid=False)
    with torch.no_grad():
        out = m(rec["betas"], rec["global_orient"], rec["body_pose"], rec["transl"])
    return out["joints"].double().numpy()


# ------------------------------------------------------------------------------------------------- cameras
def test_metadata_cameras_follow_the_w0_layout(sample):
    text = (sample / "metadata.xml").read_text()
    w0 = np.array(re.search(r"<w0>\[(.*?)\]</w0>", text, re.S).group(1).split(), float)
    meta = F.read_metadata(sample / "metadata.xml")
    for s in (1, 9):
        for c, cam_id in enumerate(F.CAMERAS):
            cam = meta.camera(f"S{s}", cam_id)
            ext, intr = w0[6 * (c * 11 + s - 1):][:6], w0[264 + 9 * c:][:9]
            a = ext[:3]
            R = Rotation.from_euler("x", a[0]).as_matrix() @ Rotation.from_euler("y", a[1]).as_matrix() \
                @ Rotation.from_euler("z", a[2]).as_matrix()
            np.testing.assert_allclose(cam.R, R, atol=1e-12)
            np.testing.assert_allclose(cam.C, ext[3:])  # the camera centre, not t
            np.testing.assert_allclose(cam.t, -R @ ext[3:] / 1000, atol=1e-12)
            np.testing.assert_allclose(cam.K[[0, 1, 0, 1], [0, 1, 2, 2]], intr[:4])
            np.testing.assert_allclose(np.concatenate([cam.k, cam.p]), intr[4:])
    # D3_Positions_mono projected with the camera (and its distortion) gives D2_Positions
    d3 = raw_pose(sample, "S1/MyPoseFeatures/D3_Positions_mono/Walking.58860488.cdf").reshape(-1, 32, 3)
    d2 = raw_pose(sample, "S1/MyPoseFeatures/D2_Positions/Walking.58860488.cdf").reshape(-1, 32, 2)
    np.testing.assert_allclose(F.project_distorted(d3, meta.camera("S1", "58860488")), d2, atol=1e-3)
    assert meta.action_subaction("S1", "Walking") == (14, 1) and meta.action_subaction("S1", "Directions 1") == (2, 2)


def test_broken_metadata_is_a_one_line_error(sample, tmp_path, capsys):
    bad = tmp_path / "root"
    bad.mkdir()
    (bad / "metadata.xml").write_text("<metadata><mapping><tr><td>", encoding="utf-8")
    for name in ("S1",):
        (bad / name).symlink_to(sample / name)
    from pmmd.cli.prepare import main as prepare

    assert prepare(["h36m", "--root", str(bad), "--split", "train", "--smpl-fits", "none", "--out",
                    str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "metadata.xml" in err and "\n" not in err and "Traceback" not in err
    assert not list((tmp_path / "o").glob("shard-*.h5"))


# ---------------------------------------------------------------------------------------------- SMPL fits
@pytest.mark.slow
def test_neuralannot_mesh_joints_equal_the_cdf_joints(sample, neural):
    recs = records(neural)
    m = read_manifest(neural)
    assert m["totals"]["persons_written"] == len(recs) == 29  # S1: 2 sequences x 4 cameras x 3, S5: 5 good frames
    na = json.loads((sample / "fits/neuralannot/Human36M_subject1_SMPL_NeuralAnnot.json").read_text())
    for rec in recs:
        d3, d2 = raw_joints(sample, rec["source"])
        np.testing.assert_allclose(rec["joints3d"][0], d3, atol=1e-6)
        np.testing.assert_allclose(rec["joints2d"][0, :, :2], d2 * release_to_stored(rec), atol=1e-4)
        j = standin_joints(rec)[0, SMPL17]
        assert np.linalg.norm(j - d3, axis=-1).max() < 1e-3  # metres: the float32 fit's residual
        assert rec["joints3d_error"][0] < 1e-5 and rec["reproj_error"][0] < 1e-3
        assert rec["has_smpl"][0] and rec["pseudo_gt"][0] == PSEUDO_GT.index("neuralannot")
        assert rec["box_source"][0] == BOX_SOURCES.index("mesh")
        assert (rec["instance"] == 1).sum() == rec["visible_pixels"][0] > 50
    # pelvis-aware: the naive transl (R trans_w + t) is off by (R - I) J0, i.e. centimetres
    rec = next(r for r in recs if r["source"].startswith("S1/Videos/Walking.54138969"))
    s, seq, cam_id, f = split_source(rec["source"])
    cam = F.read_metadata(sample / "metadata.xml").camera(s, cam_id)
    naive = cam.R @ np.asarray(na["14"]["1"][str(f)]["trans"]) + cam.t
    assert np.linalg.norm(naive - rec["transl"][0]) > 0.01


def test_mosh_orientation_and_solved_transl_match_neuralannot(sample, neural, tmp_path):
    convert(sample, tmp_path / "m", "--split", "train", fits="mosh")
    by_src = {r["source"]: r for r in records(neural)}
    recs = records(tmp_path / "m")
    assert len(recs) == len(by_src)
    for rec in recs:
        ref = by_src[rec["source"]]
        assert rec["pseudo_gt"][0] == PSEUDO_GT.index("mosh") and rec["joints3d_error"][0] < 1e-5
        ra, rb = Rotation.from_rotvec(rec["global_orient"][0]), Rotation.from_rotvec(ref["global_orient"][0])
        assert (ra.inv() * rb).magnitude() < 1e-5  # the Rx(pi) root flip undone
        np.testing.assert_allclose(rec["transl"][0], ref["transl"][0], atol=1e-5)


def test_joints_only_box_from_the_2d_joints(sample, tmp_path):
    convert(sample, tmp_path / "n", "--split", "train", "--cameras", "54138969", fits="none")
    m = read_manifest(tmp_path / "n")
    assert m["body_model"] is None and m["options"]["smpl_fits"] == "none"
    for rec in records(tmp_path / "n"):
        d3, d2 = raw_joints(sample, rec["source"])
        d2 = d2 * release_to_stored(rec)
        assert not rec["has_smpl"][0] and rec["box_source"][0] == BOX_SOURCES.index("joints2d")
        lo, hi = d2.min(0), d2.max(0)
        np.testing.assert_allclose(rec["bbox_body"][0], np.r_[lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo)],
                                   atol=1e-3)
        np.testing.assert_allclose(rec["pelvis"][0], d3[0], atol=1e-6)
        assert rec["depth"].max() == 0 and rec["reproj_error"][0] < 1e-3  # CDF 3D projected vs D2


def test_box_from_joints2d_uses_confident_joints_only():
    j = np.array([[10, 20, 1], [30, 60, 1], [500, 500, 0], [np.nan, 1, 1]], float)
    np.testing.assert_allclose(box_from_joints2d(j, 0.25), [5, 10, 35, 70])
    assert np.isnan(box_from_joints2d(np.zeros((3, 3)), 0.1)).all()
    assert box_from_joints2d(j[None], 0.0).shape == (1, 4)


@pytest.mark.parametrize("mistake", ["t_is_C", "R_transposed"])
def test_world_to_camera_mistakes_are_caught_by_the_self_check(sample, tmp_path, monkeypatch, mistake):
    real = F.Metadata.camera

    def wrong(self, subject, camera_id):
        cam = real(self, subject, camera_id)
        if mistake == "R_transposed":
            return F.Camera(cam.R.T, cam.C, cam.f, cam.c, cam.k, cam.p)
        return F.Camera(cam.R, -cam.R.T @ cam.C, cam.f, cam.c, cam.k, cam.p)  # then t = -R C' = C

    monkeypatch.setattr(F.Metadata, "camera", wrong)
    monkeypatch.setattr(F.NeuralAnnotFits, "check_camera", lambda *a: None)  # the JSON camera would tell too
    h36m._metadata.cache_clear()
    convert(sample, tmp_path / "w", "--split", "test")
    h36m._metadata.cache_clear()
    rows = read_ledger(tmp_path / "w" / "rejects.jsonl")
    assert read_manifest(tmp_path / "w")["totals"]["persons_written"] == 0
    assert len(rows) == 12 and {r["reason"] for r in rows} == {"joints3d_mismatch"}


def root_with_own_fits(sample: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A release root linking the sample's files, with an empty NeuralAnnot folder of its own to fill."""
    root = tmp_path / "root"
    root.mkdir()
    for p in sample.iterdir():
        if p.name != "fits":
            (root / p.name).symlink_to(p)
    fits = root / "fits" / "neuralannot"
    fits.mkdir(parents=True)
    return root, fits


def test_neuralannot_camera_json_disagreeing_with_metadata_rejects(sample, tmp_path):
    root, fits = root_with_own_fits(sample, tmp_path)
    (fits / "Human36M_subject9_SMPL_NeuralAnnot.json").symlink_to(
        sample / "fits/neuralannot/Human36M_subject9_SMPL_NeuralAnnot.json")
    cams = json.loads((sample / "fits/neuralannot/Human36M_subject9_camera.json").read_text())
    cams["2"]["t"] = (-np.asarray(cams["2"]["t"])).tolist()
    (fits / "Human36M_subject9_camera.json").write_text(json.dumps(cams))
    convert(root, tmp_path / "o", "--split", "test")
    rows = read_ledger(tmp_path / "o" / "rejects.jsonl")
    assert {r["reason"] for r in rows} == {"camera_mismatch"} and len(rows) == 3
    assert all("55011271" in r["source"] for r in rows)


# --------------------------------------------------------------------------------------- frames and files
def test_frame_count_mismatches_and_broken_files(sample, neural):
    rows = read_ledger(neural / "rejects.jsonl")
    why = {(r["source"], r["reason"]) for r in rows}
    written = {r["source"] for r in records(neural)}
    # video shorter than the poses (6 frames for 12): frames 0, 5 written, 10 rejected
    assert {"S5/Videos/Greeting.54138969.mp4#000000", "S5/Videos/Greeting.54138969.mp4#000005"} <= written
    assert ("S5/Videos/Greeting.54138969.mp4#000010", "video_too_short") in why
    # video longer than the poses (16 frames for 12): only the pose frames 0, 5, 10; frame 15 has no label
    assert {s for s in written if "Phoning" in s} == {f"S5/Videos/Phoning.54138969.mp4#{f:06d}" for f in (0, 5, 10)}
    assert not any("Phoning" in s for s, _ in why)
    # corrupt video: each of its frames rejected; corrupt CDF: the file rejected; _ALL never read
    assert {(f"S5/Videos/Eating.54138969.mp4#{f:06d}", "unreadable_video") for f in (0, 5, 10)} <= why
    assert ("S5/MyPoseFeatures/D3_Positions_mono/Posing.54138969.cdf", "unreadable_cdf") in why
    assert not any("_ALL" in s for s, _ in why) and len(rows) == 5
    assert all(r["message"] and "\n" not in r["message"] for r in rows)



def body_pixels(image: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of the sample's body colour, (200, 90, 60) x a shade in [0.5, 1] (the background's
    channels each lie in [70, 190])."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return (b < 64) & (r > 90) & (r > 1.6 * g)


def test_a_reencoded_video_is_labelled_for_its_frames_or_rejected(tmp_path):
    """metadata.xml's intrinsics and D2 are for the release's frames. A video re-encoded at another size of the same
    aspect ratio (within an encoder's rounding) is labelled for its own frames: K and joints2d scaled, and the mesh
    drawn from them lies on the body in the frame. One of another aspect ratio (a crop, a pad and a stretch cannot
    be told apart) is rejected frame by frame as frame_size."""
    cam = "54138969"
    size = frame_size(cam, 0.32)  # (322, 320): 1002 x 0.32 = 320.64 rounded up to even, as encoders round
    seqs = (SampleSequence("S1", 2, 1, frames=6, cameras=(cam,), video_size=size),
            SampleSequence("S1", 3, 1, frames=6, cameras=(cam,), video_size=(160, 240)))
    root = write_sample(tmp_path / "raw", sequences=seqs)
    convert(root, tmp_path / "o", "--split", "train")
    recs = records(tmp_path / "o")
    assert [r["source"] for r in recs] == [f"S1/Videos/Directions.{cam}.mp4#{f:06d}" for f in (0, 5)]
    text = (root / "metadata.xml").read_text()
    f, c = np.array(re.search(r"<w0>\[(.*?)\]</w0>", text, re.S).group(1).split(), float)[264:268].reshape(2, 2)
    sx, sy = size[1] / RELEASE_HW[cam][1], size[0] / RELEASE_HW[cam][0]
    for rec in recs:
        assert tuple(rec["image_size"]) == size
        np.testing.assert_allclose(rec["K"], [[f[0] * sx, 0, c[0] * sx], [0, f[1] * sy, c[1] * sy], [0, 0, 1]],
                                   rtol=1e-12)
        _, d2 = raw_joints(root, rec["source"])
        np.testing.assert_allclose(rec["joints2d"][0, :, :2], d2 * [sx, sy], atol=1e-4)
        body, mesh = body_pixels(rec["image"]), rec["instance"] == 1  # measured: 1.0 and 0.81-0.87 (the rim)
        assert (body & mesh).sum() > 0.97 * body.sum() and (body & mesh).sum() > 0.7 * mesh.sum(), \
            "the mesh drawn from the labels is not on the body in the frame"
    rows = read_ledger(tmp_path / "o" / "rejects.jsonl")
    assert {(r["source"], r["reason"]) for r in rows} == {(f"S1/Videos/Discussion.{cam}.mp4#{f:06d}", "frame_size")
                                                           for f in (0, 5)}
    assert all("decodes to 240x160" in r["message"] and "1000x1002" in r["message"] for r in rows)

def test_video_reader(sample, tmp_path):
    video = sample / "S1/Videos/Walking.54138969.mp4"
    assert frame_count(video) == 12
    got = list(read_frames(video, [10, 0, 5, 5, 40]))
    assert [i for i, _ in got] == [0, 5, 10]
    assert got[0][1].shape == (162, 160, 3) and got[0][1].dtype == np.uint8
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 100)
    for call in (lambda: frame_count(bad), lambda: list(read_frames(bad, [0])),
                 lambda: frame_count(tmp_path / "none.mp4")):
        with pytest.raises(VideoError) as e:
            call()
        assert str(bad.parent) in str(e.value)


def test_parts_merge_to_the_full_run(sample, neural, tmp_path):
    assert convert(sample, tmp_path / "p", "--split", "train", "--part", "0/2") == {}  # the other part is missing
    convert(sample, tmp_path / "p", "--split", "train", "--part", "1/2")
    a, b = read_manifest(tmp_path / "p"), read_manifest(neural)
    assert a["totals"] == b["totals"] and a["ledger_sha256"] == b["ledger_sha256"]


def test_protocol_2_keeps_the_frontal_camera(sample, tmp_path):
    units = h36m.list_units(str(sample), "test", h36m.split_cameras(2, None))
    assert units == [("S9", "Directions", "60457274")]
    with pytest.raises(ValueError, match="--cameras"):
        h36m.split_cameras(1, "123")


def test_pmmd_prepare_h36m_sample_cli(tmp_path, capsys):
    from pmmd.cli.prepare import main

    assert main(["h36m", "--sample", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "24 of 24 person-frames written" in out and "stand-in" in out
    m = read_manifest(tmp_path)
    assert m["body_model"]["standin"] and m["options"]["sample"] and m["options"]["smpl_fits"] == "neuralannot"
    assert sorted(p.suffix for p in (tmp_path / "h36m_sample_data/S1/Videos").iterdir()) == [".mp4"] * 8
    assert m["selfcheck"]["joints3d_error_m"]["max"] < 1e-5


def test_a_broken_neuralannot_file_rejects_its_frames_as_bad_fit(sample, tmp_path):
    root, fits = root_with_own_fits(sample, tmp_path)
    (fits / "Human36M_subject9_SMPL_NeuralAnnot.json").write_text('{"2": {"0": {"smpl_param"')  # truncated
    (fits / "Human36M_subject9_camera.json").symlink_to(sample / "fits/neuralannot/Human36M_subject9_camera.json")
    m = convert(root, tmp_path / "o", "--split", "test")
    rows = read_ledger(tmp_path / "o" / "rejects.jsonl")
    assert rows and {r["reason"] for r in rows} == {"bad_fit"}, {r["reason"] for r in rows}
    assert m["totals"]["persons_written"] == 0
