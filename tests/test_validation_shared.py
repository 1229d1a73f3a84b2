"""The PRM's validation targets on ../shared/data (skipped when the data is absent), and the
committed report kept in sync with freshly computed results."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kneectl.evaluation.prm import prm_cadence_section, prm_heel_strikes_section
from kneectl.reports.validation import closed_loop_section, committed_section, tg_section

REPORT = Path(__file__).resolve().parents[1] / "docs" / "validation.md"
# Sections whose committed text must equal a fresh computation (other helpers add theirs).
SYNCED_SECTIONS = {"prm-heel-strikes": prm_heel_strikes_section,
                   "prm-cadence": prm_cadence_section,
                   "closed-loop": closed_loop_section,
                   "tg": tg_section}


@pytest.mark.parametrize("key", sorted(SYNCED_SECTIONS))
def test_committed_report_matches_fresh_results(shared_data: Path, key: str) -> None:
    fresh = SYNCED_SECTIONS[key](shared_data)
    assert fresh is not None
    committed = committed_section(REPORT.read_text(), key)
    assert committed is not None, f"docs/validation.md has no section '{key}'"
    assert committed == fresh.lines, f"section '{key}' is stale: make validate"


def test_gaitndd_heel_strikes_on_test_records(shared_data: Path) -> None:
    sec = prm_heel_strikes_section(shared_data)
    assert sec is not None
    t = sec.results["summary"]["test"]
    # recall AND precision: a detector firing on every frame fails here
    assert t["controls_pooled"]["recall"] >= 0.995
    assert t["controls_pooled"]["precision"] >= 0.995
    assert t["worst_recall"] >= 0.98
    assert t["worst_precision"] >= 0.98
    assert t["worst_median_abs_dt_s"] <= 0.010 + 1e-9
    # the PRM beats the fixed-threshold baseline on the worst test record
    assert t["worst_recall"] > t["baseline_worst_recall"]
    # ... and on all test records pooled (F1: misses and false detections both count)
    assert t["all_pooled"]["f1"] > t["baseline_all_pooled"]["f1"]


def test_shipped_detector_is_the_protocols_choice(shared_data: Path) -> None:
    # prm.toml's fractions are what tune_detector picks on the tune records (nothing else)
    sec = prm_heel_strikes_section(shared_data)
    assert sec is not None
    tuning = sec.results["tuning"]
    assert tuning["chosen"] == tuning["shipped"]


def test_split_is_disjoint_and_covers_the_records(shared_data: Path) -> None:
    from kneectl.evaluation.prm_tuning import load_split, ndd_names

    sp = load_split()
    assert not set(sp.gaitndd_tune) & set(sp.gaitndd_test)
    assert not set(sp.gaitpdb_tune) & set(sp.gaitpdb_test)
    assert set(sp.gaitndd_tune) | set(sp.gaitndd_test) == set(
        ndd_names(shared_data / "physionet-gaitndd"))


def test_gaitpdb_cadence_and_walking_share(shared_data: Path) -> None:
    sec = prm_cadence_section(shared_data)
    assert sec is not None
    w = sec.results["worst"]
    assert w["test:control"]["prm"] <= 1.0
    assert w["test:pd"]["prm"] <= 2.0
    assert sec.results["worst_walking_share"] >= 0.99
    # beats the constant-cadence baseline on every test group
    for g in ("control", "pd"):
        assert w[f"test:{g}"]["prm"] < w[f"test:{g}"]["baseline_constant"]
    # strikes against the total-force reference: precision as well as recall
    rows = [r for r in sec.results["rows"] if r["group"] == "control"]
    assert min(r["precision"] for r in rows) >= 0.9
    assert min(r["recall"] for r in rows) >= 0.9


def test_validation_report_is_written(shared_data: Path, tmp_path: Path) -> None:
    from kneectl.reports.validation import write_validation_report

    keys = [("prm-heel-strikes", prm_heel_strikes_section), ("prm-cadence", prm_cadence_section)]
    text = write_validation_report(shared_data, tmp_path / "validation.md", keys)
    assert (tmp_path / "validation.md").read_text() == text
    for key, fn in keys:
        sec = fn(shared_data)
        assert sec is not None and committed_section(text, key) == sec.lines


def test_phase_table_reached_on_real_walk(shared_data: Path) -> None:
    # Which Table 14 (BTW) words the frames of the BTW and CTW portions carry on a real walk.
    # Measured, not a target: the patent's Table 14 sequence is written for its own insole; on
    # gaitpdb's heel / MP sensors the BTW portion (the first steps) carries none of its words and
    # CTW carries four of them on a minority of frames (docs/prm.md, "Phase words"). The test
    # pins this so that any change of the states or of the encoding shows up.
    from kneectl.recognition.phase import load_phase_tables
    from kneectl.recognition.portion import Portion
    from kneectl.runtime.recognition import run_recognition

    run = run_recognition(shared_data / "physionet-gaitpdb" / "GaCo01_01.txt")
    btw = load_phase_tables()["BTW"]
    phase, portion = run.result.phase, run.result.portion
    words = np.asarray(list(btw), dtype=np.int64)
    in_btw = portion == Portion.BTW
    in_ctw = portion == Portion.CTW
    assert in_btw.sum() >= 10 and in_ctw.mean() > 0.9
    assert np.all(phase > 0)  # four sensors: every frame has a phase word
    labels_btw = {btw[int(w)] for w in phase[in_btw] if int(w) in btw}
    labels_ctw = {btw[int(w)] for w in phase[in_ctw] if int(w) in btw}
    share_ctw = float(np.isin(phase[in_ctw], words).mean())
    assert labels_btw == set()
    assert labels_ctw == {"BTW_12", "BTW_13", "BTW_22", "BTW_25"}
    assert 0.05 <= share_ctw <= 0.15


def test_the_validated_mass_range_is_the_own_mass_runs(shared_data: Path) -> None:
    """`kneectl run`'s note on body masses outside the validated range names the masses the
    closed loop's own-mass runs used (gaitpdb's demographics, 70 kg where it has none)."""
    from kneectl.cli.app import VALIDATED_BODY_MASS_KG
    from kneectl.evaluation.closed_loop import DEFAULT_MASS_KG, gaitpdb_body_masses_kg

    pdb = shared_data / "physionet-gaitpdb"
    masses = gaitpdb_body_masses_kg(pdb)
    used = [masses.get(f.name.split("_")[0], DEFAULT_MASS_KG)
            for f in sorted(pdb.glob("Ga*_01.txt"))]
    assert (min(used), max(used)) == VALIDATED_BODY_MASS_KG
