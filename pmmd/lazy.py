"""Package namespaces whose names are imported on first use (PEP 562).

``pmmd.body``, ``pmmd.evaluate`` and ``pmmd.train`` name their public API in one table and import a name's module
only when the name is first read, so that ``from pmmd.train import ConfigError`` (and every command's ``--help`` and
argument checks) imports no torch.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable, Mapping


def lazy_namespace(package: str, where: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for the package ``package`` (its ``__name__``, called from its ``__init__``):
    name -> the submodule of ``package`` that defines it, per ``where``; a name read is cached in the package."""
    namespace = sys.modules[package].__dict__

    def __getattr__(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__
