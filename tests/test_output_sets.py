"""A folder never mixes two runs (issue 21 item 7): ``kneectl run`` and ``kneectl recognize``
interrupted by SIGINT or SIGTERM at several moments - right as the folder first changes,
during the loop, during the writing of each output - leave either the previous run's files or
the new run's, never both side by side, and every file that names a run (summary.json,
run.json, report.html, frames.parquet's metadata) names the same one."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import kneectl

SRC = str(Path(kneectl.__file__).resolve().parents[1])
RUN = ["run", "--fast", "--duration", "20", "--no-status"]
RECOGNIZE = ["recognize"]

Snapshot = dict[str, tuple[int, int]]


def _cmd(args: list[str], out: Path) -> list[str]:
    return [sys.executable, "-m", "kneectl.cli.app", *args, "--out", str(out)]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]),
            "MPLBACKEND": "Agg"}


def _snapshot(folder: Path) -> Snapshot:
    out = {}
    for p in folder.iterdir():
        st = p.stat()
        out[p.name] = (st.st_ino, st.st_mtime_ns)
    return out


def _run_ids(folder: Path) -> dict[str, str | None]:
    """The run each run-naming file says wrote it (None: it names none)."""
    ids: dict[str, str | None] = {}
    for name in ("summary.json", "run.json"):
        p = folder / name
        if p.exists():
            ids[name] = json.loads(p.read_text()).get("run_id")
    if (folder / "report.html").exists():
        m = re.search(r'<meta name="kneectl-run-id" content="([0-9a-f]+)">',
                      (folder / "report.html").read_text())
        ids["report.html"] = m.group(1) if m else None
    if (folder / "frames.parquet").exists():
        import pyarrow.parquet as pq

        meta = pq.read_schema(folder / "frames.parquet").metadata or {}
        v = meta.get(b"kneectl.run_id")
        ids["frames.parquet"] = v.decode() if v else None
    return ids


def _one_run(folder: Path, before: Snapshot) -> None:
    now = _snapshot(folder)
    stale = sorted(n for n, s in now.items() if before.get(n) == s)
    new = sorted(n for n in now if n not in stale)
    assert not (stale and new), f"two runs in one folder: old {stale} beside new {new}"
    assert not [n for n in now if n.endswith(".tmp")], sorted(now)
    ids = _run_ids(folder)
    assert len(set(ids.values())) <= 1, ids
    if new:  # the new run's files all say so
        assert None not in ids.values(), ids


@pytest.fixture(scope="module")
def previous(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A whole run and a whole recognition, each in its folder (the runs interrupted below
    start from a copy)."""
    base = tmp_path_factory.mktemp("previous")
    done = {}
    for name, args in (("run", RUN), ("recognize", RECOGNIZE)):
        p = subprocess.run(_cmd(args, base / name), capture_output=True, text=True,
                           env=_env(), timeout=300)
        assert p.returncode == 0, p.stderr
        done[name] = base / name
    return done


def _changed(before: Snapshot, name: str | None) -> Callable[[Path], bool]:
    """Has ``name`` been written anew (None: has anything in the folder changed)?"""
    def test(folder: Path) -> bool:
        try:
            now = _snapshot(folder)
        except FileNotFoundError:  # a file removed while listed
            return True
        if name is None:
            return now != before
        return name in now and before.get(name) != now[name]
    return test


def _interrupt(args: list[str], src: Path, folder: Path, moment: str | None, sig: int
               ) -> tuple[Snapshot, int, bool]:
    shutil.copytree(src, folder)
    before = _snapshot(folder)
    ready = _changed(before, moment)
    proc = subprocess.Popen(_cmd(args, folder), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=_env())
    hit = False
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        if ready(folder):
            proc.send_signal(sig)
            hit = True
            break
        time.sleep(0.001)
    try:
        _, err = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode in (0, 130, 143, 3), err
    return before, proc.returncode, hit


@pytest.mark.parametrize(("moment", "sig"), [
    (None, signal.SIGTERM),             # as the folder first changes (the clearing)
    ("loop.arrows", signal.SIGINT),     # during the loop
    ("summary.json", signal.SIGTERM),   # the loop's outputs written, the figures next
    ("loop.png", signal.SIGINT),        # while report.html is made
    ("report.html", signal.SIGTERM),    # gait_cycle.png last
])
def test_an_interrupted_run_leaves_one_run_in_its_folder(
        tmp_path: Path, previous: dict[str, Path], moment: str | None, sig: int) -> None:
    before, rc, hit = _interrupt(RUN, previous["run"], tmp_path / "out", moment, sig)
    _one_run(tmp_path / "out", before)


@pytest.mark.parametrize(("moment", "sig"), [
    (None, signal.SIGINT),
    ("frames.parquet", signal.SIGTERM),
    ("summary.json", signal.SIGINT),
    ("timeline.png", signal.SIGTERM),
])
def test_an_interrupted_recognition_leaves_one_run_in_its_folder(
        tmp_path: Path, previous: dict[str, Path], moment: str | None, sig: int) -> None:
    before, rc, hit = _interrupt(RECOGNIZE, previous["recognize"], tmp_path / "out", moment,
                                 sig)
    _one_run(tmp_path / "out", before)


def test_a_run_over_a_recognition_leaves_no_recognition_file(
        tmp_path: Path, previous: dict[str, Path]) -> None:
    """run and recognize both write summary.json and report.html: a folder holds one."""
    for first, then, args in (("recognize", "run", RUN), ("run", "recognize", RECOGNIZE)):
        out = tmp_path / then
        shutil.copytree(previous[first], out)
        before = _snapshot(out)
        p = subprocess.run(_cmd(args, out), capture_output=True, text=True, env=_env(),
                           timeout=300)
        assert p.returncode == 0, p.stderr
        _one_run(out, before)
        ids = _run_ids(out)
        assert len(ids) >= 2 and len(set(ids.values())) == 1, ids


def test_every_output_is_listed_and_the_guard_uses_the_list(previous: dict[str, Path]) -> None:
    from kneectl._io import RECOGNIZE_OUTPUTS, RUN_OUTPUTS, WRITTEN_NAMES
    from kneectl.cli._guard import WRITTEN_NAMES as guarded

    assert guarded is WRITTEN_NAMES
    for name, listed in (("run", RUN_OUTPUTS), ("recognize", RECOGNIZE_OUTPUTS)):
        written = {p.name for p in previous[name].iterdir()}
        assert written <= set(listed), (name, written - set(listed))
    s, r = (json.loads((previous[n] / "summary.json").read_text()) for n in ("run", "recognize"))
    assert re.fullmatch(r"[0-9a-f]{32}", s["run_id"]) and s["run_id"] != r["run_id"]
    assert json.loads((previous["run"] / "run.json").read_text())["run_id"] == s["run_id"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", s["started_utc"])
