"""The closed loop and the safety supervisor."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from kneectl.analysis.run_outputs import run_closed_loop
from kneectl.runtime.safety import SafetyConfig, SafetySupervisor


def test_closed_loop_on_bundled_recording_tracks_without_faults() -> None:
    # measured: rig 0.88 deg, walking leg 1.0 deg against the set point
    for leg, rms_max in (("rig", 1.5), ("walking", 1.5)):
        res, summary = run_closed_loop(None, None, None, leg=leg)
        assert summary["faults"] == [], leg
        assert res.rms_error_deg < rms_max, leg
        assert res.knee_deg.max() > 40  # it walks: swing flexion is reached
        assert not res.safe_state.any()
    assert res.thigh_deg is not None and res.grf_vertical_n is not None
    # the thigh swings like a walking thigh, the foot carries the body weight in stance
    walking = res.t > 3.0
    assert 30 < np.ptp(res.thigh_deg[walking]) < 45
    assert 0.9 * 83 * 9.81 < res.grf_vertical_n.max() < 1.5 * 83 * 9.81
    assert 0.3 < np.mean(res.grf_vertical_n[walking] > 0) < 0.8  # stance share of the time


def test_injected_nan_drives_to_safe_state_and_is_logged() -> None:
    res, summary = run_closed_loop(None, 70.0, 12.0, leg="rig")
    assert [f["code"] for f in summary["faults"]] == ["sensor_nonfinite"]
    k = int(12.0 * 100)
    assert not res.safe_state[k - 1] and res.safe_state[k:].all()  # latched from the fault on
    held = res.knee_deg[k + 50:]
    assert np.ptp(held) < 1.0  # braked: the knee holds still


def test_safe_state_holds_the_walking_leg_under_load() -> None:
    res, summary = run_closed_loop(None, None, 12.0, leg="walking")
    assert [f["code"] for f in summary["faults"]] == ["sensor_nonfinite"]
    k = int(12.0 * 100)
    assert res.safe_state[k:].all()
    # the amputee walks on: the brake (600 N·m/rad) yields under body weight and the thigh's
    # swing but the knee neither buckles nor swings freely
    hold = res.knee_deg[k]
    assert np.max(np.abs(res.knee_deg[k:] - hold)) < 12.0
    assert res.knee_deg[k:].max() < 30.0


def test_walking_leg_on_whole_gaitpdb_recordings(shared_data: Path) -> None:
    # the three that buckled first without the TG's contact gate: a turn, a stop, a PD shuffle
    for name in ("GaCo02_01.txt", "GaCo06_01.txt", "GaPt07_01.txt"):
        res, summary = run_closed_loop(shared_data / "physionet-gaitpdb" / name, 70.0, None)
        assert summary["faults"] == [], name
        assert res.rms_error_deg < 2.0, name
        # measured 3-7 %: bursts at weight acceptance and pre-swing
        assert summary["knee_torque_saturated_s"] < 0.1 * summary["duration_s"], name
        assert res.rms_error_vs_tg_deg < 2.5, name


def test_walking_leg_needs_total_foot_forces(gaitndd_fixture: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", str(gaitndd_fixture),
                        "--out", "/tmp/kneectl-test-walking"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1 and "--leg rig" in r.stderr


def test_supervisor_trips_on_range_error_and_saturation() -> None:
    sup = SafetySupervisor(SafetyConfig(), 0.001)
    assert sup.check(0.0, 0.2, 0.2, 0.0, 5.0, 80.0, True) == 5.0
    tau = sup.check(0.001, 0.2, -0.5, 1.0, 5.0, 80.0, True)
    assert sup.safe and sup.log[0].code == "angle_out_of_range"
    assert tau == 80.0  # braking back towards the held angle (0.2 rad), within the limit
    sup2 = SafetySupervisor(SafetyConfig(saturation_s=0.01), 0.001)
    for k in range(20):
        sup2.check(k * 0.001, 0.5, 0.4, 0.0, 80.0, 80.0, True)
    assert sup2.log and sup2.log[0].code == "torque_saturated"
    sup3 = SafetySupervisor(SafetyConfig(), 0.001)
    sup3.check(0.0, math.nan, 0.1, 0.0, 1.0, 80.0, True)
    assert sup3.log[0].code == "sensor_nonfinite"


def test_run_cli_writes_outputs(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", "--out", str(tmp_path),
                        "--inject-nan-at", "20"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    faults = [json.loads(ln) for ln in (tmp_path / "faults.jsonl").read_text().splitlines()]
    assert faults and faults[0]["code"] == "sensor_nonfinite" and faults[0]["t"] == 20.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["safe_state_s"] > 19
    for name in ("loop.parquet", "loop.png"):
        assert (tmp_path / name).exists()


def test_every_regulator_walks_the_leg() -> None:
    import pytest

    from kneectl.errors import InputError

    rms = {}
    for reg in ("pid", "adaptive", "measured-moment", "impedance"):
        res, summary = run_closed_loop(None, None, None, leg="walking", regulator=reg)
        assert summary["faults"] == [], reg
        assert res.knee_deg.max() > 40, reg
        rms[reg] = res.rms_error_deg
    # the position loops track to about a degree; impedance about the trajectory is softer
    assert max(rms["pid"], rms["adaptive"], rms["measured-moment"]) < 1.5
    assert rms["pid"] < rms["impedance"] < 5.0
    with pytest.raises(InputError, match="unknown regulator"):
        run_closed_loop(None, None, None, regulator="bang-bang")
    with pytest.raises(InputError, match="unknown TG mode"):
        run_closed_loop(None, None, None, tg_mode="spline")
