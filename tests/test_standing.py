"""A person standing still is read as standing (issue 20, item 1): the PDS reader, the plates'
zero, a saved calibration for insoles, and the strike rule that a weight shift is no step."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kneectl.errors import CalibrationError, InputError
from kneectl.recognition.config import load_prm_config
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import PhaseRecognizer, recognize_batch
from kneectl.reports import standing
from kneectl.resources import sample_path
from kneectl.runtime.recognition import run_recognition
from kneectl.sensing.calibration import Calibration, calibrate
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import detect_format, read_pds
from tests.conftest import FIXTURES, REPO

PDS = FIXTURES / "pds" / "PDS13CF2_25s_grf.txt"


def kneectl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=300)


def test_pds_file_is_detected_and_split_between_heel_and_mp() -> None:
    assert detect_format(PDS) == "pds"
    rec = read_pds(PDS)
    assert rec.sampling_rate_hz == pytest.approx(100.0) and rec.n_frames == 2500
    a = np.genfromtxt(PDS, names=True, delimiter="\t")
    for side in ("L", "R"):
        heel, mp = rec.channels[f"{side}_heel"], rec.channels[f"{side}_mp"]
        # the lever rule keeps the plate's force, and both sites carry some of a standing foot
        np.testing.assert_allclose(heel + mp, a[f"{side}GRF_Y"], rtol=1e-12)
        assert heel.min() > 0 and mp.min() > 0
    # the other reading of the AP axis moves load from one site to the other, not the total
    rev = read_pds(PDS, forward_sign=-1.0)
    assert not np.allclose(rev.channels["L_heel"], rec.channels["L_heel"])
    np.testing.assert_allclose(rev.channels["L_heel"] + rev.channels["L_mp"], a["LGRF_Y"],
                               rtol=1e-12)


def _recognize(path: Path, variant: str = "kneectl") -> dict[str, object]:
    return standing.trial_row(path, variant)


def test_a_standing_fixture_is_standing_with_no_step() -> None:
    row = _recognize(PDS)
    assert row["refused"] is None
    assert row["sta_share"] == 1.0 and row["heel_strikes"] == 0 and row["cadence"] is None


def test_weight_shifts_are_no_strikes_and_both_faces_agree() -> None:
    """A weight shift of the fixture (foam, eyes closed: a foot fall at 15.3 s, a heel rise at
    20.2 s) passes the contact detectors; the strike rule keeps it from being a step, in the
    streaming and the batch face alike."""
    rec = read_pds(PDS)
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    base = load_prm_config()
    results = {}
    for share in (base.gait_events.swing_max_share, 1.0):
        cfg = base.model_copy(update={"gait_events": base.gait_events.model_copy(
            update={"swing_max_share": share})})
        cal = calibrate(lp.raw, lp.available, 100.0, 0.0, cfg.calibration, zero=(0.0,) * 4)
        res, _ = recognize_batch(cfg, cal, 100.0, lp.raw, lp.available)
        prm = PhaseRecognizer(cfg, cal, 100.0, lp.available)
        hs = np.array([prm.step(tuple(float(v) for v in row)).heel_strike
                       for row in lp.raw])
        np.testing.assert_array_equal(hs, res.heel_strike)
        results[share] = int(res.heel_strike.sum())
    assert results[base.gait_events.swing_max_share] == 0
    assert results[1.0] >= 1  # the rule is what stops them (the test can fail)


def test_insoles_standing_throughout_need_the_saved_zero(tmp_path: Path) -> None:
    """An insole recording of someone standing throughout (the fixture's forces plus each
    sensor's unloaded offset): without a calibration its zero values are guessed from the
    standing load; with `--calibration` they are the saved ones and the PRM reads standing."""
    rec = read_pds(PDS)
    offsets = (31.0, 12.0, 25.0, 8.0)
    cols = [rec.channels[c] + o for c, o in
            zip(("L_heel", "L_mp", "R_heel", "R_mp"), offsets, strict=True)]
    csv = tmp_path / "standing.csv"
    rows = ["t,fr1,fr2,fr3,fr4"] + [
        f"{rec.t[i]:.2f}," + ",".join(f"{c[i]:.3f}" for c in cols) for i in range(rec.n_frames)]
    csv.write_text("\n".join(rows) + "\n")
    cal = tmp_path / "cal.toml"
    cal.write_text('source = "a walk"\nmethod = "quiet_standing"\nweight = 600.0\n'
                   f"zero = [{', '.join(str(v) for v in offsets)}]\nspan_s = [0.0, 10.0]\n")
    with pytest.raises(CalibrationError, match="never unloads"):
        run_recognition(csv)  # refused, not guessed from the standing load
    saved = Calibration(offsets, 600.0, "quiet_standing", (0.0, 10.0))
    run = run_recognition(csv, saved=saved)
    assert run.calibration.zero == offsets and run.calibration.method == "quiet_standing"
    assert np.all(run.result.portion == int(Portion.STA))
    assert not run.result.heel_strike.any()
    out = tmp_path / "out"
    r = kneectl("recognize", str(csv), "--calibration", str(cal), "--out", str(out),
                "--no-plot")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["seconds_per_portion"] == {"STA": 25.0}
    assert s["cadence_steps_per_min"] is None
    assert s["calibration"]["zero"] == list(offsets)


def test_a_saved_calibration_without_a_quiet_stance_keeps_its_weight() -> None:
    """A walk with no quiet stance (the bundled gaitpdb sample calibrates by its walking
    mean): the saved weight value is used."""
    saved = Calibration((0.0,) * 4, 777.0, "quiet_standing", (0.0, 10.0))
    run = run_recognition(sample_path(), saved=saved)
    assert run.calibration.method == "saved" and run.calibration.weight == 777.0
    assert run.calibration.zero == (0.0,) * 4


@pytest.mark.parametrize("text, what", [
    ("Time\tRGRF_Y\tLGRF_Y\tRCOP_X\n0\t1\t2\t3\n", "no column LCOP_X"),
    ("Time\tRGRF_Y\tLGRF_Y\tRCOP_X\tLCOP_X\n0\t1\t2\t3\t4\n0.01\t1\t2\n", "PDS"),
    ("Time\tRGRF_Y\tLGRF_Y\tRCOP_X\tLCOP_X\n0\t1\t2\t3\tx\n", "PDS"),
])
def test_bad_pds_files_are_one_line_errors(tmp_path: Path, text: str, what: str) -> None:
    p = tmp_path / "PDS99OR1grf.txt"
    p.write_text(text)
    with pytest.raises(InputError, match=what) as info:
        read_pds(p)
    assert "\n" not in str(info.value) and str(p) in str(info.value)
    r = kneectl("recognize", str(p), "--format", "pds", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_standing_doc_matches_a_fresh_run_and_meets_the_bars(shared_data: Path) -> None:
    res = standing.results(shared_data)
    committed = json.loads((REPO / "docs" / "standing.json").read_text())
    assert res == committed, "docs/standing.json is stale: run make standing-doc"
    assert (REPO / "docs" / "standing.md").read_text() == standing.render(res)
    mine = [r for r in res["rows"] if r["variant"] == "kneectl"]
    assert len(mine) == 12
    assert all(standing.passes(r) for r in mine), [r for r in mine if not standing.passes(r)]
    # and on the other reading of the plates' axis
    assert all(standing.passes(r) for r in res["rows"] if r["variant"] == "reversed AP")


def test_calibrate_on_plates_writes_their_zero(tmp_path: Path) -> None:
    """`kneectl calibrate` on a PDS trial keeps the plates' 0 N zero (the layout's), the weight
    from the quiet stance; it used to estimate zeros of ~100 N from the standing load."""
    out = tmp_path / "cal.toml"
    r = kneectl("calibrate", str(PDS), "--out", str(out))
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "zero = [0.0, 0.0, 0.0, 0.0]" in text
    weight = float(text.split("weight = ")[1].split("\n")[0])
    a = np.genfromtxt(PDS, names=True, delimiter="\t")
    assert weight == pytest.approx(float(np.mean(a["LGRF_Y"] + a["RGRF_Y"])), rel=0.03)


@pytest.mark.parametrize("body, what", [
    ('weight = -5.0\nzero = [0.0, 0.0, 0.0, 0.0]', "field 'weight'"),
    ('weight = 600.0\nzero = [0.0, 0.0, 0.0, nan]', "field 'zero.3'"),
    ('weight = 600.0\nzero = [5000.0, 0.0, 0.0, 0.0]', "saved zero of fr1"),
])
def test_a_saved_calibration_that_cannot_be_this_recordings_is_refused(
        tmp_path: Path, body: str, what: str) -> None:
    cal = tmp_path / "cal.toml"
    cal.write_text(f'source = "x"\nmethod = "quiet_standing"\n{body}\nspan_s = [0.0, 1.0]\n')
    r = kneectl("recognize", str(PDS), "--calibration", str(cal), "--out", str(tmp_path / "o"),
                "--no-plot")
    assert r.returncode == 2 and what in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_header_only_pds_file_says_so(tmp_path: Path) -> None:
    p = tmp_path / "PDS99OR1grf.txt"
    p.write_text("Time\tRGRF_Y\tLGRF_Y\tRCOP_X\tLCOP_X\n")
    with pytest.raises(InputError, match="no data rows"):
        read_pds(p)


def test_a_lifted_foot_does_not_move_where_the_foot_stands(tmp_path: Path) -> None:
    """The foot's place on the plate comes from its COP while loaded: a plate that reads COP
    0 while its foot is lifted leaves the loaded frames' heel/MP split as it was."""
    lines = PDS.read_text().splitlines()
    head = lines[0].split("\t")
    f, c = head.index("LGRF_Y"), head.index("LCOP_X")
    rows = [ln.split("\t") for ln in lines[1:]]
    for r in rows[1000:1500]:
        r[f], r[c] = "0.0", "0.0"
    p = tmp_path / "PDS99OR1grf.txt"
    p.write_text("\n".join([lines[0]] + ["\t".join(r) for r in rows]) + "\n")
    a, b = read_pds(PDS), read_pds(p)
    keep = np.r_[0:1000, 1500:2500]
    np.testing.assert_allclose(b.channels["L_heel"][keep], a.channels["L_heel"][keep],
                               rtol=0.02)
