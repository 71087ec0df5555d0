"""Model configs: ``pipelines/model_pmmd.yaml`` is the schema and holds every default (each key commented); a
loaded config is that schema with the user's keys merged over it, key by key, and a key the schema lacks is a
:class:`ModelConfigError`, as is a value of the wrong kind or out of its range (:data:`VALUES`). ``base: NAME``
(``pipelines/model_small.yaml``) merges a config over another one."""

from __future__ import annotations

import copy
import difflib
import math
import os
from pathlib import Path
from typing import Any

from pmmd.configs import load_config, read_config
from pmmd.predictions import MAX_PERSONS

SCHEMA = "model_pmmd"  # the shipped config that names every key and holds its default

WIDTH = 16384  # the most channels or hidden units of one layer a config may ask for (bounds a model's size)
COUNT = 100_000  # the most anchors, proposals or RoIs per image a config may ask for
FRACTION = ("number", 0.0, 1.0)
# What each key of a model config may hold (every leaf of the schema has a rule here or under its section's
# "section.*"): ("int" | "number", lo, hi) inclusive; ("int?", lo, hi) the same or null; ("ints" | "numbers",
# length or None, lo, hi) a list; "bool"; "str"; "path" (a string or null). Names the code checks itself
# (backbone.name, backbone.norm) are strings here. Betas: at most the 10 shape components of the body models.
VALUES: dict[str, Any] = {
    "canonical_focal": ("number", 1.0, 1e5),
    "body_model.standin": "bool", "body_model.smpl_dir": "path",
    "backbone.name": "str", "backbone.norm": "str", "backbone.fpn_channels": ("int", 1, WIDTH),
    "backbone.weights": "path", "backbone.trainable_layers": ("int?", 0, 5),
    "rpn.anchor_sizes": ("ints", 5, 1, 8192),  # one per FPN level P2-P6
    "rpn.aspect_ratios": ("numbers", None, 0.01, 100.0),
    "rpn.fg_iou": FRACTION, "rpn.bg_iou": FRACTION, "rpn.batch_size_per_image": ("int", 1, COUNT),
    "rpn.positive_fraction": FRACTION, "rpn.pre_nms_top_n_train": ("int", 1, COUNT),
    "rpn.post_nms_top_n_train": ("int", 1, COUNT), "rpn.pre_nms_top_n_test": ("int", 1, COUNT),
    "rpn.post_nms_top_n_test": ("int", 1, COUNT), "rpn.nms_thresh": FRACTION, "rpn.score_thresh": FRACTION,
    "rpn.ignore_iof": FRACTION,
    "box_head.pool_size": ("int", 1, 64), "box_head.sampling_ratio": ("int", 0, 64),
    "box_head.representation": ("int", 1, WIDTH), "box_head.fg_iou": FRACTION, "box_head.bg_iou": FRACTION,
    "box_head.batch_size_per_image": ("int", 1, COUNT), "box_head.positive_fraction": FRACTION,
    "box_head.score_thresh": FRACTION, "box_head.nms_thresh": FRACTION,
    "box_head.detections_per_img": ("int", 1, MAX_PERSONS),  # at most what a prediction file may hold
    "box_head.clip_boxes": "bool", "box_head.ignore_iof": FRACTION,
    "cp_roi.output_size": ("int", 1, 64), "cp_roi.sampling_ratio": ("int", 1, 64), "cp_roi.margin": ("number", 0, 10),
    "cp_roi.canonical_scale": ("int", 1, 8192), "cp_roi.canonical_level": ("int", 1, 10),
    "smpl_head.rois_per_image": ("int", 0, COUNT), "smpl_head.mask_channels": ("int", 1, WIDTH),
    "smpl_head.mask_convs": ("int", 0, 64), "smpl_head.conv_channels": ("int", 1, WIDTH),
    "smpl_head.hidden": ("int", 1, WIDTH), "smpl_head.iterations": ("int", 1, 100),
    "smpl_head.local_dim": ("int", 1, 64), "smpl_head.dropout": FRACTION, "smpl_head.num_betas": ("int", 1, 10),
    "depth_head.channels": ("int", 1, WIDTH), "depth_head.groups": ("int", 1, WIDTH),
    "depth_head.init_depth": ("number", 1e-3, 1e3),
    "translation_head.channels": ("int", 1, WIDTH), "translation_head.hidden": ("int", 1, WIDTH),
    "translation_head.init_depth": ("number", -20.0, 20.0),
    "ablation.*": "bool",
    "losses.*": ("number", 0.0, 1e6),
    "discriminator.enabled": "bool", "discriminator.args.num_betas": ("int", 1, 10),
    "discriminator.args.embed": ("int", 1, WIDTH), "discriminator.args.hidden": ("int", 1, WIDTH),
    "predict.canvas": ("ints", 2, 1, 8192), "predict.score_thresh": FRACTION,
}


