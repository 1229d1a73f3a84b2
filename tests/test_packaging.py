"""What ``pip install kneectl`` (and each extra) declares, against what the code imports.

* every third-party top-level import of ``src/kneectl`` (lazy ones inside functions included)
  is a core dependency of ``pyproject.toml`` or declared by the extra that
  :data:`kneectl._extras.OPTIONAL` names for it, and every entry there is imported somewhere;
* no requirement is capped (``<``, ``<=``, ``~=``, ``==``) unless the line above it names the
  known break;
* the control path (sensing, recognition, trajectory, regulation, plant, runtime and the root
  modules) imports only numpy and pydantic (and what they import) when its modules are
  imported - checked in a child process whose import system refuses everything else, attempts
  that the code swallows included;
* ``kneectl run`` works with only the core installed (the extras' packages refused at import):
  the log and summary are written and the figures are named as ``kneectl[plots]``'s; a command
  that needs an extra says which in one line (exit 2).

The real fresh install (``pip install .`` into a new venv, then the command) is
``make install-test`` (``tests/install_test.sh``).
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from kneectl import _extras

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "kneectl"
CONTROL_PATH = ["sensing", "recognition", "trajectory", "regulation", "plant", "runtime"]
CONTROL_CORE = ("numpy", "pydantic")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _req(text: str) -> tuple[str, set[str], str]:
    """(normalised name, extras, version specifier) of a requirement string."""
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[([^\]]*)\])?\s*([^;]*)", text)
    assert m, text
    extras = {e.strip() for e in (m.group(2) or "").split(",") if e.strip()}
    return _norm(m.group(1)), extras, m.group(3).strip()


def _project() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]


def _declared(extra: str | None, seen: frozenset[str] = frozenset()) -> set[str]:
    """The distributions the core (``extra`` None) or an extra declares (its own
    ``kneectl[...]`` references followed)."""
    proj = _project()
    reqs = proj["dependencies"] if extra is None else proj["optional-dependencies"][extra]
    out: set[str] = set()
    for r in reqs:
        name, extras, _ = _req(r)
        if name == "kneectl":
            for e in extras - seen:
                out |= _declared(e, seen | {e})
        else:
            out.add(name)
    return out


def third_party_imports(src: Path = SRC) -> dict[str, set[str]]:
    """Top-level module -> the files importing it (every import statement, lazy ones too)."""
    found: dict[str, set[str]] = {}
    for f in sorted(src.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            else:
                continue
            for n in names:
                top = n.split(".")[0]
                if top not in sys.stdlib_module_names and top != "kneectl":
                    found.setdefault(top, set()).add(str(f.relative_to(src.parent)))
    return found


def test_every_import_is_declared() -> None:
    core = _declared(None)
    bad = []
    for mod, files in sorted(third_party_imports().items()):
        where = ", ".join(sorted(files)[:3])
        if mod in _extras.CORE:
            if _norm(_extras.CORE[mod]) not in core:
                bad.append(f"{mod} ({where}): _extras.CORE says core, pyproject does not")
        elif mod in _extras.OPTIONAL:
            dist, extra, _ = _extras.OPTIONAL[mod]
            if extra not in _project()["optional-dependencies"]:
                bad.append(f"{mod} ({where}): extra '{extra}' is not in pyproject")
            elif _norm(dist) not in _declared(extra):
                bad.append(f"{mod} ({where}): {dist} is not declared by kneectl[{extra}]")
        else:
            bad.append(f"{mod} ({where}): imported but neither a core dependency nor listed in "
                       "kneectl._extras.OPTIONAL with the extra that declares it")
    assert bad == []


def test_extras_table_is_used_and_matches_pyproject() -> None:
    imported = set(third_party_imports())
    assert set(_extras.CORE) | set(_extras.OPTIONAL) <= imported, "stale _extras entries"
    assert {_norm(d) for d in _extras.CORE.values()} == _declared(None)
    assert not set(_extras.CORE) & set(_extras.OPTIONAL)


def test_the_import_check_can_fail(tmp_path: Path) -> None:
    pkg = tmp_path / "kneectl"
    pkg.mkdir()
    (pkg / "x.py").write_text("import json\n\ndef f():\n    import yaml.loader\n"
                              "    from kneectl import y\n")
    assert third_party_imports(pkg) == {"yaml": {"kneectl/x.py"}}


def _caps() -> list[tuple[str, str, str]]:
    """(group, requirement, the comment lines just above it) of every capped requirement."""
    lines = (REPO / "pyproject.toml").read_text().splitlines()
    out = []
    group = ""
    for i, ln in enumerate(lines):
        head = re.match(r"\s*(\w[\w-]*)\s*=\s*\[", ln)
        if head:
            group = head.group(1)
        m = re.match(r'\s*"([^"]+)",?\s*(#.*)?$', ln)
        if not m or group not in ("dependencies", *_project()["optional-dependencies"]):
            continue
        _, _, spec = _req(m.group(1))
        if re.search(r"<|~=|==|!=", spec):
            j, notes = i - 1, []
            while j >= 0 and lines[j].strip().startswith("#"):
                notes.append(lines[j].strip())
                j -= 1
            out.append((group, m.group(1), " ".join(reversed(notes)) + (m.group(2) or "")))
    return out


def test_caps_only_for_a_named_break() -> None:
    """A cap (``<``, ``==``...) needs a comment right above (or beside) it saying what breaks;
    there are none today."""
    bad = [f"[{g}] {r}" for g, r, note in _caps() if "break" not in note.lower()]
    assert bad == [], "capped without a named break (see the module docstring)"


# the child process's import system: refuses every top-level package but the standard library,
# kneectl and an allowed set; records each refusal (even one the code catches)
_BLOCKER = r"""
import importlib.abc, importlib.machinery, json, site, sys
allowed = set(json.loads(sys.argv[1]))
blocked = set(json.loads(sys.argv[2]))
third_party = tuple(site.getsitepackages() + [site.getusersitepackages()])
refused = []

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        refuse = top in blocked
        if allowed and path is None and top not in allowed and top != "kneectl":
            spec = importlib.machinery.PathFinder.find_spec(name)
            origin = str(getattr(spec, "origin", None) or
                         next(iter(getattr(spec, "submodule_search_locations", None) or []), ""))
            refuse = origin.startswith(third_party)  # installed, not the standard library
        if refuse:
            refused.append(name)
            raise ModuleNotFoundError(f"No module named '{name}' (refused)", name=name)
        return None

