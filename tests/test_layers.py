"""Packages import one way, and no module imports itself back through others.

The control layers form a chain, ``sensing -> recognition -> trajectory -> regulation -> plant``
and the devices beside the plant models (a layer may import the layers before it). Above them,
each package may import everything below it (an arrow ``a <- b``: ``b`` may import ``a``)::

    sensing <- recognition <- trajectory <- regulation <- plant <- devices   (the control layers)
    devices <- runtime <- datasets <- evaluation <- reports <- apps, dashboard <- cli

The root modules (``kneectl.errors``, ``kneectl._config``, ``kneectl.resources``,
``kneectl._io``) are leaves every package may import; they import no package
(``kneectl.__main__``, ``python -m kneectl``, sits with ``cli`` at the top). The check runs
on an import graph of every module of ``src/kneectl`` (every ``import`` statement, lazy ones
inside functions included), so a lazy import cannot hide an upward arrow or a circle.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "kneectl"
CONTROL = ["sensing", "recognition", "trajectory", "regulation", "plant", "devices"]
# A package may import packages of a lower rank (and its own modules). The control chain reads
# "sensing -> recognition -> ...": recognition builds on sensing, plant on all of them.
RANK = {
    "sensing": 0, "recognition": 1, "trajectory": 2, "regulation": 3, "plant": 4,
    "devices": 5, "runtime": 10, "datasets": 11, "evaluation": 12, "reports": 13, "apps": 14,
    "dashboard": 14, "cli": 15,
}
CONTROL_PATH_FORBIDDEN = {"scipy", "matplotlib", "typer", "rich", "pyarrow", "wfdb", "ezc3d"}


def module_name(path: Path, src: Path = SRC) -> str:
    rel = path.relative_to(src.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[str, bool]]:
    """(module, is_top_level) for every import in a file (``from a import b`` gives ``a`` and
    ``a.b``: ``b`` may be a submodule)."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, id(node) in top))
            out += [(f"{node.module}.{a.name}", id(node) in top) for a in node.names]
    return out


def import_graph(src: Path = SRC) -> dict[str, set[str]]:
    """Module -> the package modules it imports (only names that are modules of ``src``)."""
    files = {module_name(f, src): f for f in src.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, f in files.items():
        deps = {m for m, _ in imports_of(f) if m in files and m != mod}
        graph[mod] = deps
    return graph


def group_of(module: str) -> str | None:
    """The package (``kneectl.X...`` -> ``X``) or None for a root module."""
    parts = module.split(".")
    if len(parts) < 2:
        return None
    if module == "kneectl.__main__":
        return "cli"  # ``python -m kneectl``: the console script's entry, the top of it all
    if len(parts) == 2 and parts[1] not in RANK:
        return None  # kneectl.errors, kneectl._config, ...: root leaves
    return parts[1]


def upward_edges(graph: Mapping[str, Iterable[str]]) -> list[str]:
    """Every import that points up (or from a root leaf into a package)."""
    bad = []
    for mod, deps in graph.items():
        g = group_of(mod)
        for d in deps:
            gd = group_of(d)
            if gd is None:
                continue
            if g is None:
                bad.append(f"{mod} -> {d} (a root module imports a package)")
            elif gd not in RANK or g not in RANK:
                bad.append(f"{mod} -> {d} (package without a rank in tests/test_layers.py)")
            elif RANK[gd] > RANK[g]:
                bad.append(f"{mod} -> {d} ({g} may not import {gd})")
    return sorted(bad)


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_every_package_has_a_rank() -> None:
    pkgs = {p.name for p in SRC.iterdir() if (p / "__init__.py").exists()}
    assert pkgs == set(RANK), f"packages {pkgs ^ set(RANK)}: give each a rank (and a paragraph " \
                              "in docs/architecture.md)"


def test_no_upward_imports() -> None:
    assert upward_edges(import_graph()) == []


def test_no_import_circles() -> None:
    assert cycles(import_graph()) == []


def test_the_checks_can_fail(tmp_path: Path) -> None:
    """A fake package with an upward import, a root module importing a package and a circle:
    each check reports it."""
    pkg = tmp_path / "kneectl"
    for sub in ("sensing", "plant", "evaluation", "apps"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "errors.py").write_text("from kneectl.plant import motor\n")
    (pkg / "plant" / "motor.py").write_text("y = 1\n")
    (pkg / "sensing" / "x.py").write_text(
        "def f() -> None:\n    from kneectl.plant.motor import y\n")  # lazy, upward
    (pkg / "evaluation" / "a.py").write_text("from kneectl.evaluation import b\n")
    (pkg / "evaluation" / "b.py").write_text("import kneectl.evaluation.a\n")
    (pkg / "apps" / "c.py").write_text("from kneectl.evaluation.a import z\n")  # fine
    g = import_graph(pkg)
    assert upward_edges(g) == [
        "kneectl.errors -> kneectl.plant (a root module imports a package)",
        "kneectl.errors -> kneectl.plant.motor (a root module imports a package)",
        "kneectl.sensing.x -> kneectl.plant.motor (sensing may not import plant)",
    ]
    assert cycles(g) == [["kneectl.evaluation.a", "kneectl.evaluation.b"]]


@pytest.mark.parametrize("layer", CONTROL)
def test_control_path_has_no_heavy_top_level_imports(layer: str) -> None:
    for f in (SRC / layer).rglob("*.py"):
        for mod, top in imports_of(f):
            if top:
                assert mod.split(".")[0] not in CONTROL_PATH_FORBIDDEN, f"{f}: imports {mod}"
