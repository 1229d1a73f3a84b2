"""``kneectl recognize``: the PRM's outputs for one whole recording (the run itself is
:func:`kneectl.runtime.recognition.run_recognition`)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from kneectl._io import atomic_write_bytes, clear_outputs, new_run_id
from kneectl.recognition.gait_events import cadence_steps_per_min
from kneectl.recognition.phase import load_phase_tables
from kneectl.recognition.portion import Portion
from kneectl.runtime.recognition import RecognitionRun
from kneectl.sensing.calibration import SPIKE_FACTOR
from kneectl.sensing.layouts import SENSOR_NAMES
from kneectl.sensing.recording import Recording

__all__ = ["events_csv", "frames_table", "input_warnings", "nonfinite_report", "summary",
           "write_outputs"]

MAX_STRIDE_S = 4.0


def _strides(times: np.ndarray) -> dict[str, float | int | None]:
    d = np.diff(np.asarray(times, float))
    d = d[d <= MAX_STRIDE_S]
    return {"heel_strikes": int(len(times)), "strides": int(d.size),
            "median_stride_s": round(float(np.median(d)), 4) if d.size else None}


def nonfinite_report(run: RecognitionRun) -> dict[str, Any]:
    """What was done about non-finite input samples (``--nan hold``: held and flagged)."""
    n = int(run.recording.meta.get("repaired_samples", 0))
    out: dict[str, Any] = {"policy": "hold", "held": n}
    if n:
        out["first"] = run.recording.meta.get("repaired_first", "")
        out["note"] = ("non-finite samples replaced by the previous finite value of their "
                       "channel (the first finite one at the start); events near them are "
                       "less certain")
    return out


def summary(run: RecognitionRun) -> dict[str, Any]:
    rec, res = run.recording, run.result
    (hl, hr) = run.heel_strike_times
    cad, n_int = cadence_steps_per_min(hl, hr)
    fs = rec.sampling_rate_hz
    codes, counts = np.unique(res.portion, return_counts=True)
    seconds = {Portion(int(c)).name: round(float(n) / fs, 3) for c, n in zip(codes, counts,
                                                                            strict=True)}
    not_computed = []
    missing = [SENSOR_NAMES[j] for j in range(4) if not run.pressures.available[j]]
    if missing:
        not_computed.append(f"sensor states of {', '.join(missing)} (no such sensor in layout "
                            f"'{run.layout_name}')")
        not_computed.append("phase words (block 122 needs all four sensors)")
    cal = run.calibration
    cal_info: dict[str, Any] = {"method": cal.method, "zero": list(cal.zero),
                                "weight": cal.weight, "span_s": list(cal.span_s),
                                "units": rec.meta.get("units", "")}
    if cal.method == "body_weight":
        cal_info["source"] = rec.meta.get("body_weight_source", "")
    if cal.method == "walking_mean":
        cal_info["warning"] = ("no quiet-standing span found: weight value is the mean "
                               "four-sensor total over the recording (documented fallback)")
    btw = load_phase_tables().get("BTW", {})
    btw_phase_frames = int(np.isin(res.phase, np.asarray(list(btw), dtype=np.int64)).sum())
    return {
        "input": str(rec.path),
        "format": rec.source_format,
        "layout": run.layout_name,
        "sampling_rate_hz": fs,
        "n_frames": rec.n_frames,
        "duration_s": round(rec.duration_s, 3),
        "repaired_samples": int(rec.meta.get("repaired_samples", 0)),
        "nonfinite_samples": nonfinite_report(run),
        "calibration": cal_info,
        "cadence_steps_per_min": None if np.isnan(cad) else round(cad, 3),
        "cadence_step_intervals": n_int,
        "strides": {"left": _strides(hl), "right": _strides(hr)},
        "toe_offs": {"left": int(res.toe_off[:, 0].sum()), "right": int(res.toe_off[:, 1].sum())},
        "seconds_per_portion": seconds,
        "frames_in_table14_btw_phases": btw_phase_frames,
        "prosthetic_side": run.config.prosthetic_side,
        "unavailable_events": run.report.unavailable_events,
        "surrogates_used": run.report.surrogates_used,
        "disabled_rules": run.report.disabled_rules,
        "skipped_corroborating_events": run.report.skipped_corroborating,
        "not_computed": not_computed,
        "implausible_samples": {"held": run.implausible_held,
                                "first": run.implausible_first or None,
                                "rule": f"beyond {SPIKE_FACTOR:g} x the channel's 99th "
                                        "percentile of |value|: held at the previous sample"},
        "warnings": input_warnings(rec) + ([
            f"{run.implausible_held} implausible sample(s) held (first: "
            f"{run.implausible_first}; more than {SPIKE_FACTOR:g} x the channel's 99th "
            "percentile)"] if run.implausible_held else []),
    }


def input_warnings(rec: Recording) -> list[str]:
    """What the reader changed or left out of the input (events outside a C3D trial ...)."""
    text = rec.meta.get("warnings", "")
    return [w for w in text.split(" | ") if w] if text else []


def events_csv(run: RecognitionRun) -> str:
    rows: list[tuple[float, str, str]] = []
    (hl, hr), (tl, tr) = run.heel_strike_times, run.toe_off_times
    for foot, times, ev in (("left", hl, "heel_strike"), ("right", hr, "heel_strike"),
                            ("left", tl, "toe_off"), ("right", tr, "toe_off")):
        rows += [(float(t), foot, ev) for t in times]
    rows.sort()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t", "foot", "event"])
    for t, foot, ev in rows:
        w.writerow([f"{t:.4f}", foot, ev])
    return buf.getvalue()


def frames_table(run: RecognitionRun) -> Any:
    import pyarrow as pa

    res = run.result
    cols: dict[str, Any] = {"t": run.recording.t}
    for j, name in enumerate(SENSOR_NAMES):
        cols[f"f_{name}"] = res.f[:, j]
    for j, name in enumerate(SENSOR_NAMES):
        cols[f"state_{name}"] = res.states[:, j].astype(np.int8)
    cols["phase"] = res.phase.astype(np.int64)
    names = np.array([p.name for p in Portion])
    cols["portion"] = names[res.portion.astype(np.int64)]
    cols["cadence_steps_per_min"] = res.cadence_steps_per_min
    table = pa.table(cols)
    meta = {b"kneectl.normalized_units": b"fraction of the standing four-sensor total",
            b"kneectl.state_labels": b"patent Tables 9-12 decimal labels; -1 = no sensor",
            b"kneectl.phase": b"40-bit phase word (Table 14 layout); 0 = unavailable"}
    return table.replace_schema_metadata(meta)


def write_outputs(run: RecognitionRun, out_dir: str | Path, plot: bool = True,
                  window: tuple[float, float] | None = None, band: Any = None) -> list[Path]:
    """Write frames.parquet, events.csv, summary.json (and timeline.png, report.html: the
    zoom ``window`` in s; gait_cycle.png when the input has knee angles, ``band`` its
    normative band, default the packaged one); each file atomically, after removing every
    file an earlier recognition or run may have left (:func:`kneectl._io.clear_outputs`);
    summary.json, frames.parquet's metadata and report.html carry the ``run_id``."""
    import pyarrow.parquet as pq

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # every file an earlier recognition (or run) may have left, before any is written: an
    # interrupted one leaves its own files only, each naming its run_id
    clear_outputs(out)
    ident = new_run_id()
    written = []
    buf = io.BytesIO()
    table = frames_table(run)
    pq.write_table(table.replace_schema_metadata(
        {**table.schema.metadata, b"kneectl.run_id": ident["run_id"].encode()}), buf)
    atomic_write_bytes(out / "frames.parquet", buf.getvalue())
    written.append(out / "frames.parquet")
    atomic_write_bytes(out / "events.csv", events_csv(run).encode())
    written.append(out / "events.csv")
    summ = {**ident, **summary(run)}
    atomic_write_bytes(out / "summary.json",
                        (json.dumps(summ, indent=2, allow_nan=False) + "\n").encode())
    written.append(out / "summary.json")
    if plot:
        from kneectl.apps.plots import gait_cycle_png, report_html, timeline_png

        png = timeline_png(run, window)
        atomic_write_bytes(out / "timeline.png", png)
        written.append(out / "timeline.png")
        gait = gait_cycle_png(run, band)
        cycles = gait[0]
        atomic_write_bytes(out / "report.html", report_html(run, summ, window, png, band,
                                                            gait))
        written.append(out / "report.html")
        if cycles is not None:
            atomic_write_bytes(out / "gait_cycle.png", cycles[0])
            written.append(out / "gait_cycle.png")
        else:  # no knee angle in this input: not an earlier recording's figure either
            (out / "gait_cycle.png").unlink(missing_ok=True)
    return written
