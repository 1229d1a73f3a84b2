"""Every option of every command, given a bad value, fails with one line and exit 2.

The cases are generated from the commands' signatures, so an option added later is covered
without editing this file: floats get ``abc`` and ``nan``, integers ``abc`` and ``1.5``, choices
``bogus``, free strings ``bogus``, input paths a missing file, output folders an existing file
and an unwritable place, output files an existing folder, the data folder a file.
"""

from __future__ import annotations

import enum
import importlib.util
import inspect
import os
import subprocess
import sys
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer

from kneectl.cli import _guard
from kneectl.cli.app import app
from kneectl.resources import sample_path


def _commands(t: typer.Typer, prefix: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...],
                                                                              Any]]:
    for info in t.registered_commands:
        name = info.name or info.callback.__name__.replace("_", "-")
        yield prefix + (name,), info.callback
    for g in t.registered_groups:
        yield from _commands(g.typer_instance, prefix + (str(g.name),))


def _base(t: Path, cmd: tuple[str, ...]) -> list[str]:
    """Arguments a command needs before any option (its required ones)."""
    needs = {("trajectory",): [str(sample_path())],
             ("evaluate",): [str(sample_path()), "--workers", "0"],
             ("replay",): [str(t)],
             ("table", "build"): ["--out", str(t / "table.json")],
             ("table", "thigh"): ["--out", str(t / "thigh.json")]}
    return needs.get(cmd, [])


def _base_type(ann: Any) -> Any:
    if typing.get_origin(ann) is typing.Annotated:
        ann = typing.get_args(ann)[0]
    args = [a for a in typing.get_args(ann) if a is not type(None)]
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        ann = args[0]
    if typing.get_origin(ann) is list:
        ann = typing.get_args(ann)[0]
    return ann


def _option(ann: Any, name: str) -> tuple[str, bool]:
    """The option's flag and whether it is a positional argument."""
    meta = typing.get_args(ann)[1:] if typing.get_origin(ann) is typing.Annotated else ()
    for m in meta:
        decls = getattr(m, "param_decls", None) or ()
        longs = [d for d in decls if str(d).startswith("--")]
        if type(m).__name__.endswith("ArgumentInfo"):
            return name, True
        if longs:
            return str(longs[0]), False
    return "--" + name.replace("_", "-"), False


def _cases(tmp: Path) -> Iterator[tuple[str, list[str], str]]:
    a_file = tmp / "a_file.txt"
    a_file.write_text("x\n")
    a_dir = tmp / "a_dir"
    a_dir.mkdir(exist_ok=True)
    # a data folder that exists, for the commands that read one: the case under test must fail on
    # its own option, not on a default ../shared/data that a fresh clone does not have (issue 25)
    empty_data = tmp / "empty_data"
    empty_data.mkdir(exist_ok=True)
    for cmd, fn in _commands(app):
        hints = typing.get_type_hints(fn, include_extras=True)
        for pname in inspect.signature(fn).parameters:
            ann = hints[pname]
            flag, positional = _option(ann, pname)
            base = _base_type(ann)
            bad: list[str] = []
            if base is bool:
                continue
            if base is float:
                bad = ["abc", "nan", "inf"]
            elif base is int:
                bad = ["abc", "1.5", "-5", "99999"]
            elif isinstance(base, type) and issubclass(base, enum.Enum):
                bad = ["bogus"]
            elif base is Path:
                # the role the option declares (typer's writable / file_okay / dir_okay)
                meta = (typing.get_args(ann)[1:] if typing.get_origin(ann) is typing.Annotated
                        else ())
                writable = any(getattr(m, "writable", False) for m in meta)
                as_dir = any(getattr(m, "file_okay", True) is False for m in meta)
                # every output and data folder says what it is (the guard reads nothing else)
                assert writable == (pname in ("out", "doc")), (cmd, pname)
                assert as_dir or pname != "data", (cmd, pname)
                if writable:
                    bad = ([str(a_file), str(a_file / "sub"), "/sys/kneectl-test"] if as_dir
                           else [str(a_dir), str(a_file / "x.json")])
                elif as_dir:
                    bad = [str(a_file), str(tmp / "missing-dir")]
                else:
                    bad = [str(tmp / "missing.file")]
            elif base is str:
                bad = ["bogus", "nan", "", ":"]
            label = " ".join(cmd)
            for v in bad:
                args = [*cmd, *_base(tmp, cmd)]
                if positional and cmd in (("trajectory",), ("evaluate",)):
                    args = [*cmd, v]
                elif positional:
                    args.append(v)
                else:
                    args += [flag, v]
                if "--out" not in args and any(p == "out" for p in
                                               inspect.signature(fn).parameters) and \
                        pname != "out":
                    args += ["--out", str(tmp / "out" / label.replace(" ", "_"))]
                if pname != "data" and any(p == "data" for p in
                                           inspect.signature(fn).parameters):
                    args += ["--data", str(empty_data)]
                yield label, args, v


