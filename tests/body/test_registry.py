"""The process's body models (pmmd.body.registry): one object per folder, gender and kid template across every
part of pmmd that poses bodies, not served stale when a file changes, and the SMPL folder passed explicitly."""

import ast
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pmmd.augment import BodyModels
from pmmd.body import registry, standin_dir
from pmmd.body.files import read_model_file
from pmmd.converters.posing import cached_body_model
from pmmd.evaluate.bodies import Bodies
from pmmd.model.bodies import ModelBodies
from pmmd.train.build import build

PMMD = Path(__file__).resolve().parents[2] / "pmmd"


def smpl_folder(path: Path) -> Path:
    """A folder in the real SMPL release's format (``.npz`` without pmmd's stand-in mark, official names) holding
    the stand-in's arrays, and the kid template beside them."""
    path.mkdir(parents=True, exist_ok=True)
    names = {"neutral": "basicmodel_neutral_lbs_10_207_0_v1.1.0.npz", "male": "basicmodel_m_lbs_10_207_0_v1.1.0.npz",
             "female": "basicmodel_f_lbs_10_207_0_v1.1.0.npz"}
    for gender, name in names.items():
        arrays = read_model_file(standin_dir() / f"SMPL_{gender.upper()}.pkl")
        np.savez(path / name, **{k: np.asarray(v.toarray() if hasattr(v, "toarray") else v)
                                 for k, v in arrays.items() if k != "pmmd_standin"})
    shutil.copy2(standin_dir() / "smpl_kid_template.npy", path / "smpl_kid_template.npy")
    return path


@pytest.fixture(scope="module")
def smpl_dir(tmp_path_factory) -> Path:
    return smpl_folder(tmp_path_factory.mktemp("smpl"))


@pytest.mark.parametrize("kind", ["standin", "smpl"])
def test_one_object_per_key_across_every_entry_point(kind, smpl_dir):
    standin = kind == "standin"
    folder = standin_dir() if standin else smpl_dir
    spec = {"standin": True} if standin else {"smpl_dir": str(smpl_dir)}
    for gender in ("neutral", "male", "female"):
        m = cached_body_model(folder, gender, kid_template=True)  # the converters'
        assert m.num_betas == 11 and m.identity["standin"] == standin and m.identity["gender"] == gender
        assert BodyModels({"standin": standin}, None if standin else smpl_dir).get(gender) is m  # the loaders'
        assert Bodies(None if standin else str(smpl_dir), standin=standin).model(gender) is m  # the evaluator's
        assert ModelBodies(spec).gendered(gender) is m  # the model's GT
        assert cached_body_model(folder / ".." / folder.name, gender, folder / "smpl_kid_template.npy") is m
    adult = ModelBodies(spec).neutral(torch.device("cpu"))  # the model's predictions: neutral, adults only
    assert adult.num_betas == 10 and adult is cached_body_model(folder, "neutral") is registry.body_model(
        folder, "neutral", False)
    assert adult is not cached_body_model(folder, "neutral", kid_template=True)


def test_a_model_folder_without_a_kid_template_gives_adults(smpl_dir, tmp_path):
    adults = tmp_path / "adults"
    shutil.copytree(smpl_dir, adults)
    (adults / "smpl_kid_template.npy").unlink()
    m = BodyModels({"standin": False}, adults).get("male")
    assert m.num_betas == 10 and m is cached_body_model(adults, "male")


def test_a_changed_file_is_not_served_stale(smpl_dir, tmp_path):
    folder = tmp_path / "smpl"
    shutil.copytree(smpl_dir, folder)
    path = folder / "basicmodel_neutral_lbs_10_207_0_v1.1.0.npz"
    first = registry.gendered_model(folder, "neutral")
    assert registry.gendered_model(folder, "neutral") is first
    time.sleep(0.05)  # past the file system's timestamp granularity
    path.write_bytes(path.read_bytes())  # the same bytes written again: the same model
    assert registry.gendered_model(folder, "neutral") is first
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["v_template"] = arrays["v_template"] + 1e-3  # another model file under the same name
    time.sleep(0.05)  # past the file system's timestamp granularity
    np.savez(path, **arrays)
    second = registry.gendered_model(folder, "neutral")
    assert second is not first and second.identity["sha256"] != first.identity["sha256"]
    assert torch.allclose(second.smpl.v_template, first.smpl.v_template + 1e-3)
    assert BodyModels({"standin": False}, folder).get("neutral") is second
    kid = folder / "smpl_kid_template.npy"
    np.save(kid, np.load(kid) + 1e-3)  # a changed kid template: another model too
    assert registry.gendered_model(folder, "neutral") is not second


@pytest.mark.parametrize("kind", ["standin", "smpl"])
def test_cpu_pose_and_torch_forward_of_one_object_agree(kind, smpl_dir):
    m = registry.gendered_model(smpl_dir, "female", standin=kind == "standin")
    rng = np.random.default_rng(0)
    n = 5
    betas = rng.normal(size=(n, 11)).astype(np.float32)
    betas[:2, 10] = 0  # adults and kids
    go = rng.normal(scale=0.5, size=(n, 3)).astype(np.float32)
    bp = rng.normal(scale=0.3, size=(n, 69)).astype(np.float32)
    tr = rng.normal(size=(n, 3)).astype(np.float32) + [0, 0, 5]
    cpu = m.pose(betas, go, bp, tr)
    with torch.no_grad():
        ref = m.on("cpu")(betas, go, bp, tr)
    assert m.on("cpu") is m
    for k in ("vertices", "joints", "pelvis"):
        np.testing.assert_allclose(cpu[k], ref[k].numpy(), rtol=0, atol=2e-6, err_msg=k)


