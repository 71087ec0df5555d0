import os
import pickle
import shutil
import sys
import types

import numpy as np
import pytest
import scipy.sparse
import torch

from pmmd.body import (BodyModelError, UnsafePickleError, find_model_file, load_body_model,
                       load_model_pickle, read_model_file, standin_dir)
from pmmd.body import standin as S
from pmmd.body.files import candidate_names

OFFICIAL = {"neutral": "basicModel_neutral_lbs_10_207_0_v1.0.0.pkl", "female": "basicModel_f_lbs_10_207_0_v1.0.0.pkl",
            "male": "basicmodel_m_lbs_10_207_0_v1.0.0.pkl"}


def _random_params(n, seed, kid=True):
    g = torch.Generator().manual_seed(seed)
    betas = torch.randn(n, 11, generator=g)
    betas[:, 10] = torch.rand(n, generator=g) if kid else 0
    return dict(betas=betas, global_orient=torch.randn(n, 3, generator=g), body_pose=0.3 * torch.randn(n, 69, generator=g),
                transl=torch.randn(n, 3, generator=g))


def _chumpy_pickle(arrays: dict) -> bytes:
    """Pickle ``arrays`` the way official SMPL files are: dense values wrapped in chumpy.ch.Ch objects."""
    chumpy = types.ModuleType("chumpy")
    ch = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = x

        def __getstate__(self):
            return {"x": self.x, "_dirty_vars": set(), "_itr": None}

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    ch.Ch = Ch
    chumpy.ch = ch
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = chumpy, ch
    try:
        wrapped = {k: (Ch(v) if k in ("v_template", "shapedirs", "posedirs", "weights") else v) for k, v in arrays.items()}
        data = pickle.dumps(wrapped, protocol=2)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]
    assert b"chumpy.ch" in data
    return data


def test_chumpy_pickle_loads_without_chumpy(tmp_path):
    arrays = {k: v for k, v in S.standin_arrays("neutral").items() if k != "pmmd_standin"}
    data = _chumpy_pickle(arrays)
    data = data.replace(b"scipy.sparse._csc\n", b"scipy.sparse.csc\n")  # the old module path of SMPL v1.0 files
    assert b"scipy.sparse.csc\n" in data
    with pytest.raises(ModuleNotFoundError):
        pickle.loads(data)  # plain pickle needs chumpy
    loaded = load_model_pickle(data)
    for k in ("v_template", "shapedirs", "posedirs", "weights", "f", "kintree_table"):
        np.testing.assert_array_equal(loaded[k], arrays[k])
    assert scipy.sparse.issparse(loaded["J_regressor"])
    np.testing.assert_array_equal(loaded["J_regressor"].toarray(), arrays["J_regressor"].toarray())
    # and through the file layer + smplx
    (tmp_path / OFFICIAL["neutral"]).write_bytes(data)
    bm = load_body_model(tmp_path, "neutral")
    ref = load_body_model(standin_dir(), "neutral")
    p = _random_params(2, 0, kid=False)
    assert torch.allclose(bm(**p)["vertices"], ref(**p)["vertices"])


class _Evil:
    def __init__(self, cmd):
        self.cmd = cmd

    def __reduce__(self):
        return (os.system, (self.cmd,))


def test_malicious_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"
    data = pickle.dumps({"v_template": _Evil(f"touch {marker}")}, protocol=2)
    with pytest.raises(UnsafePickleError, match="refusing"):
        load_model_pickle(data)
    assert not marker.exists()
    evil = pickle.dumps({"x": eval}, protocol=2)
    with pytest.raises(UnsafePickleError):
        load_model_pickle(evil)
    (tmp_path / "SMPL_NEUTRAL.pkl").write_bytes(data)
    with pytest.raises(BodyModelError, match="refusing"):
        load_body_model(tmp_path)
    assert not marker.exists()


def test_official_names_and_smpl_subfolder_are_found(tmp_path):
    src = standin_dir()
    (tmp_path / "smpl").mkdir()
    for gender, name in OFFICIAL.items():
        shutil.copy(src / S.FILE_NAMES[gender], tmp_path / "smpl" / name)
    for gender, name in OFFICIAL.items():
        assert find_model_file(tmp_path, gender).name == name
        assert load_body_model(tmp_path, gender).identity["standin"]
    # smplx layout beats the official names when both exist
    shutil.copy(src / "SMPL_MALE.pkl", tmp_path / "SMPL_MALE.pkl")
    assert find_model_file(tmp_path, "male") == tmp_path / "SMPL_MALE.pkl"