sys.meta_path.insert(0, Refuse())
"""


def _closure(dists: tuple[str, ...]) -> set[str]:
    """The top-level modules of ``dists`` and of everything they require (installed ones)."""
    by_dist: dict[str, set[str]] = {}
    for mod, ds in metadata.packages_distributions().items():
        for d in ds:
            by_dist.setdefault(_norm(d), set()).add(mod)
    todo, seen = [_norm(d) for d in dists], set()
    while todo:
        d = todo.pop()
        if d in seen:
            continue
        seen.add(d)
        try:
            reqs = metadata.requires(d) or []
        except metadata.PackageNotFoundError:
            continue
        todo += [_req(r)[0] for r in reqs if "extra ==" not in r]
    return {m for d in seen for m in by_dist.get(d, set())}


def _control_modules() -> list[str]:
    """The control path's modules and the root modules (``kneectl``, ``kneectl.errors``...)."""
    mods = ["kneectl"]
    for f in sorted(SRC.rglob("*.py")):
        rel = f.relative_to(SRC.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts.pop()
        if len(parts) == 2 and (SRC / f"{parts[1]}.py").exists() or (
                len(parts) > 1 and parts[1] in CONTROL_PATH):
            mods.append(".".join(parts))
    return mods


def _child(code: str, allowed: set[str], blocked: set[str], *args: str,
           cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _BLOCKER + code, json.dumps(sorted(allowed)),
         json.dumps(sorted(blocked)), *args],
        capture_output=True, text=True, timeout=300, cwd=cwd,
        env={"PYTHONPATH": str(SRC.parent), "PATH": "/usr/bin:/bin",
             "HOME": str(cwd or REPO), "KNEECTL_DEBUG": "1"})


def test_control_path_imports_only_numpy_and_pydantic() -> None:
    mods = _control_modules()
    assert "kneectl.runtime.log" in mods and "kneectl.sensing.filters" in mods
    allowed = _closure(CONTROL_CORE)
    assert {"numpy", "pydantic"} <= allowed
    code = ("import importlib\nfor m in sys.argv[3:]:\n    importlib.import_module(m)\n"
            "print(json.dumps(refused))\n")
    r = _child(code, allowed, set(), *mods)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [], \
        "the control path tried to import these at import time"


def test_the_blocker_refuses() -> None:
    r = _child("import typer\n", {"numpy"}, set())
    assert r.returncode != 0 and "refused" in r.stderr


OPTIONAL_MODULES = set(_extras.OPTIONAL)


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    code = ("sys.argv = ['kneectl', *sys.argv[3:]]\n"
            "from kneectl.cli.app import main\nmain()\n")
    return _child(code, set(), OPTIONAL_MODULES, *args, cwd=cwd)


def test_run_with_only_the_core(tmp_path: Path) -> None:
    """``kneectl run`` without any extra: the run, its log and summary; the figures skipped
    with one line naming kneectl[plots]; replay reads the log back."""
    out = tmp_path / "run"
    r = _cli(["run", "--fast", "--duration", "3", "--out", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    for name in ("loop.parquet", "summary.json", "run.json", "faults.jsonl"):
        assert (out / name).is_file(), name
    assert not (out / "loop.png").exists() and not (out / "report.html").exists()
    notes = [ln for ln in r.stderr.splitlines() if "kneectl[plots]" in ln]
    assert len(notes) == 1 and "loop.png" in notes[0], r.stderr
    rp = _cli(["replay", str(out), "--out", str(tmp_path / "replay")], tmp_path)
    assert rp.returncode == 0, rp.stderr[-2000:]


def test_a_missing_extra_is_one_line(tmp_path: Path) -> None:
    r = _cli(["recognize", "--out", str(tmp_path / "rec")], tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("kneectl: error: ") and "pip install 'kneectl[plots]'" in last


@pytest.mark.parametrize("module", sorted(_extras.OPTIONAL))
def test_missing_message_names_the_extra(module: str) -> None:
    exc = ModuleNotFoundError(f"No module named '{module}'", name=f"{module}.sub")
    msg = _extras.missing_message(exc)
    assert msg is not None and f"kneectl[{_extras.OPTIONAL[module][1]}]" in msg
    assert _extras.missing_message(ModuleNotFoundError("x", name="not_ours")) is None
