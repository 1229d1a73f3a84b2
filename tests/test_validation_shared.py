"""The PRM's validation targets on ../shared/data (skipped when the data is absent)."""

from __future__ import annotations

from pathlib import Path

from kneectl.analysis.validation import validate_gaitndd, validate_gaitpdb


def test_gaitndd_heel_strikes(shared_data: Path) -> None:
    _, st = validate_gaitndd(shared_data / "physionet-gaitndd")
    assert st["controls_pooled_share"] >= 0.995
    assert st["all_worst_share"] >= 0.98
    assert st["worst_median_abs_dt_s"] <= 0.010


def test_gaitpdb_cadence_and_walking_share(shared_data: Path) -> None:
    _, st = validate_gaitpdb(shared_data / "physionet-gaitpdb")
    assert st["worst_control_diff"] <= 1.0
    assert st["worst_pd_diff"] <= 2.0
    assert st["worst_walking_share"] >= 0.99


def test_validation_report_is_written(shared_data: Path, tmp_path: Path) -> None:
    from kneectl.analysis.validation import write_validation_report

    text = write_validation_report(shared_data, tmp_path / "validation.md")
    assert "gaitndd" in text and "gaitpdb" in text
    assert (tmp_path / "validation.md").read_text() == text


def test_phase_table_reached_on_real_walk(shared_data: Path) -> None:
    # Not a target, a sanity check: real walking passes through some of Table 14's phases.
    from kneectl.analysis.pipeline import run_recognition
    from kneectl.recognition.phase import load_phase_tables

    run = run_recognition(shared_data / "physionet-gaitpdb" / "GaCo01_01.txt")
    words = set(run.result.phase.tolist())
    assert words & set(load_phase_tables()["BTW"])
