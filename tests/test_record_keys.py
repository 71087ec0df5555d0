"""No private key rides on a record: every string key of pmmd that starts with a single underscore is found here.

A record (and a target dict made from it) is read in many modules, so each of its keys is public: named in
:mod:`pmmd.record`, in the reader's or the augmentation's documented outputs, or in the target dict. State that
one step of a pipeline hands the next belongs in a typed object beside the record instead (the augmentation's
:class:`pmmd.augment.AugState`). The source of every module of ``pmmd/`` is parsed, and a string that starts with
one underscore counts as a key where it indexes (``d["_k"]``), is a dict display's key, is the first argument of
``.get`` / ``.pop`` / ``.setdefault``, is tested with ``in``, or is bound to a ``*KEY`` constant. The dicts of
``__getstate__`` / ``__setstate__`` hold an object's attributes, not record fields, and are left out.
"""

from __future__ import annotations

import ast
from pathlib import Path

PMMD = Path(__file__).resolve().parents[1] / "pmmd"

# (module, key) still allowed, each with what replaces it. Remove an entry once its key is gone.
ALLOWED: set[tuple[str, str]] = set()


def _private(node: ast.AST) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        s = node.value
        if len(s) > 1 and s[0] == "_" and s[1] != "_":
            return s
    return None


def private_keys(tree: ast.AST) -> set[str]:
    """The strings of ``tree`` used as keys (see the module docstring)."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name in ("__getstate__",
                                                                                        "__setstate__"):
            return
        keys: list[ast.AST] = []
        if isinstance(node, ast.Subscript):
            keys = [node.slice]
        elif isinstance(node, ast.Dict):
            keys = [k for k in node.keys if k is not None]
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.args and \
                node.func.attr in ("get", "pop", "setdefault"):
            keys = [node.args[0]]
        elif isinstance(node, ast.Compare) and any(isinstance(op, (ast.In, ast.NotIn)) for op in node.ops):
            keys = [node.left]
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id.endswith("KEY") for t in targets) and node.value is not None:
                keys = [node.value]
        found.update(k for k in map(_private, keys) if k)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def test_the_finder_sees_each_kind_of_key_use():
    tree = ast.parse('r["_a"] = 1\nd = {"_b": 2}\nr.pop("_c")\nif "_d" in r: pass\nGT_KEY = "_e"\n'
                     'r["__f"]\nx = "_g"\ngetattr(o, "_h")\n'
                     'class C:\n    def __getstate__(self):\n        s = {}\n        s["_i"] = None\n')
    assert private_keys(tree) == {"_a", "_b", "_c", "_d", "_e"}


def test_no_record_key_of_pmmd_starts_with_an_underscore():
    found = set()
    for path in sorted(PMMD.rglob("*.py")):
        rel = path.relative_to(PMMD.parent).as_posix()
        found |= {(rel, k) for k in private_keys(ast.parse(path.read_text(encoding="utf-8"), rel))}
    assert found - ALLOWED == set(), "private keys on records: give them a public name or a typed state"
    assert ALLOWED - found == set(), "allowed keys no longer used: remove them from ALLOWED"
