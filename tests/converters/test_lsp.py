"""pmmd-prepare lsp / lspet on the built-in samples: joints.mat axis orders, MATLAB's 1-based coordinates, the
1000 / 1000 split, EFT fits on HR-LSPET. References from the raw files (scipy.io.loadmat)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import scipy.io

from pmmd.body import standin_dir
from pmmd.converters import load_arguments
from pmmd.converters.lsp import command as lsp
from pmmd.converters.lsp import reader as lsp_reader
from pmmd.converters.lsp.sample import write_sample
from pmmd.converters.lspet import command as lspet
from pmmd.shards import ShardDataset, read_manifest


def convert(module, paths, out):
    ap = argparse.ArgumentParser()
    load_arguments(module.__name__.split('.')[-2]).add_arguments(ap)
    argv = ["--root", str(paths["root"]), "--split", "train", "--out", str(out), "--no-progress"]
    args = ap.parse_args(argv + (["--eft", str(paths["eft"])] if paths["eft"] else []))
    args.smpl_dir = str(standin_dir())
    lsp.prepare.cache_clear()
    assert module.run(args) == 0
    return read_manifest(out)


@pytest.fixture(scope="session")
def samples(tmp_path_factory):
    base = tmp_path_factory.mktemp("lsp")
    return {"lsp": write_sample(base / "lsp", lsp_reader.LSP), "lspet": write_sample(base / "lspet", lsp_reader.LSPET)}


def raw_joints(paths, name, rows: int = 2) -> np.ndarray:
    """(N, 14, rows) MATLAB x, y (and the flag with rows=3) indexed as SPIN does: LSP joints[:2, :, i].T, HR-LSPET
    joints[:, :2, i]."""
    j = scipy.io.loadmat(paths["joints"])["joints"]
    if name == "lsp":
        assert j.shape[:2] == (3, 14)
        return np.stack([j[:rows, :, i].T for i in range(j.shape[2])])
    assert j.shape[:2] == (14, 3)
    return np.stack([j[:, :rows, i] for i in range(j.shape[2])])


def annotated(paths, name) -> np.ndarray:
    """(N, 14) bool: the joint is annotated, by the release's own polarity read from the raw file: every LSP joint
    (flag 1 = occluded but annotated), HR-LSPET's where the flag is 1 (0 = missing)."""
    flag = raw_joints(paths, name, 3)[..., 2]
    return np.ones(flag.shape, bool) if name == "lsp" else flag == 1


@pytest.mark.parametrize("name", ["lsp", "lspet"])
def test_one_based_joints_are_corrected_and_every_image_kept(samples, tmp_path, monkeypatch, name):
    paths = samples[name]
    module = lsp if name == "lsp" else lspet
    m = convert(module, paths, tmp_path / "out")
    ref = raw_joints(paths, name)
    assert m["totals"]["persons_written"] == m["totals"]["persons_seen"] == len(ref)
    ds = ShardDataset(str(tmp_path / "out"))
    for i in range(len(ds)):
        r = ds[i]
        k = int(r["person_id"][0])
        ok = annotated(paths, name)[k]
        assert np.allclose(r["joints2d"][0][ok, :2], ref[k][ok] - 1 + 0.5)  # MATLAB pixel (1, 1) -> pmmd (0.5, 0.5)
    if name == "lspet":
        assert r["source"].endswith(".png") and m["joints2d_format"] == "lsp14"
        assert sum(bool(ds[i]["has_smpl"][0]) for i in range(len(ds))) == 2  # the two EFT fits
        assert m["selfcheck"]["reproj_error_px"]["median"] < 1.5
    monkeypatch.setattr(lsp_reader, "MATLAB_TO_PMMD", 0.5)  # read as 0-based pixel indices: one pixel off
    convert(module, paths, tmp_path / "zero_based")
    wrong = ShardDataset(str(tmp_path / "zero_based"))[0]
    assert np.allclose(wrong["joints2d"][0][:, :2] - 1, ref[int(wrong["person_id"][0])] - 0.5)


