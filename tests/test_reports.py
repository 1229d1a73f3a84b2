"""report.html of `kneectl run` and `kneectl trajectory` (issue 12 item 4), the one cadence
figure of every output, and --window clipped to the recording."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from kneectl.apps.recognize import summary
from kneectl.cli._guard import run_app
from kneectl.cli.app import app
from kneectl.reports.gait import GaitSeries, clip_window, report_html, stride_stats
from kneectl.resources import sample_path
from kneectl.runtime.recognition import run_recognition


def _self_contained(doc: str) -> None:
    assert doc.startswith("<!DOCTYPE html>")
    assert not re.search(r"(src|href)=\"(?!data:)", doc)  # nothing fetched from elsewhere
    assert "<script" not in doc


def _sections(doc: str) -> None:
    for needle in ("Cadence of steady walking", "stride time (s)", "stance time (s)",
                   "swing time (s)", "symmetry index", "Time per portion of locomotion",
                   "Heel strikes and toe-offs", "Faults"):
        assert needle in doc, needle


def test_run_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert run_app(app, ["run", "--duration", "14", "--side", "left", "--window", "6:30",
                         "--inject-nan-at", "9", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "--window 6:30 clipped to the recording: 6.00:13.99 s" in err  # 14 s run
    doc = (out / "report.html").read_text()
    _self_contained(doc)
    _sections(doc)
    assert "Knee set point, angle and torque, 6.00-13.99 s" in doc
    # cadence, gait cycle, window, whole run
    assert doc.count("data:image/png;base64,") == 4
    assert "Gait cycle: knee angle, torque and moment per % gait cycle" in doc
    assert "left side:" in doc and "safe state" in doc  # the NaN's safe state drops a stride
    assert (out / "gait_cycle.png").read_bytes().startswith(b"\x89PNG")
    s = json.loads((out / "summary.json").read_text())
    assert s["prosthetic_side"] == "left"
    assert json.loads((out / "run.json").read_text())["prm"]["prosthetic_side"] == "left"
    # the injected NaN is a fault in the report's table
    codes = {f["code"] for f in s["faults"]}
    assert codes and all(c in doc for c in codes)
    # strikes and toe-offs: the controller's contact edges, each listed once
    import pyarrow.parquet as pq

    log = pq.read_table(out / "loop.parquet", columns=["contact", "contact_other"])
    edges = sum(int(np.abs(np.diff(log.column(c).to_numpy().astype(int))).sum())
                for c in ("contact", "contact_other"))
    n = doc.count("heel strike</td>") + doc.count("toe-off</td>")
    assert n == edges and n >= 24  # 8.5 s of walking at ~97 steps/min, both feet


def test_run_side_and_config_are_validated(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "prm.toml"
    bad.write_text('prosthetic_side = "up"\n')
    assert run_app(app, ["run", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "prosthetic_side" in err and len(err.strip().splitlines()) == 1
    assert run_app(app, ["run", "--side", "up", "--out", str(tmp_path / "o")]) == 2
    assert "--side" in capsys.readouterr().err


def test_trajectory_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "tr"
    assert run_app(app, ["trajectory", str(sample_path()), "--window", "10:16", "--mass", "80",
                         "--out", str(out)]) == 0
    doc = (out / "report.html").read_text()
    _self_contained(doc)
    _sections(doc)
    assert "Knee angle and moment, 10.00-16.00 s" in doc and "80 kg" in doc
    run = run_recognition(sample_path())
    (hl, hr), (tl, tr) = run.heel_strike_times, run.toe_off_times
    assert doc.count("heel strike</td>") == hl.size + hr.size
    assert doc.count("toe-off</td>") == tl.size + tr.size


def test_trajectory_report_on_c3d_events(tmp_path: Path, shared_data: Path) -> None:
    f = shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"
    out = tmp_path / "tr"
    assert run_app(app, ["trajectory", str(f), "--out", str(out)]) == 0
    doc = (out / "report.html").read_text()
    assert "(from EVENT group)" in doc and "toe-off</td>" in doc
    assert "nan kg" not in doc  # a NaN PROCESSING:Bodymass is "not entered", no warning


def test_one_cadence_everywhere(tmp_path: Path) -> None:
    # red-team: the timeline said "cadence median" (of the running estimate), the report the
    # steady-walking cadence of summary.json - two different figures
    assert run_app(app, ["recognize", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    doc = (tmp_path / "report.html").read_text()
    cad = f"{s['cadence_steps_per_min']:.1f}"
    assert f"Cadence of steady walking: <b>{cad}</b>" in doc
    assert "median" not in doc.split("Cadence of steady walking")[1].split("</p>")[0].replace(
        "their median", "")
    from kneectl.apps.plots import _stride_line

    assert _stride_line(run_recognition(sample_path())).startswith(f"cadence {cad} steps/min")


def test_window_clipping() -> None:
    t = np.linspace(2.0, 12.0, 101)
    assert clip_window((0.0, 5.0), t) == ((2.0, 5.0), "--window 0:5 clipped to the recording: "
                                                      "2.00:5.00 s")
    assert clip_window((3.0, 5.0), t) == ((3.0, 5.0), "")
    assert clip_window(None, t) == ((2.0, 10.0), "")


def test_stride_stats_from_times_and_empty_series() -> None:
    st = stride_stats({"left": np.array([0.0, 1.0, 2.0]), "right": np.array([0.5, 1.5, 2.5])},
                      {"left": np.array([0.6, 1.6]), "right": np.array([1.1, 2.1])})
    assert st["left"]["stride"]["mean_s"] == 1.0 and st["left"]["stance"]["mean_s"] == 0.6
    assert st["symmetry_index_percent"]["stride"] == 0.0
    # a series without any event still renders (no strides, n/a everywhere)
    t = np.linspace(0, 3, 301)
    empty = GaitSeries("x", "x", t, np.zeros(t.size, dtype=np.int64), np.full(t.size, np.nan),
                       {}, {})
    doc = report_html(empty).decode()
    _self_contained(doc)
    assert "<b>n/a</b>" in doc


def test_recognize_report_uses_the_summary(tmp_path: Path) -> None:
    run = run_recognition(sample_path())
    from kneectl.apps.plots import report_html as recognize_report

    doc = recognize_report(run, summary(run), (5.0, 12.0)).decode()
    _self_contained(doc)
    _sections(doc)


def test_an_interrupted_closed_loop_report_stops_its_runs_at_once(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C or SIGTERM in the parent of the closed-loop report's pool: no run continues (a
    worker whose run gets no signal used to finish it, and the next one it had been handed:
    a minute or more before the command exited)."""
    import multiprocessing
    import signal
    import time

    from kneectl.evaluation import closed_loop as cl

    if multiprocessing.get_start_method() != "fork":
        pytest.skip("the stand-in runs reach the workers by fork only")

    def endless(*a: object) -> object:
        time.sleep(300)  # a run that never ends on its own, and gets no signal
        raise AssertionError("not stopped")

    def alarm(*a: object) -> None:
        raise KeyboardInterrupt("test")

    monkeypatch.setattr(cl, "_record", endless)
    old = signal.signal(signal.SIGALRM, alarm)
    t0 = time.monotonic()
    signal.setitimer(signal.ITIMER_REAL, 1.5)
    try:
        with pytest.raises(KeyboardInterrupt):
            cl._map_records([(Path("x.txt"), 70.0, "right", False)] * 6)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
    assert time.monotonic() - t0 < 30.0
    deadline = time.monotonic() + 10.0
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in multiprocessing.active_children() if p.is_alive()]