class ModelConfigError(ValueError):
    """A model config key the schema does not have, a mapping where a value belongs, or a value of the wrong kind or
    out of its range (one line, for the user)."""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _value_error(key: str, rule: Any, value: Any) -> ModelConfigError | None:
    """None if ``value`` follows ``rule`` (:data:`VALUES`), else the error naming ``key``, the rule and the value."""
    if rule == "bool":
        ok, what = isinstance(value, bool), "true or false"
    elif rule == "str":
        ok, what = isinstance(value, str), "a string"
    elif rule == "path":
        ok, what = value is None or isinstance(value, str), "a path (a string) or null"
    else:
        kind, *bounds = rule
        if kind in ("ints", "numbers"):
            length, lo, hi = bounds
            one = _is_int if kind == "ints" else _is_number
            ok = isinstance(value, list) and (length is None or len(value) == length) and len(value) > 0 and all(
                one(v) and lo <= v <= hi for v in value)
            what = (f"a list of {length or 'one or more'} {'integers' if kind == 'ints' else 'numbers'} "
                    f"in [{lo}, {hi}]")
        else:
            lo, hi = bounds
            one = _is_int if kind in ("int", "int?") else _is_number
            ok = (value is None and kind == "int?") or (one(value) and lo <= value <= hi)
            what = f"{'an integer' if kind != 'number' else 'a number'} in [{lo}, {hi}]" + (
                " or null" if kind == "int?" else "")
    if ok:
        return None
    shown = repr(value)
    return ModelConfigError(f"model config key '{key}' must be {what}, got "
                            f"{shown if len(shown) <= 60 else shown[:57] + '...'}")


def check_values(cfg: dict[str, Any], prefix: str = "") -> None:
    """Every value of a merged model config against its rule in :data:`VALUES`: a :class:`ModelConfigError`
    naming the first dotted key whose value has the wrong kind or lies outside its range."""
    for k, v in cfg.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            check_values(v, key + ".")
            continue
        rule = VALUES.get(key, VALUES.get(f"{prefix}*"))
        if rule is None:
            raise ModelConfigError(f"model config key '{key}' has no value rule (pmmd.model.config.VALUES)")
        err = _value_error(key, rule, v)
        if err is not None:
            raise err


def _unknown(key: str, known: list[str], prefix: str) -> ModelConfigError:
    name = key.rsplit(".", 1)[-1]
    near = difflib.get_close_matches(name, known, n=3, cutoff=0.5) or sorted(known)
    return ModelConfigError(f"unknown model config key '{key}' (nearest known: "
                            f"{', '.join(prefix + k for k in near)})")


def merge_config(base: dict[str, Any], over: dict[str, Any], *, strict: bool = True,
                 prefix: str = "") -> dict[str, Any]:
    """``over`` merged over ``base`` (nested mappings key by key, everything else replaced; both left as they are).

    ``strict``: every key of ``over``, at any depth, must be one of ``base`` and a mapping must meet a mapping,
    else a :class:`ModelConfigError` naming the dotted key (``prefix`` is the dotted path of ``base``)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        key = f"{prefix}{k}"
        if strict and k not in base:
            raise _unknown(key, [str(b) for b in base], prefix)
        if isinstance(out.get(k), dict):
            if not isinstance(v, dict):
                if strict:
                    raise ModelConfigError(f"model config key '{key}' must be a mapping, got {v!r}")
                out[k] = copy.deepcopy(v)
                continue
            out[k] = merge_config(out[k], v, strict=strict, prefix=key + ".")
        elif strict and isinstance(v, dict) and k in base:
            raise ModelConfigError(f"model config key '{key}' takes a value, not a mapping")
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_model_config(config: dict | str | os.PathLike | None = None, *, strict: bool = True) -> dict[str, Any]:
    """The complete model config of a dict, a YAML path or a name in ``pipelines/`` (``model_pmmd``,
    ``model_small``; None: ``model_pmmd``).

    The named-file lookup is :func:`pmmd.configs.load_config`'s. The config's keys are merged over its ``base:``
    (a name or path, itself loaded this way) or, without one, over the schema :data:`SCHEMA`; an unknown key is a
    :class:`ModelConfigError`, and so is a value of the wrong kind or outside its range (:data:`VALUES`,
    :func:`check_values`). ``strict=False`` loads another builder's config (``pmmd-train``'s ``model_builder``):
    its keys over its ``base:`` only, unchecked.
    """
    if config is not None and not isinstance(config, (str, os.PathLike, dict)):
        raise ModelConfigError(f"model config {str(config)[:60]!r} is {type(config).__name__}: give a name in "
                               "pipelines/, a YAML path or a mapping")
    cfg = load_config(config, SCHEMA)
    if not isinstance(cfg, dict):
        raise ModelConfigError(f"model config {config!r} is not a mapping")
    base = cfg.pop("base", None)
    if base:
        parent = load_model_config(base, strict=strict)
    else:
        parent = read_config(SCHEMA) if strict else {}
    out = merge_config(parent, cfg, strict=strict)
    if strict:
        check_values(out)
    return out


def config_name(config: Any) -> str:
    return Path(str(config)).stem if isinstance(config, (str, os.PathLike)) else "dict"