def test_missing_model_gives_a_clear_error(tmp_path, monkeypatch):
    with pytest.raises(BodyModelError) as e:
        find_model_file(tmp_path, "female")
    msg = str(e.value)
    for name in candidate_names("female"):
        assert name in msg
    assert str(tmp_path) in msg and "smpl.is.tue.mpg.de" in msg and "--smpl-dir" in msg
    monkeypatch.delenv("PMMD_SMPL_DIR", raising=False)
    with pytest.raises(BodyModelError, match="PMMD_SMPL_DIR"):
        load_body_model(None)


def test_broken_model_names_the_problem(tmp_path):
    arrays = dict(S.standin_arrays("neutral"))
    del arrays["weights"]
    arrays["f"] = arrays["f"][:100]
    (tmp_path / "SMPL_NEUTRAL.pkl").write_bytes(pickle.dumps(arrays, protocol=2))
    with pytest.raises(BodyModelError, match="missing key 'weights'.*'f' has shape"):
        load_body_model(tmp_path)
    (tmp_path / "SMPL_NEUTRAL.pkl").write_bytes(b"not a pickle")
    with pytest.raises(BodyModelError, match="cannot read"):
        load_body_model(tmp_path)


def test_standin_has_smpl_shapes_and_loads_through_smplx(tmp_path, standin_model):
    import smplx

    a = S.standin_arrays("neutral")
    assert a["v_template"].shape == (6890, 3) and a["f"].shape == (13776, 3)
    assert a["shapedirs"].shape == (6890, 3, 10) and a["posedirs"].shape == (6890, 3, 207)
    assert a["weights"].shape == (6890, 24) and a["kintree_table"].shape == (2, 24)
    assert scipy.sparse.issparse(a["J_regressor"]) and a["J_regressor"].shape == (24, 6890)
    np.testing.assert_allclose(a["weights"].sum(1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(a["J_regressor"].sum(1)).ravel(), 1.0, atol=1e-9)
    assert "NOT SMPL" in a["pmmd_standin"]["name"]
    S.write_standin(tmp_path / "smpl")
    m = smplx.create(str(tmp_path), model_type="smpl", gender="neutral")  # smplx's own loader, no pmmd code
    p = _random_params(3, 1, kid=False)
    ours = load_body_model(tmp_path, "neutral")(**p)
    theirs = m(betas=p["betas"][:, :10], global_orient=p["global_orient"], body_pose=p["body_pose"], transl=p["transl"])
    assert torch.allclose(ours["vertices"], theirs.vertices, atol=1e-6)
    assert ours["joints"].shape == (3, 45, 3)
    assert standin_model.identity["standin"] and "NOT SMPL" in standin_model.identity["name"]


def test_standin_is_a_plausible_closed_human():
    import trimesh

    m = S._neutral_mesh()
    mesh = trimesh.Trimesh(m["v"], m["faces"], process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.euler_number == 2 and mesh.volume > 0
    lo, hi = m["v"].min(0), m["v"].max(0)
    assert 1.6 < hi[1] - lo[1] < 1.85 and 1.5 < hi[0] - lo[0] < 1.9  # stature and T-pose arm span
    j = S.standin_arrays("neutral")["J"]
    assert j[15, 1] > j[12, 1] > j[9, 1] > j[6, 1] > j[3, 1] > j[0, 1] > j[1, 1] > j[4, 1] > j[7, 1]
    assert j[1, 0] > 0 > j[2, 0] and j[16, 0] > j[13, 0] > 0 and j[20, 0] > j[18, 0] > j[16, 0]
    v = m["v"]
    ids = S.LANDMARK_IDS
    assert v[ids["nose"], 2] > v[ids["leye"], 2] - 0.03 and v[ids["nose"], 1] > j[15, 1]
    assert v[ids["leye"], 0] > 0 > v[ids["reye"], 0] and v[ids["lear"], 0] > 0.05 > -0.05 > v[ids["rear"], 0]
    for side, sx in (("L", 1), ("R", -1)):
        for toe in ("BigToe", "SmallToe"):
            assert v[ids[side + toe], 1] < j[7 if sx > 0 else 8, 1] and v[ids[side + toe], 2] > 0.08
        assert v[ids[side + "Heel"], 2] < v[ids[side + "BigToe"], 2] - 0.1
    for side, sx in (("l", 1), ("r", -1)):
        for f in ("thumb", "index", "middle", "ring", "pinky"):
            assert v[ids[side + f], 0] * sx > j[22, 0]
    # gendered templates differ plausibly
    male, female = (S.standin_arrays(g)["v_template"] for g in ("male", "female"))
    assert np.ptp(male[:, 1]) - np.ptp(female[:, 1]) > 0.05


def test_shape_directions_change_height_and_girth(standin_model):
    z = torch.zeros(1, 69)
    heights, widths = [], []
    for b0 in (-2.0, 0.0, 2.0):
        betas = torch.zeros(1, 11)
        betas[0, 0] = b0
        v = standin_model(betas=betas, global_orient=torch.zeros(1, 3), body_pose=z)["vertices"][0]
        heights.append(float(v[:, 1].max() - v[:, 1].min()))
        betas = torch.zeros(1, 11)
        betas[0, 1] = b0
        v = standin_model(betas=betas, global_orient=torch.zeros(1, 3), body_pose=z)["vertices"][0]
        widths.append(float(v[:, 2].max() - v[:, 2].min()))
    assert heights[0] + 0.05 < heights[1] < heights[2] - 0.05 and heights[2] - heights[0] < 0.4
    assert widths[0] < widths[1] < widths[2]


def test_kid_template_semantics_match_smplx(standin_model):
    kid = S.standin_kid_template()
    zero = dict(global_orient=torch.zeros(1, 3), body_pose=torch.zeros(1, 69))
    betas = torch.zeros(1, 11)
    adult = standin_model(betas=betas, **zero)["vertices"][0].double()
    np.testing.assert_allclose(adult.numpy(), S.standin_arrays("neutral")["v_template"], atol=1e-5)
    betas[0, 10] = 1.0
    child = standin_model(betas=betas, **zero)["vertices"][0].double().numpy()
    np.testing.assert_allclose(child, kid - kid.mean(0), atol=1e-5)  # mean-centred SMIL template at beta_11 = 1
    assert np.ptp(child[:, 1]) < 1.25
    adult_only = load_body_model(standin_dir(), "neutral", kid_template=None)
    assert adult_only.num_betas == 10 and standin_model.num_betas == 11
    with pytest.raises(BodyModelError, match="kid template"):
        adult_only(betas=betas, **zero)
    # an 11-beta adult (betas[10] == 0) is fine on the adult-only model
    np.testing.assert_allclose(adult_only(betas=torch.zeros(1, 11), **zero)["vertices"][0].numpy(), adult.numpy(), atol=1e-6)


def test_rest_pelvis_is_smplx_joint_zero(standin_model):
    p = _random_params(5, 3)
    out = standin_model(**p)
    assert torch.allclose(out["joints"][:, 0], out["pelvis"], atol=1e-6)
    rest = standin_model(betas=p["betas"], global_orient=torch.zeros(5, 3), body_pose=torch.zeros(5, 69))
    assert torch.allclose(rest["joints"][:, 0], standin_model.rest_pelvis(p["betas"]), atol=1e-6)


def test_convert_to_npz_gives_the_same_model(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / OFFICIAL["male"]).write_bytes(_chumpy_pickle({k: v for k, v in S.standin_arrays("male").items()
                                                        if k != "pmmd_standin"}))
    from pmmd.cli.smpl import main

    assert main(["convert", "--smpl-dir", str(src), "--out", str(tmp_path / "out")]) == 0
    npz = tmp_path / "out" / "SMPL_MALE.npz"
    with np.load(npz, allow_pickle=False) as z:
        assert z["J_regressor"].shape == (24, 6890)
    assert read_model_file(npz)["v_template"].shape == (6890, 3)
    p = _random_params(2, 4, kid=False)
    a = load_body_model(src, "male")(**p)["vertices"]
    b = load_body_model(tmp_path / "out", "male")(**p)["vertices"]
    assert find_model_file(tmp_path / "out", "male").suffix == ".npz"
    assert torch.allclose(a, b, atol=1e-6)