def test_the_torch_forward_on_another_device_is_a_copy_kept_on_the_object():
    m = registry.gendered_model(None, "neutral", standin=True)
    other = m.on("meta")  # any device but the CPU: no GPU needed
    assert other is m.on(torch.device("meta")) and other is not m
    assert other._j0_template.device.type == "meta" and m._j0_template.device.type == "cpu"
    out = m.pose(np.zeros((1, 11)), np.zeros((1, 3)), np.zeros((1, 69)))  # the CPU object still poses
    assert out["vertices"].shape == (1, 6890, 3)
    m.forget_devices()
    assert m.on("meta") is not other


def test_the_model_takes_the_folder_it_is_given(smpl_dir, tmp_path, monkeypatch):
    from pmmd.train.config import load_recipe

    assert ModelBodies({"smpl_dir": str(tmp_path / "gone")}, smpl_dir).smpl_dir == smpl_dir
    assert ModelBodies({"smpl_dir": str(smpl_dir)}, tmp_path).smpl_dir == str(smpl_dir)  # the config's, where here
    monkeypatch.delenv("PMMD_SMPL_DIR", raising=False)
    model, _ = build(load_recipe("train_tiny", []), smpl_dir)  # as pmmd-train builds it
    assert isinstance(model.bodies, ModelBodies) and model.bodies.smpl_dir == smpl_dir
    assert "PMMD_SMPL_DIR" not in os.environ


# --------------------------------------------------------------- only pmmd.runtime writes the environment
#: the one module that writes the process environment (pmmd.runtime), and the variables it may set: those of
#: libraries that read nothing else, each only where unset (setdefault: a user's value wins). No variable of
#: pmmd's own (PMMD_*) is ever written; numba's cache folder is set through numba's config, not its variable.
RUNTIME = "runtime.py"
LIBRARY_SETTINGS = {
    "OMP_WAIT_POLICY",  # OpenMP runtime, read once when torch / open3d load it
    "PYOPENGL_PLATFORM",  # PyOpenGL's platform, read when it is imported
    "CUBLAS_WORKSPACE_CONFIG",  # cuBLAS's deterministic workspace
    "OPENCV_FFMPEG_LOGLEVEL",  # OpenCV's FFmpeg backend, read on its first open
}


def _is_environ(node: ast.AST) -> bool:
    return isinstance(node, ast.Attribute) and node.attr == "environ" and isinstance(node.value, ast.Name) \
        and node.value.id == "os"


def _name(node: ast.AST | None) -> str:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else "?"


def environment_writes(root: Path = PMMD) -> list[tuple[str, int, str, str]]:
    """(file relative to ``root``, line, variable or '?', how) of every write to the process environment under
    ``root``: ``os.environ[...] =`` / ``+=`` (how ``"set"``), ``del`` (``"del"``), ``os.environ.setdefault /
    update / pop / popitem / clear``, ``os.putenv``, ``os.unsetenv`` (how: the function's name)."""
    out = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, (ast.Assign, ast.Delete)):
                targets = node.targets
            elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
                targets = [node.target]
            for t in targets:
                if isinstance(t, ast.Subscript) and _is_environ(t.value):
                    out.append((rel, node.lineno, _name(t.slice), "del" if isinstance(node, ast.Delete) else "set"))
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                f = node.func
                if _is_environ(f.value) and f.attr in ("setdefault", "update", "pop", "popitem", "clear"):
                    out.append((rel, node.lineno, _name(node.args[0] if node.args else None), f.attr))
                elif isinstance(f.value, ast.Name) and f.value.id == "os" and f.attr in ("putenv", "unsetenv"):
                    out.append((rel, node.lineno, _name(node.args[0] if node.args else None), f.attr))
    return sorted(out)


def test_only_pmmd_runtime_writes_the_environment_and_only_library_settings():
    writes = environment_writes()
    assert writes, "the scan finds nothing: is it looking at pmmd/?"
    own = [w for w in writes if w[2].startswith("PMMD") or w[2] == "?"]
    assert not own, f"pmmd passes its own settings as arguments, it does not write them to os.environ: {own}"
    elsewhere = [w for w in writes if w[0] != RUNTIME]
    assert not elsewhere, f"environment writes outside pmmd/runtime.py (call a function of pmmd.runtime): {elsewhere}"
    assert {w[2] for w in writes} == LIBRARY_SETTINGS, "pmmd.runtime sets the listed library variables, only those"
    overriding = [w for w in writes if w[3] != "setdefault"]
    assert not overriding, f"a user's value always wins (os.environ.setdefault): {overriding}"
    text = "\n".join(p.read_text() for p in PMMD.rglob("*.py"))
    assert "putenv" not in text and "environ.update" not in text


def test_the_scan_sees_every_kind_of_write(tmp_path):
    (tmp_path / "a.py").write_text("import os\nos.environ['PMMD_SMPL_DIR'] = 'x'\nos.environ.setdefault('B', '1')\n"
                                   "os.putenv('C', '2')\ndel os.environ['D']\nos.environ.get('E')\n")
    assert environment_writes(tmp_path) == [("a.py", 2, "PMMD_SMPL_DIR", "set"), ("a.py", 3, "B", "setdefault"),
                                            ("a.py", 4, "C", "putenv"), ("a.py", 5, "D", "del")]
