"""Model configs (pmmd.model.config): every key of the schema has a value rule, and a value of the wrong kind or
outside its range is a one-line ModelConfigError naming the key, before any module is built."""

import re

import pytest

from pmmd.configs import read_config
from pmmd.model.config import VALUES, ModelConfigError, load_model_config


def _leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"


def test_every_schema_key_has_a_value_rule_and_the_shipped_configs_follow_them():
    keys = list(_leaves(read_config("model_pmmd")))
    sections = {k.rsplit(".", 1)[0] + ".*" for k in keys if "." in k}
    assert [k for k in keys if k not in VALUES and k.rsplit(".", 1)[0] + ".*" not in VALUES] == []
    assert [r for r in VALUES if r not in keys and r not in sections] == []  # no rule for a key that is gone
    for name in ("model_pmmd", "model_small"):
        load_model_config(name)


BAD = [("canonical_focal", 0.0), ("canonical_focal", "1000"), ("losses.j2d", -1), ("losses.j2d", float("nan")),
       ("losses.betas", True), ("smpl_head.hidden", 10 ** 7), ("smpl_head.hidden", 2.5),
       ("box_head.detections_per_img", 1001), ("rpn.anchor_sizes", [32, 64]), ("rpn.aspect_ratios", []),
       ("predict.canvas", 512), ("ablation.dense_attention", 1), ("body_model.smpl_dir", 5),
       ("backbone.trainable_layers", True), ("rpn.fg_iou", 1.5), ("smpl_head.num_betas", 11)]


@pytest.mark.parametrize("key, value", BAD, ids=[f"{k}={v!r}" for k, v in BAD])
def test_a_value_of_the_wrong_kind_or_out_of_range_is_one_line_naming_the_key(key, value):
    config: dict = {}
    *sections, last = key.split(".")
    node = config
    for s in sections:
        node = node.setdefault(s, {})
    node[last] = value
    with pytest.raises(ModelConfigError, match=rf"^model config key '{re.escape(key)}' must be .*, got ") as e:
        load_model_config(config)
    assert "\n" not in str(e.value)
