"""Layers import one way: sensing -> recognition -> trajectory -> regulation -> plant."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "kneectl"
ORDER = ["sensing", "recognition", "trajectory", "regulation", "plant"]
ABOVE = {"runtime", "cli", "analysis"}
CONTROL_PATH_FORBIDDEN = {"scipy", "matplotlib", "typer", "rich", "pyarrow", "wfdb", "ezc3d"}


def imports_of(path: Path) -> list[tuple[str, bool]]:
    """(module, is_top_level) for every import in a file."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append((node.module, id(node) in top))
    return out


@pytest.mark.parametrize("layer", ORDER)
def test_no_upward_imports(layer: str) -> None:
    rank = ORDER.index(layer)
    for f in (SRC / layer).rglob("*.py"):
        for mod, _ in imports_of(f):
            parts = mod.split(".")
            if parts[0] != "kneectl" or len(parts) < 2:
                continue
            target = parts[1]
            assert target not in ABOVE, f"{f}: imports {mod} (layer above)"
            if target in ORDER:
                assert ORDER.index(target) <= rank, f"{f}: imports {mod} (upward)"


@pytest.mark.parametrize("layer", ORDER)
def test_control_path_has_no_heavy_top_level_imports(layer: str) -> None:
    for f in (SRC / layer).rglob("*.py"):
        for mod, top in imports_of(f):
            if top:
                assert mod.split(".")[0] not in CONTROL_PATH_FORBIDDEN, f"{f}: imports {mod}"
