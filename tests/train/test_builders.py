"""A recipe names its model builder; nothing a recipe says is imported or called (pmmd.train.build.BUILDERS)."""

from __future__ import annotations

import pytest
import yaml

from pmmd.cli.train import main
from pmmd.train import ConfigError
from pmmd.train.build import model_builder, register_builder
from pmmd.model import build_model

from tests.helpers import train as H


@pytest.mark.parametrize("name", ["subprocess:run", "os:system", "builtins:exec", "tests.helpers.train:build_tiny"])
def test_a_recipe_cannot_make_pmmd_import_or_call_a_name(name, tmp_path, capsys, agora_sample, pw3d_sample):
    marker = tmp_path / "ran"
    recipe = tmp_path / "r.yaml"
    recipe.write_text(yaml.safe_dump(H.recipe(model_builder=name, model=["touch", str(marker)])))
    rc = main([str(recipe), "--data", f"agora={agora_sample}", "--data", f"3dpw={pw3d_sample}",
               "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not a registered model builder" in err[0], err
    assert not marker.exists()


def test_builders_are_looked_up_by_name():
    assert model_builder({"model_builder": "pmmd"}) is build_model
    assert model_builder({"model_builder": "pmmd.model:build_model"}) is build_model  # run folders written before
    assert model_builder({"model_builder": "tiny"}) is H.build_tiny  # registered by tests.helpers.train
    with pytest.raises(ConfigError, match="known: .*pmmd.*tiny"):
        model_builder({"model_builder": "nope"})
    with pytest.raises(ValueError, match="already registered"):
        register_builder("pmmd", H.build_tiny)
