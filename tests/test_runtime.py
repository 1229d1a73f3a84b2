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
    res, summary = run_closed_loop(None, 70.0, None)
    assert summary["faults"] == []
    assert res.rms_error_deg < 2.0
    assert res.knee_deg.max() > 40  # it walks: swing flexion is reached
    assert not res.safe_state.any()


def test_injected_nan_drives_to_safe_state_and_is_logged() -> None:
    res, summary = run_closed_loop(None, 70.0, 12.0)
    assert [f["code"] for f in summary["faults"]] == ["sensor_nonfinite"]
    k = int(12.0 * 100)
    assert not res.safe_state[k - 1] and res.safe_state[k:].all()  # latched from the fault on
    held = res.knee_deg[k + 50:]
    assert np.ptp(held) < 1.0  # braked: the knee holds still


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