def test_every_option_with_a_bad_value_is_one_line_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    n = 0
    for _label, args, value in _cases(tmp_path):
        rc = _guard.run_app(app, args)
        cap = capsys.readouterr()
        lines = [ln for ln in cap.err.splitlines() if ln.strip()]
        where = f"kneectl {' '.join(args)}"
        assert rc == 2, f"{where}: exit {rc}\n{cap.err}"
        assert len(lines) == 1, f"{where}: {cap.err}"
        assert "Traceback" not in cap.err and "internal error" not in cap.err, where
        assert value in lines[0] or any(a in lines[0] for a in args if a.startswith("-")) \
            or "'INPUT'" in lines[0] or "'SOURCES'" in lines[0], f"{where}: {lines[0]}"
        n += 1
    assert n > 40


def test_usage_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    for args, needle in ((["--bogus"], "--bogus"), (["recognize", "--bogus"], "--bogus"),
                         (["recognize", "--format", "c3x"], "--format"),
                         (["recognize", "--nan", "skip"], "--nan"),
                         (["trajectory", str(sample_path()), "--side", "up"], "--side"),
                         (["trajectory"], "input"), (["nosuchcommand"], "nosuchcommand"),
                         (["recognize", "a", "b"], "b")):
        assert _guard.run_app(app, args) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and needle.lower() in err.lower(), (args, err)