@pytest.mark.parametrize("name", ["lsp", "lspet"])
def test_visibility_flags_follow_each_release(samples, tmp_path, name):
    """LSP's flag 1 is an occluded joint that was annotated (a keypoint); HR-LSPET's flag 0 is a missing joint at
    placeholder coordinates: no keypoint, outside the box."""
    paths = samples[name]
    flag = raw_joints(paths, name, 3)[..., 2]
    if name == "lsp":
        assert (flag == 1).any() and (flag == 0).any()  # the fixture holds both kinds
    else:
        missing = flag == 0
        assert missing.any() and (raw_joints(paths, name)[missing] <= 0).any(-1).all()  # placeholders
    convert(lsp if name == "lsp" else lspet, paths, tmp_path / "out")
    ds = ShardDataset(str(tmp_path / "out"))
    ok = annotated(paths, name)
    for i in range(len(ds)):
        r = ds[i]
        k = int(r["person_id"][0])
        j2 = r["joints2d"][0]
        assert np.array_equal(j2[:, 2] > 0, ok[k])
        assert (j2[~ok[k]] == 0).all()
        if not r["has_smpl"][0]:  # a 2D-only person's box is its annotated joints' box grown by 10 %
            xy = j2[ok[k], :2]
            lo, hi = xy.min(0), xy.max(0)
            m = 0.1 * float((hi - lo).max())
            assert np.allclose(r["bbox_body"][0], np.concatenate([lo - m, hi + m]), atol=1e-3)
            if name == "lspet":
                assert r["bbox_body"][0][0] > 1 and r["bbox_body"][0][1] > 1  # no placeholder stretched it


def test_hr_lspet_missing_joints_are_not_keypoints():
    """The reader alone: the same MATLAB joints read in each polarity."""
    mat = np.array([[10.0, 20.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 30.0, 0.0]] + [[5.0, 5.0, 1.0]] * 11)
    lspet_j = lsp_reader.joints2d(mat, lsp_reader.LSPET)
    assert lspet_j[:3, 2].tolist() == [1.0, 0.0, 0.0] and (lspet_j[1:3] == 0).all()
    assert np.allclose(lspet_j[0, :2], [9.5, 19.5])
    lsp_j = lsp_reader.joints2d(mat, lsp_reader.LSP)  # LSP: the flag says occluded, the joint is annotated
    assert (lsp_j[:, 2] == 1).all() and np.allclose(lsp_j[2, :2], [-1.5, 29.5])


def test_lsp_split_is_the_first_and_second_thousand():
    assert lsp_reader.split_range(lsp_reader.LSP, "train", 2000) == range(0, 1000)
    assert lsp_reader.split_range(lsp_reader.LSP, "test", 2000) == range(1000, 2000)
    assert lsp_reader.split_range(lsp_reader.LSPET, "train", 10000) == range(0, 10000)
    assert lsp_reader.image_path(lsp_reader.LSP, 0) == "images/im0001.jpg"
    assert lsp_reader.image_path(lsp_reader.LSPET, 9999) == "im10000.png"


def test_a_wrong_axis_order_is_refused(samples, tmp_path):
    j = scipy.io.loadmat(samples["lsp"]["joints"])["joints"]
    scipy.io.savemat(tmp_path / "joints.mat", {"joints": j.transpose(1, 0, 2)})
    with pytest.raises(ValueError, match=r"LSP stores \(3, 14, 'N'\)"):
        lsp_reader.load_joints(tmp_path / "joints.mat", lsp_reader.LSP)


@pytest.mark.parametrize("kind", ["empty", "v7.3"])
@pytest.mark.parametrize("layout", ["lsp", "lspet"])
def test_an_empty_or_v73_joints_mat_is_a_one_line_error(layout, kind, tmp_path, capsys):
    import h5py

    from pmmd.cli.prepare import main

    root = write_sample(tmp_path / layout, getattr(lsp_reader, layout.upper()))["root"]
    mat = root / "joints.mat"
    if kind == "empty":
        mat.write_bytes(b"")
    else:  # what MATLAB's save -v7.3 writes: a 512-byte text header, then HDF5
        mat.unlink()
        with h5py.File(mat, "w", userblock_size=512) as h:
            h["joints"] = np.zeros((10, 14, 3))
        with open(mat, "r+b") as f:
            f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00 .".ljust(116) + bytes(8) + b"\x00\x02IM")
    rc = main([layout, "--root", str(root), "--split", "train", "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "joints.mat" in err[0], err
    assert ("0 bytes" if kind == "empty" else "MAT v7.3") in err[0]
    assert "Traceback" not in err[0]
