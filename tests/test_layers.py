"""The layers of pmmd: no package imports a package above it, and no module imports itself through others.

Layers, lowest first; a module may import modules of its own layer and of the layers below:

0. the top-level modules: ``pmmd`` itself (``__init__``), ``record``, ``threads``, ``cache``, ``runtime``,
   ``configs``, ``io``, ``lazy``, ``locks`` and ``predictions`` (none imports a package of pmmd; ``predictions``
   reads ``record`` and ``io``, ``locks`` reads ``io``);
1. ``body``, ``geometry``, ``render``;
2. ``shards``;
3. ``converters``;
4. ``augment``;
5. ``data``;
6. ``model``;
7. ``evaluate``;
8. ``train`` (its validation uses ``evaluate``);
9. ``cli``, and every ``__main__`` module (a program's entry point, such as ``python -m pmmd.shards``).

Two pairs stay apart although one is above the other: ``model`` does not import ``augment`` (it reads its configs
through ``pmmd.configs`` and its body models from ``pmmd.body``), and ``evaluate`` does not import ``converters``
(it reads shards and predictions, not converter code).

Every module of ``pmmd/`` is parsed with :mod:`ast`; its imports are those at module level and those inside
functions (lazy imports count: they are dependencies all the same). ``from a import b`` depends on module ``a.b``
where ``b`` is a module, else on ``a``; relative imports are resolved against the module's package.
"""

from __future__ import annotations

import ast
from pathlib import Path

PMMD = Path(__file__).resolve().parents[1] / "pmmd"
TOP_LEVEL = ("pmmd", "record", "threads", "cache", "runtime", "configs", "io", "lazy", "locks", "predictions")
LAYERS = (TOP_LEVEL, ("body", "geometry", "render"), ("shards",), ("converters",), ("augment",), ("data",),
          ("model",), ("evaluate",), ("train",), ("cli",))
APART = {("model", "augment"), ("evaluate", "converters")}  # (importer, imported) that stay apart

# (importing module, imported module) still allowed against the rules, each with what replaces it. Remove an
# entry once its import is gone.
ALLOWED: set[tuple[str, str]] = set()


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PMMD.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(tree: ast.AST, name: str, is_package: bool, modules: set[str]) -> set[tuple[str, int]]:
    """(imported pmmd module, line) of every import in ``tree``, the module ``name``."""
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {(a.name, node.lineno) for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                found.add((sub if sub in modules else target, node.lineno))
    return {(m, line) for m, line in found if m == "pmmd" or m.startswith("pmmd.")}


def package_of(module: str) -> str:
    """The package that places ``module`` in :data:`LAYERS` (``__main__`` modules: ``cli``)."""
    parts = module.split(".")
    if parts[-1] == "__main__":
        return "cli"
    return "pmmd" if len(parts) == 1 else parts[1]


def layer_of(module: str) -> int:
    package = package_of(module)
    for i, layer in enumerate(LAYERS):
        if package in layer:
            return i
    raise AssertionError(f"{module}: place package or module {package!r} in LAYERS (and in the docstring)")


def graph() -> dict[str, set[tuple[str, int]]]:
    paths = sorted(PMMD.rglob("*.py"))
    modules = {module_name(p) for p in paths}
    return {module_name(p): imports(ast.parse(p.read_text(encoding="utf-8"), str(p)), module_name(p),
                                    p.name == "__init__.py", modules) for p in paths}


def violations(edges: dict[str, set[tuple[str, int]]]) -> dict[tuple[str, str], int]:
    """(importer, imported) -> line of every import against the layer order or :data:`APART`."""
    out = {}
    for src, targets in edges.items():
        for dst, line in targets:
            up = layer_of(dst) > layer_of(src)
            if up or (package_of(src), package_of(dst)) in APART:
                out[(src, dst)] = min(line, out.get((src, dst), line))
    return out


def cycles(edges: dict[str, set[tuple[str, int]]]) -> list[list[str]]:
    """Strongly connected components with more than one module (or a module importing itself), Tarjan's."""
    succ = {m: sorted({d for d, _ in t if d in edges}) for m, t in edges.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in succ[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in succ[v]:
                out.append(sorted(comp))

    for v in sorted(succ):
        if v not in index:
            visit(v)
    return out


def test_the_finder_sees_relative_and_function_level_imports():
    tree = ast.parse("from . import b\nfrom .c import x\nimport os\n"
                     "def f():\n    from pmmd.shards import reader\n    import pmmd.render\n")
    modules = {"pmmd.augment.b", "pmmd.augment.c", "pmmd.shards.reader"}
    got = {m for m, _ in imports(tree, "pmmd.augment.a", False, modules)}
    assert got == {"pmmd.augment.b", "pmmd.augment.c", "pmmd.shards.reader", "pmmd.render"}
    got = {m for m, _ in imports(ast.parse("from .. import record\n"), "pmmd.augment", True, set())}
    assert got == {"pmmd"}
    assert cycles({"a": {("b", 1)}, "b": {("a", 1)}, "c": {("a", 1)}}) == [["a", "b"]]


def test_every_top_level_module_has_a_layer():
    assert {p.stem for p in PMMD.glob("*.py") if p.stem != "__init__"} | {"pmmd"} == set(TOP_LEVEL)
    assert {p.name for p in PMMD.iterdir() if (p / "__init__.py").is_file()} == \
        {name for layer in LAYERS[1:] for name in layer}


def test_no_package_imports_one_above_it():
    found = violations(graph())
    new = {f"{src} -> {dst} (line {line})" for (src, dst), line in found.items() if (src, dst) not in ALLOWED}
    assert not new, "imports against the layer order:\n" + "\n".join(sorted(new))
    gone = ALLOWED - set(found)
    assert not gone, f"allowed imports no longer made: remove them from ALLOWED: {sorted(gone)}"


def test_no_import_cycles_between_modules():
    assert cycles(graph()) == []