def test_output_folder_problems_keep_nothing_half_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "existing.txt"
    f.write_text("keep me\n")
    for out in (f, f / "sub"):
        assert _guard.run_app(app, ["recognize", "--no-plot", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--out" in err and str(f) in err, err
    assert f.read_text() == "keep me\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into a read-only folder")
def test_unwritable_folder_and_unreadable_file(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    unreadable = tmp_path / "secret.txt"
    unreadable.write_text(sample_path().read_text())
    unreadable.chmod(0)
    try:
        assert _guard.run_app(app, ["recognize", "--out", str(ro / "out")]) == 2
        assert "not writable" in capsys.readouterr().err
        assert _guard.run_app(app, ["recognize", str(unreadable), "--out",
                                    str(tmp_path / "o")]) == 2
        assert "cannot read" in capsys.readouterr().err
    finally:
        ro.chmod(0o700)
        unreadable.chmod(0o600)


def test_binary_table_names_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = tmp_path / "table.json"
    b.write_bytes(bytes(range(256)) * 8)
    assert _guard.run_app(app, ["trajectory", str(sample_path()), "--table", str(b), "--out",
                                str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(b) in err and len(err.strip().splitlines()) == 1, err


def _entry(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    # where typer vendors click (typer._click), the 'click' package is made unimportable: the
    # CLI must not need it (the installed typer does not depend on it)
    block = "sys.modules['click'] = None; " if importlib.util.find_spec("typer._click") else ""
    code = (f"import sys; {block}sys.argv[0] = 'kneectl'; "
            "from kneectl.cli.app import main; main()")
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=300, env={**os.environ, **(env or {})})


def test_entry_point_without_click_and_debug_traceback(tmp_path: Path) -> None:
    r = _entry("recognize", "--nan", "abc")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr
    r = _entry("recognize", str(tmp_path / "missing.txt"), env={"KNEECTL_DEBUG": "1"})
    assert r.returncode == 2 and "Traceback" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("kneectl")


def test_outputs_never_overwrite_an_input(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    # red-team: `recognize out/frames.parquet -o out` replaced its own input
    out = tmp_path / "o"
    assert _guard.run_app(app, ["recognize", "--no-plot", "--out", str(out)]) == 0
    capsys.readouterr()
    before = (out / "frames.parquet").read_bytes()
    for args in (["recognize", str(out / "frames.parquet"), "--out", str(out)],
                 ["trajectory", str(out / "frames.parquet"), "--out", str(out)],
                 ["evaluate", str(out), "--workers", "0", "--out", str(out)],
                 ["calibrate", str(sample_path()), "--out", str(sample_path())]):
        assert _guard.run_app(app, args) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "'--out'" in err, (args, err)
        assert "overwrite the input" in err or "is also the input" in err, err
    assert (out / "frames.parquet").read_bytes() == before
    # an input beside the outputs under another name is fine
    other = tmp_path / "o2"
    other.mkdir()
    (other / "rec.txt").write_text(sample_path().read_text())
    assert _guard.run_app(app, ["recognize", str(other / "rec.txt"), "--no-plot", "--out",
                                str(other)]) == 0


def test_ctrl_c_is_one_line_exit_130(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    # red-team: typer turns the KeyboardInterrupt into a silent exit 130
    import kneectl.apps.evaluate as ev

    def interrupted(*_a: Any, **_k: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(ev, "evaluate", interrupted)
    rc = _guard.run_app(app, ["evaluate", str(sample_path()), "--workers", "0", "--out",
                              str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 130 and err.strip() == "kneectl: interrupted (Ctrl-C)", err


def test_own_red_team_values(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                             shared_data: Path) -> None:
    # --rate 1e9 ran 1e9 control periods a second of recording; a C3D trial's --mode static
    # was silently run on the time equations
    gait = shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"
    for args, needle in ((["run", "--rate", "1e9", "--duration", "1"], "--rate"),
                         (["trajectory", str(gait), "--mode", "static"], "--mode static")):
        assert _guard.run_app(app, [*args, "--out", str(tmp_path / "o")]) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "o").exists()


def test_broken_and_looping_symlinks_as_outputs(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    # own red-team: a symlink loop as --out was "internal error: RuntimeError"
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "missing" / "x")
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    for out in (dangling, loop):
        for cmd in (["recognize", "--no-plot"], ["calibrate"]):
            assert _guard.run_app(app, [*cmd, "--out", str(out)]) == 2
            err = capsys.readouterr().err
            assert "broken symbolic link" in err and "'--out'" in err, err
            assert len(err.strip().splitlines()) == 1


def test_sigterm_outside_the_loop_is_one_line_and_exit_143(
        capsys: pytest.CaptureFixture[str]) -> None:
    """A SIGTERM while a command reads or prepares (before a run's control loop installs its
    own handler) ends it with one line and 143 instead of killing it silently (red team F8)."""
    import os
    import signal

    import typer

    from kneectl.cli._guard import guard_app, run_app

    app = typer.Typer()

    @app.command()
    def slow() -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("not reached: the handler raises first")

    @app.command()
    def other() -> None:
        pass

    guard_app(app)
    old = signal.getsignal(signal.SIGTERM)
    try:
        assert run_app(app, ["slow"], prog="kneectl") == 143
    finally:
        signal.signal(signal.SIGTERM, old)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["kneectl: stopped by SIGTERM"]


@pytest.mark.parametrize("argv", [["run", "--out", "", "--duration", "0.5"],
                                  ["run", "--out=", "--duration", "0.5"],
                                  ["recognize", ""]])
def test_an_empty_value_is_refused_not_read_as_the_current_folder(tmp_path: Path,
                                                                  argv: list[str]) -> None:
    """``--out ''`` became the path ``.``: the run wrote its outputs into the current folder,
    after deleting the kneectl outputs already there (issue 21, item 10)."""
    keep = tmp_path / "summary.json"
    keep.write_text("{}")
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", *argv], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "empty value" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    assert keep.read_text() == "{}"


def test_a_replayed_manifest_with_a_bad_rate_is_one_line(tmp_path: Path) -> None:
    import json

    run_dir = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", "--duration", "0.3",
                        "--fast", "--no-status", "--out", str(run_dir)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads((run_dir / "run.json").read_text())
    m["rate_hz"] = -5
    (run_dir / "run.json").write_text(json.dumps(m))
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "replay", str(run_dir),
                        "--out", str(tmp_path / "r2")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "field 'rate_hz'" in r.stderr, r.stderr
    assert "internal error" not in r.stderr


def test_a_duration_beyond_a_day_is_refused(tmp_path: Path) -> None:
    """``--duration 1e30`` was accepted and ran until killed (issue 21, item 10)."""
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", "--duration", "1e30",
                        "--fast", "--out", str(tmp_path / "o")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "more than a day" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
