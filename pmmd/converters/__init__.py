"""Dataset converters: raw release files -> pmmd shards.

Each dataset is one subpackage, ``pmmd/converters/<dataset>/``: ``reader`` (the release's files, in their real
formats), ``sample`` (the built-in sample, written in that exact layout) and ``command``, which exposes
``add_arguments(parser)`` (its ``pmmd-prepare <name>`` options), ``run(args) -> int`` and a one-line ``HELP``.
``pmmd-prepare`` imports a converter only when it is asked for, so registering one is one line below (name ->
command module). Shared machinery lives in modules named by what they own: ``records`` (a record from camera-frame
bodies), ``posing``, ``rejected`` (the rejected-persons rule), ``images``, ``files``, ``options``, ``summary``,
``timers``, ``wild`` (in-the-wild datasets) and ``pseudo_gt``, and in :mod:`pmmd.shards` (writing, the run loop); a
converter holds only what is particular to its dataset.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from types import ModuleType

CONVERTERS: dict[str, str] = {
    "agora": "pmmd.converters.agora.command",
    "3dpw": "pmmd.converters.pw3d.command",
    "h36m": "pmmd.converters.h36m.command",
    "mpi-inf-3dhp": "pmmd.converters.mpi_inf_3dhp.command",
    "coco": "pmmd.converters.coco.command",
    "mpii": "pmmd.converters.mpii.command",
    "lsp": "pmmd.converters.lsp.command",
    "lspet": "pmmd.converters.lspet.command",
}


def load_converter(name: str) -> ModuleType:
    """The converter module registered as ``name``."""
    if name not in CONVERTERS:
        raise KeyError(f"unknown converter {name!r}; known: {', '.join(sorted(CONVERTERS))}")
    return importlib.import_module(CONVERTERS[name])


def converter_help(name: str) -> str:
    """A converter's one-line ``HELP``, read from its source without importing it (imports are slow: torch)."""
    spec = importlib.util.find_spec(CONVERTERS[name])
    tree = ast.parse(open(spec.origin, encoding="utf-8").read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "HELP" for t in node.targets):
            return str(ast.literal_eval(node.value))
    return ""
