"""``kneectl run``: the closed loop on a recording, and its outputs."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.analysis._io import atomic_write_bytes
from kneectl.analysis.pipeline import sample_path
from kneectl.analysis.trajectory_run import default_table_path
from kneectl.recognition.config import load_prm_config
from kneectl.recognition.portion import Portion
from kneectl.regulation.pid import load_regulator_config
from kneectl.runtime.loop import LoopResult, run_loop
from kneectl.runtime.safety import load_safety_config
from kneectl.sensing.calibration import calibrate
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import read_recording
from kneectl.trajectory.table import CompiledTable, load_table


def run_closed_loop(path: Path | None, mass_kg: float, inject_nan_at_s: float | None,
                    fmt: str | None = None, layout: str | None = None,
                    table: Path | None = None) -> tuple[LoopResult, dict[str, Any]]:
    p = path or sample_path()
    cfg = load_prm_config()
    rec = read_recording(p, fmt)
    _, lay = resolve_layout(rec, layout)
    lp = LocalizedPressures(rec, lay)
    cal = calibrate(lp.raw, lp.available, rec.sampling_rate_hz, float(rec.t[0]), cfg.calibration,
                    source=str(p))
    tab = CompiledTable(load_table(table or default_table_path()))
    faults = {}
    if inject_nan_at_s is not None:
        faults[int(round(inject_nan_at_s * rec.sampling_rate_hz))] = "nan"
    res = run_loop(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available, tab,
                   load_regulator_config(), load_safety_config(), mass_kg, None,
                   faults_at=faults)
    res.t = res.t + float(rec.t[0])
    summary = {
        "input": str(p), "duration_s": round(rec.duration_s, 3),
        "simulated_leg": "knee test rig: thigh held vertical, Table 1 shank under gravity, "
                         "ideal motor limited to the regulator's output limit",
        "regulator": "PID (patent Eq. 23) at 1 kHz on the TG knee angle",
        "knee_rms_error_deg": None if np.isnan(res.rms_error_deg) else round(
            res.rms_error_deg, 3),
        "safe_state_s": round(float(res.safe_state.sum()) / rec.sampling_rate_hz, 3),
        "faults": [{"t": f.t, "code": f.code, "detail": f.detail} for f in res.faults],
        "loop_step_us_p50": round(float(np.percentile(res.step_us, 50)), 2),
        "loop_step_us_p99": round(float(np.percentile(res.step_us, 99)), 2),
    }
    return res, summary


def write_run(res: LoopResult, summary: dict[str, Any], out: Path) -> list[Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    out.mkdir(parents=True, exist_ok=True)
    names = np.array([p.name for p in Portion])
    table = pa.table({"t": res.t, "portion": names[res.portion.astype(np.int64)],
                      "knee_desired_deg": res.desired_deg, "knee_deg": res.knee_deg,
                      "knee_torque_flexion_nm": res.torque_nm, "safe_state": res.safe_state})
    written = []
    for name, data in (("loop.parquet", _parquet(pq, table)),
                       ("faults.jsonl", "".join(json.dumps(f) + "\n" for f in
                                                summary["faults"]).encode()),
                       ("summary.json", (json.dumps(summary, indent=2) + "\n").encode()),
                       ("loop.png", _plot(res))):
        path = out / name
        atomic_write_bytes(path, data)
        written.append(path)
    return written


def _parquet(pq: Any, table: Any) -> bytes:
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def _plot(res: LoopResult) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(12, 6), sharex=True)
    axes[0].plot(res.t, res.desired_deg, label="TG set point")
    axes[0].plot(res.t, res.knee_deg, "k--", lw=1, label="simulated knee")
    for f in res.faults:
        axes[0].axvline(f.t, color="r")
        axes[0].text(f.t, axes[0].get_ylim()[1] * 0.9, f" {f.code}", color="r", fontsize=8)
    axes[0].set_ylabel("knee flexion (deg)")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[0].set_title("closed loop PRM -> TG -> PID -> simulated knee (red: fault, safe state)",
                      fontsize=9)
    axes[1].plot(res.t, res.torque_nm, lw=0.8)
    axes[1].set_ylabel("knee torque (N·m, flexion +)")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
