"""The checkout itself: no merge left half done in a tracked text file."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_no_merge_conflict_markers() -> None:
    """README.md carried four unresolved conflict blocks for a whole session unnoticed."""
    try:
        files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    bad = []
    for name in files:
        if not name.endswith((".md", ".py", ".toml", ".json", ".txt", ".cfg", ".yml", ".yaml")):
            continue
        p = ROOT / name
        if not p.is_file():
            continue
        for k, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines()):
            if line.startswith(("<<<<<<< ", ">>>>>>> ")) or line == "=======":
                bad.append(f"{name}:{k + 1}")
    assert not bad, bad
