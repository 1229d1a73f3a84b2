"""The code a control period runs (``make bench``; issue 22's ``lines_on_hot_path``).

The bundled walk's logged sensor frames are fed to the controller one by one, as in
``bench_runtime.controller_step`` (each period's ``Controller.step`` and its log row,
``RunLog.record``), under ``sys.setprofile`` (every Python function called) and ``sys.settrace``
(every line run). Only periods after ``WARMUP_S`` are watched, so that start-up calibration and
the TG's first strides, which a period of steady walking never runs again, are not counted.

Figures (kneectl's own source only; the standard library and NumPy are not counted):

* ``functions_on_hot_path``: distinct functions (code objects) called;
* ``lines_on_hot_path``: the source lines of those functions, each line once (a nested function
  is inside its parent's span), blank and comment-only lines and docstrings not counted;
* ``lines_run_on_hot_path``: the distinct lines that actually ran;
* ``hot_path_by_module``: ``lines_on_hot_path`` per module.

Run alone: ``python bench/hot_path.py`` prints the figures and the 15 largest functions.
"""

from __future__ import annotations

import ast
import sys
import tempfile
import tokenize
from collections.abc import Callable, Iterable
from pathlib import Path
from types import CodeType, FrameType
from typing import Any

WARMUP_S = 10.0  # start-up calibration is 5 s; the TG drives the knee from ~7 s
RATE_HZ = 1000.0


def _package_dir() -> Path:
    import kneectl

    return Path(kneectl.__file__).resolve().parent


def _docstring_lines(tree: ast.AST) -> set[int]:
    """Line numbers taken by docstrings (module, class and function) of a parsed file."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                end = body[0].end_lineno or body[0].lineno
                out.update(range(body[0].lineno, end + 1))
    return out


def _code_lines(path: Path) -> tuple[set[int], dict[tuple[str, int], tuple[int, int]]]:
    """The lines of ``path`` that hold code (not blank, not only a comment, not a docstring),
    and each function's span ``(name, first line) -> (first, last)``."""
    text = path.read_text()
    tree = ast.parse(text)
    code: set[int] = set()
    with path.open("rb") as f:
        for tok in tokenize.tokenize(f.readline):
            if tok.type in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
                            tokenize.DEDENT, tokenize.ENCODING, tokenize.ENDMARKER):
                continue
            code.update(range(tok.start[0], tok.end[0] + 1))
    code -= _docstring_lines(tree)
    spans: dict[tuple[str, int], tuple[int, int]] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            first = min([d.lineno for d in getattr(node, "decorator_list", [])] + [node.lineno])
            name = node.name if not isinstance(node, ast.Lambda) else "<lambda>"
            spans[(name, node.lineno)] = (first, node.end_lineno or node.lineno)
    return code, spans


def count(codes: Iterable[CodeType], ran: dict[str, set[int]],
          root: Path) -> dict[str, Any]:
    """The figures of the module docstring, from the code objects called and the lines run
    (file -> line numbers), for the files under ``root``."""
    by_file: dict[str, list[CodeType]] = {}
    for c in codes:
        if Path(c.co_filename).resolve().is_relative_to(root):
            by_file.setdefault(c.co_filename, []).append(c)
    functions = 0
    lines = 0
    lines_run = 0
    by_module: dict[str, int] = {}
    biggest: list[tuple[int, str]] = []
    for fname, cs in sorted(by_file.items()):
        code, spans = _code_lines(Path(fname))
        rel = Path(fname).resolve().relative_to(root).as_posix()
        covered: set[int] = set()
        for c in cs:
            if c.co_name == "<module>":
                continue
            functions += 1
            first, last = spans.get((c.co_name, c.co_firstlineno),
                                    (c.co_firstlineno, c.co_firstlineno))
            own = set(range(first, last + 1)) & code
            covered |= own
            biggest.append((len(own), f"{rel}:{c.co_firstlineno} {c.co_qualname}"))
        by_module[rel] = len(covered)
        lines += len(covered)
        lines_run += len(ran.get(fname, set()) & code)
    biggest.sort(reverse=True)
    return {"functions_on_hot_path": functions, "lines_on_hot_path": lines,
            "lines_run_on_hot_path": lines_run,
            "hot_path_by_module": dict(sorted(by_module.items(), key=lambda kv: -kv[1])),
            "hot_path_largest_functions": [f"{n} {where}" for n, where in biggest[:15]]}


def watch(fn: Callable[[], object]) -> tuple[set[CodeType], dict[str, set[int]]]:
    """Run ``fn`` under ``sys.settrace``: the code objects it called and the lines that ran
    (file -> line numbers)."""
    codes: set[CodeType] = set()
    ran: dict[str, set[int]] = {}

    def tracer(frame: FrameType, event: str, arg: Any) -> Any:
        if event == "call":
            codes.add(frame.f_code)
            lines = ran.setdefault(frame.f_code.co_filename, set())

            def local(fr: FrameType, ev: str, a: Any) -> Any:
                if ev == "line":
                    lines.add(fr.f_lineno)
                return local

            return local
        return None

    sys.settrace(tracer)
    try:
        fn()
    finally:
        sys.settrace(None)
    return codes, ran


def hot_path(periods: int | None = None) -> dict[str, Any]:
    """Watch the controller's periods on the bundled walk (all after ``WARMUP_S``, or the first
    ``periods`` of them) and count what they ran."""
    from kneectl.runtime.compose import Insoles, build_controller, sim_device
    from kneectl.runtime.config import LoopConfig
    from kneectl.runtime.log import INPUT_COLUMNS, RunLog, read_log
    from kneectl.runtime.replay import LogReplay
    from kneectl.runtime.session import run_session

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        dev = sim_device(Insoles(None), "walking", 83.0, RATE_HZ)
        ctrl0, m = build_controller(dev, RATE_HZ, mass_kg=83.0)
        run_session(ctrl0, dev, d / "sim", m, None, False, LoopConfig())
        tab = read_log(d / "sim")
        cols = {n: tab.column(n).to_numpy() for n in INPUT_COLUMNS}
        frames = list(LogReplay(cols, 100.0, dev.available, str(d / "sim"))._frames)
        ctrl, _ = build_controller(dev, RATE_HZ, mass_kg=83.0)
        (d / "log").mkdir()
        log = RunLog(d / "log", int(RATE_HZ), 0.5)
        warm = int(WARMUP_S * RATE_HZ)
        watched = frames[warm:] if periods is None else frames[warm:warm + periods]
        nan = float("nan")
        for f in frames[:warm]:
            log.record(f, ctrl.step(f), 0.0, 0.0, False, 0.0, nan, 0.0)

        def periods() -> None:
            for f in watched:
                log.record(f, ctrl.step(f), 0.0, 0.0, False, 0.0, nan, 0.0)

        try:
            codes, ran = watch(periods)
        finally:
            log.close()
    out = count(codes, ran, _package_dir())
    out["hot_path_periods"] = len(watched)
    return out


def main() -> int:
    r = hot_path()
    print(f"{r['hot_path_periods']} periods watched: {r['functions_on_hot_path']} functions, "
          f"{r['lines_on_hot_path']} lines ({r['lines_run_on_hot_path']} of them run)")
    for m, n in list(r["hot_path_by_module"].items())[:12]:
        print(f"  {n:5d}  {m}")
    print("largest functions:")
    for s in r["hot_path_largest_functions"]:
        print(f"  {s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
