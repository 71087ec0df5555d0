"""The default configs of ``pipelines/`` as an installed pmmd sees them.

The top-level ``pipelines/`` folder is the one copy: a wheel ships it as the data package ``pmmd.pipelines``
(setup.py + pyproject.toml's package-dir), read here through :mod:`importlib.resources`; an editable install or a
source checkout reads the folder itself.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path
from typing import Any

import yaml


def _shipped():
    try:
        return importlib.resources.files("pmmd.pipelines")
    except ModuleNotFoundError:  # editable install / source checkout: the folder beside the package
        return Path(__file__).resolve().parents[1] / "pipelines"


def config_names() -> list[str]:
    """Names of the shipped configs (``augment_step2``, ``prepare_agora``, ...)."""
    return sorted(p.name[:-5] for p in _shipped().iterdir() if p.name.endswith(".yaml"))


def config_text(config: str | os.PathLike) -> tuple[str, str]:
    """(YAML text, where it came from) of a config file path, or of a shipped config named ``augment_step2``,
    ``augment_step2.yaml`` or ``pipelines/augment_step2.yaml`` when no such file exists."""
    p = Path(config)
    if p.is_file():
        return p.read_text(encoding="utf-8"), str(p)
    name = p.name[:-5] if p.name.endswith(".yaml") else p.name
    if p.parent not in (Path("."), Path("pipelines")) or name not in config_names():
        raise FileNotFoundError(f"no config file {config} (shipped configs: {', '.join(config_names())})")
    res = _shipped() / f"{name}.yaml"
    return res.read_text(encoding="utf-8"), f"pmmd's pipelines/{name}.yaml"


def read_config(config: str | os.PathLike) -> dict[str, Any]:
    """The mapping of a config file or shipped config (see :func:`config_text`)."""
    text, where = config_text(config)
    try:
        cfg = yaml.safe_load(text)
    except yaml.YAMLError as e:  # one line naming the file, not a parser traceback
        raise ValueError(f"{where} is not valid YAML ({' '.join(str(e).split())})") from None
    if cfg is None:
        return {}
    if not isinstance(cfg, dict):
        raise ValueError(f"{where} is not a YAML mapping")
    return cfg


def load_config(config: dict | str | os.PathLike | None, default: str) -> dict[str, Any]:
    """A config mapping from a dict (a shallow copy), a config file path, a shipped config's name (see
    :func:`config_text`), or the shipped config ``default`` for None (the augmentation's and the model's rule)."""
    if isinstance(config, dict):
        return dict(config)
    return read_config(default if config is None else config)
