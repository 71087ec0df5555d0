import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_commands_verbatim():
    blocks = re.findall(r"```bash\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
    install, tests = blocks[0].strip(), blocks[1].strip()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert install in ci and tests in ci
    assert "pmmd-prepare agora --sample" in install and "pytest" in tests


def test_console_scripts_exist():
    import importlib
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name


def test_dependencies_are_ranges_and_constraints_pin_a_tested_point_inside_them():
    """pyproject.toml: ranges (a library must not replace a training environment's torch); constraints.txt: the
    exact tested set, used by the README's install command (hence CI)."""
    import tomllib

    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["test"]]
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    for r in reqs:
        ops = {s.operator for s in r.specifier}
        assert ">=" in ops and "==" not in ops, f"{r}: give a range with a lower bound, not a pin"
        key = re.sub(r"[-_.]+", "-", r.name).lower()
        assert key in pins, f"constraints.txt lacks {r.name}"
        assert r.specifier.contains(pins[key]), f"constraints.txt pins {r.name}=={pins[key]} outside {r.specifier}"
    install = re.findall(r"```bash\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)[0]
    assert "pip install -c constraints.txt" in install


def test_readme_posing_example_runs_and_smplx_agrees(agora_sample, tmp_path, monkeypatch):
    """The README's Python block that poses a batch's 11 betas with pmmd.body and with smplx (age='kid')."""
    block = next(b for b in re.findall(r"```python\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
                 if "smplx.create" in b)
    (tmp_path / "sample_out").symlink_to(agora_sample)
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(block, "README.md", "exec"), ns)
    assert ns["verts"].shape == (len(ns["t"]["boxes"]), 6890, 3) and ns["t"]["betas"].shape[1] == 11
    assert float((ns["verts"] - ns["same"]).abs().max()) < 1e-5


def test_tests_and_code_read_no_files_outside_the_repository():
    """Test data lives in tests/fixtures (its README.md): a user's clone has no shared folder beside it. Flags
    '../shared', 'shared/data' and a folder 'shared' joined to anything but a test's tmp folder."""
    refs = re.compile(r"\.\./shared\b|\bshared/data\b|(?P<base>[\w.()\[\]]+)\s*/\s*[\"']shared[\"']")
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
             for folder in ("tests", "pmmd") for p in sorted((ROOT / folder).rglob("*.py"))
             if p != Path(__file__).resolve()
             for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if any(not (m["base"] or "").startswith("tmp") for m in refs.finditer(line))]
    assert not found, found
    missing = [name for name in ("agora-like-dataframe-pandas-1.5.3.pkl", "schema3-shard-00000.h5")
               if name not in (ROOT / "tests" / "fixtures" / "README.md").read_text()]
    assert not missing, f"tests/fixtures/README.md does not describe {missing}"


@pytest.mark.slow
def test_readme_torchvision_example_trains_mask_rcnn_on_a_batch(agora_sample, tmp_path, monkeypatch):
    """The README's torchvision block: torchvision's own Mask R-CNN (ResNet-50 FPN, random weights) computes every
    loss on a collated batch once the uint8 images are converted to floats in [0, 1]."""
    import torch

    block = next(b for b in re.findall(r"```python\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
                 if "maskrcnn_resnet50_fpn" in b)
    (tmp_path / "sample_out").symlink_to(agora_sample)
    monkeypatch.chdir(tmp_path)
    torch.manual_seed(0)
    ns: dict = {}
    exec(compile(block, "README.md", "exec"), ns)
    assert ns["images"].dtype == torch.uint8  # what collate gives: the conversion is the example's
    for k in ("loss_classifier", "loss_box_reg", "loss_mask", "loss_objectness", "loss_rpn_box_reg"):
        assert torch.isfinite(ns["losses"][k]) and ns["losses"][k] > 0, (k, ns["losses"])
