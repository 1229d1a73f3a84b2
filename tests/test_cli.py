from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from kneectl.resources import sample_path


def kneectl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=300)


def test_help_lists_commands() -> None:
    r = kneectl("--help")
    assert r.returncode == 0
    assert "recognize" in r.stdout and "validate" in r.stdout


def test_recognize_default_sample(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = kneectl("recognize", "--out", str(out))
    assert r.returncode == 0, r.stderr
    frames = pq.read_table(out / "frames.parquet")
    for col in ("t", "f_left_heel", "f_right_mp", "state_left_heel", "state_right_mp", "phase",
                "portion"):
        assert col in frames.column_names
    assert frames.num_rows == 4000
    events = (out / "events.csv").read_text().splitlines()
    assert events[0] == "t,foot,event"
    assert {ln.split(",")[2] for ln in events[1:]} == {"heel_strike", "toe_off"}
    summary = json.loads((out / "summary.json").read_text())
    assert 80 < summary["cadence_steps_per_min"] < 120
    assert summary["strides"]["left"]["strides"] > 20
    assert summary["calibration"]["method"] == "walking_mean"
    assert "warning" in summary["calibration"]
    assert "PKA_SIT" in summary["unavailable_events"]
    assert (out / "timeline.png").read_bytes()[:4] == b"\x89PNG"


def test_recognize_wfdb_with_format_override(tmp_path: Path) -> None:
    fixture = Path(__file__).parent / "fixtures" / "gaitndd" / "control1_30s.hea"
    r = kneectl("recognize", str(fixture), "--format", "wfdb", "--out", str(tmp_path),
                "--no-plot")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["layout"] == "gaitndd"
    assert any("phase words" in s for s in summary["not_computed"])


def _assert_one_line_error(r: subprocess.CompletedProcess[str], needle: str) -> None:
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert needle in lines[0]


def test_errors_are_one_line(tmp_path: Path) -> None:
    _assert_one_line_error(kneectl("recognize", str(tmp_path / "missing.txt"), "--out",
                                   str(tmp_path)), "no such file")
    bad = tmp_path / "data.xyz"
    bad.write_text("hello\n")
    _assert_one_line_error(kneectl("recognize", str(bad), "--out", str(tmp_path)),
                           "unknown format")
    lines = sample_path().read_text().splitlines()[:1500]
    lines[-1] = lines[-1][:20]
    trunc = tmp_path / "trunc.txt"
    trunc.write_text("\n".join(lines) + "\n")
    _assert_one_line_error(kneectl("recognize", str(trunc), "--format", "gaitpdb", "--out",
                                   str(tmp_path)), "truncated")
    short = tmp_path / "short.txt"
    short.write_text("\n".join(lines[:100]) + "\n")
    _assert_one_line_error(kneectl("recognize", str(short), "--out", str(tmp_path)),
                           "too short")
    _assert_one_line_error(kneectl("recognize", "--layout", "nope", "--out", str(tmp_path)),
                           "unknown layout")


def test_failed_run_keeps_previous_outputs(tmp_path: Path) -> None:
    assert kneectl("recognize", "--out", str(tmp_path), "--no-plot").returncode == 0
    before = (tmp_path / "summary.json").read_text()
    r = kneectl("recognize", str(tmp_path / "missing.txt"), "--out", str(tmp_path))
    assert r.returncode != 0
    assert (tmp_path / "summary.json").read_text() == before


def test_bad_config_names_file_and_field(tmp_path: Path) -> None:
    cfg = tmp_path / "prm.toml"
    cfg.write_text('prosthetic_side = "middle"\n')
    _assert_one_line_error(kneectl("recognize", "--config", str(cfg), "--out", str(tmp_path)),
                           "prm.toml: field")


def test_run_says_when_the_controller_never_took_the_knee_over(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A run shorter than the start-up calibration (a gait-lab trial of 2-3 s) holds the knee
    throughout: `run` says so on stderr, instead of a bare 'knee tracking n/a'; a run that
    engages says nothing of it."""
    from kneectl.cli._guard import run_app
    from kneectl.cli.app import app

    assert run_app(app, ["run", "--duration", "3", "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert "never took the knee over (the start-up calibration had not finished)" in err
    assert run_app(app, ["run", "--duration", "10", "--out", str(tmp_path / "b")]) == 0
    assert "never took the knee over" not in capsys.readouterr().err


def test_run_holds_a_recordings_non_finite_samples_by_default(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A NaN at frame 0 (issue 10: it must not stop the controller by default): held at the
    next finite value, said on stderr and in summary.json; --nan error refuses the file."""
    import numpy as np

    from kneectl.cli._guard import run_app
    from kneectl.cli.app import app

    rows = np.loadtxt(sample_path())
    rows[0, 1] = np.nan
    rows[1500:1510, 9] = np.inf
    f = tmp_path / "nan.txt"
    np.savetxt(f, rows, fmt="%.6g", delimiter="\t")
    out = tmp_path / "o"
    assert run_app(app, ["run", str(f), "--duration", "20", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: 11 non-finite sample(s) held (first: channel 'L1' frame 0" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["input_nonfinite_samples"]["held"] == 11 and not s["buckled"]
    assert run_app(app, ["run", str(f), "--nan", "error", "--out", str(tmp_path / "e")]) == 2
    assert "non-finite sample at frame 0" in capsys.readouterr().err


def test_run_shorter_than_one_control_period_is_refused(tmp_path: Path) -> None:
    r = kneectl("run", "--duration", "0.0001", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "less than one control period" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o" / "summary.json").exists()


def test_python_dash_m_kneectl_is_the_command() -> None:
    """``python -m kneectl`` runs the same command line (it had no ``__main__``)."""
    import kneectl

    ok = subprocess.run([sys.executable, "-m", "kneectl", "version"], capture_output=True,
                        text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout.strip() == kneectl.__version__, ok.stderr
    bad = subprocess.run([sys.executable, "-m", "kneectl", "run", "--duration", "x"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
