"""The PRM on the real recordings in ``../shared/data``: the sections of the validation report.

The report (docs/validation.md, written by :mod:`kneectl.reports.validation`) is a list of
**sections**. A section function takes the data folder and returns a :class:`Section` - its
results as plain data and its rendered Markdown lines - or None when its data is absent. To add
a section: write ``my_section(data) -> Section | None`` (compute, then render) and list it in
:data:`kneectl.reports.validation.SECTIONS`; keep run-dependent text (timings, paths) out of
section lines.

PRM sections (computed by :mod:`kneectl.evaluation.prm_tuning`):

* ``prm-heel-strikes``: gaitndd (raw 300 Hz footswitch records), detected left heel strikes and
  toe-offs against the record's ``.ts``; matched-event metrics (recall, precision, F1, timing
  errors) per record, pooled and worst, on the test and the tune records of the fixed split,
  beside the fixed-threshold baseline tuned on the same records.
* ``prm-cadence``: gaitpdb (100 Hz insoles), cadence from the PRM's heel strikes against the
  same cadence definition applied to heel strikes found offline on the total-force columns 18-19
  (a rise above 10 % of the foot's 95th-percentile total after at least 0.1 s below it), beside
  two baselines: the fixed-threshold detector's cadence and a constant (the mean reference
  cadence of the tune records).
* both: share of steady-walking time spent in walking portions (steady walking: between
  successive reference strikes of one foot at most 2 s apart) and share of quiet standing
  (every 1 s window with both feet loaded and a steady four-sensor total) labelled STA.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.evaluation.events import EventMatch, match_events, pool
from kneectl.evaluation.prm_tuning import MATCH_S
from kneectl.recognition.gait_events import MIN_STEP_S, cadence_steps_per_min
from kneectl.recognition.portion import WALKING_PORTIONS, Portion
from kneectl.runtime.recognition import RecognitionRun, run_recognition

MAX_STRIDE_S = 2.0


@dataclass
class Section:
    """One section of the report: results as plain data and the rendered Markdown lines."""

    key: str
    lines: list[str]
    results: dict[str, Any] = field(default_factory=dict)


SectionFn = Callable[[Path], "Section | None"]


REF_FRACTION = 0.10
REF_MIN_OFF_S = 0.1


def reference_strikes_total(total: np.ndarray, fs: float, frac: float = REF_FRACTION,
                            min_off_s: float = REF_MIN_OFF_S) -> np.ndarray:
    """Offline heel strikes (frame indices) on a foot's total force: rise above ``frac`` x its
    95th percentile after at least ``min_off_s`` below."""
    thr = frac * float(np.percentile(total, 95))
    on = total >= thr
    rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    falls = np.flatnonzero(~on[1:] & on[:-1]) + 1
    out = []
    for r in rises:
        prev = falls[falls < r]
        if prev.size and (r - prev[-1]) >= min_off_s * fs:
            out.append(r)
    return np.asarray(out, dtype=np.int64)


def walking_share(run: RecognitionRun, ref_times: list[np.ndarray]) -> float:
    """Share of steady-walking frames (between same-foot reference strikes <= 2 s apart) in
    walking portions."""
    t = run.recording.t
    steady = np.zeros(t.size, dtype=bool)
    for rt in ref_times:
        for a, b in zip(rt[:-1], rt[1:], strict=True):
            if b - a <= MAX_STRIDE_S:
                steady[(t >= a) & (t < b)] = True
    walking = np.isin(run.result.portion, np.asarray(sorted(WALKING_PORTIONS), dtype=np.int8))
    return float(walking[steady].mean()) if steady.any() else float("nan")


def quiet_standing_mask(run: RecognitionRun, window_s: float = 1.0,
                        max_relative_range: float = 0.10, min_foot_share: float = 0.15,
                        ) -> np.ndarray:
    """Frames inside any ``window_s`` window where both feet carry at least ``min_foot_share``
    of the four-sensor total and that total varies by at most ``max_relative_range``."""
    f = run.result.f
    total = f.sum(axis=1)
    n = total.size
    w = max(2, int(round(window_s * run.recording.sampling_rate_hz)))
    mask = np.zeros(n, dtype=bool)
    if n < w:
        return mask
    view = np.lib.stride_tricks.sliding_window_view(total, w)
    lv = np.lib.stride_tricks.sliding_window_view(f[:, 0] + f[:, 1], w)
    rv = np.lib.stride_tricks.sliding_window_view(f[:, 2] + f[:, 3], w)
    mean = view.mean(axis=1)
    ok = (mean > 0.3) & (view.max(axis=1) - view.min(axis=1) <= max_relative_range * mean)
    ok &= (lv.min(axis=1) >= min_foot_share * mean) & (rv.min(axis=1) >= min_foot_share * mean)
    for a in np.flatnonzero(ok):
        mask[a:a + w] = True
    return mask


def standing_share(run: RecognitionRun) -> tuple[float, float]:
    """(seconds of quiet standing, share of them labelled STA)."""
    quiet = quiet_standing_mask(run)
    if not quiet.any():
        return 0.0, float("nan")
    return float(quiet.sum() / run.recording.sampling_rate_hz), float(
        (run.result.portion[quiet] == Portion.STA).mean())




def _fmt(x: float | None, spec: str = ".1f", scale: float = 1.0) -> str:
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return "n/a"
    return format(scale * x, spec)


def _pct(x: float, spec: str = ".2f") -> str:
    return "n/a" if np.isnan(x) else f"{100 * x:{spec}} %"


def _ms(x: float) -> str:
    return _fmt(x, ".1f", 1000.0)


def _ok(flag: bool) -> str:
    return "met" if flag else "**not met**"


# --- PRM heel strikes on gaitndd -------------------------------------------------------------

TARGET_CONTROL_RECALL = 0.995
TARGET_CONTROL_PRECISION = 0.995
TARGET_MEDIAN_ABS_DT_S = 0.010 + 1e-9  # 3 frames at 300 Hz are 10 ms up to rounding
TARGET_EVERY_RECORD_RECALL = 0.98


def _match_row(label: str, m: EventMatch) -> str:
    return (f"| {label} | {m.n_reference} | {m.tp} | {m.fp} | {m.fn} | {_pct(m.recall)} | "
            f"{_pct(m.precision)} | {_pct(m.f1)} | {_ms(m.median_abs_dt_s)} | "
            f"{_ms(m.abs_dt_percentile_s(95))} | {_ms(m.dt_percentile_s(5))} / "
            f"{_ms(m.median_dt_s)} / {_ms(m.dt_percentile_s(95))} |")


_MATCH_HEAD = ["| records | reference | matched | extra (FP) | missed (FN) | recall | precision | "
               "F1 | median abs dt (ms) | p95 abs dt (ms) | dt p5 / median / p95 (ms) |",
               "|---|---|---|---|---|---|---|---|---|---|---|"]


@cache
def prm_heel_strikes_section(data: Path) -> Section | None:
    """gaitndd heel strikes and toe-offs: compute (protocol of prm_validation), then render."""
    from kneectl.evaluation.prm_tuning import (
        FIRST_RUN_CHOICE,
        GRID,
        TUNE_TOLERANCE_S,
        evaluate_gaitndd,
        evaluate_point,
        load_split,
        ndd_record,
        tune_baseline,
        tune_detector,
    )
    from kneectl.recognition.config import load_prm_config

    folder = data / "physionet-gaitndd"
    if not (folder / "raw").is_dir():
        return None
    split = load_split()
    tuning = tune_detector(folder, split)
    base_tuning = tune_baseline(folder, split)
    thr = float(base_tuning.chosen["threshold"])
    res = evaluate_gaitndd(folder, split, thr)
    first_tune = evaluate_point(folder, split.gaitndd_tune, FIRST_RUN_CHOICE)
    first_test = evaluate_point(folder, split.gaitndd_test, FIRST_RUN_CHOICE)
    first_worst_tune = max(first_tune, key=lambda m: m.median_abs_dt_s)
    first_ctrl = pool([m for m in first_test if m.record.startswith("control")])
    gp = load_prm_config().gait_events
    shipped = {k: float(getattr(gp, k)) for k in GRID}
    extra: dict[str, tuple[float, float, float]] = {}
    for r in res:
        run = ndd_record(folder, r.name).run
        qs, qshare = standing_share(run)
        extra[r.name] = (walking_share(run, [ndd_record(folder, r.name).ref_strikes_s]), qs,
                         qshare)

    def group(part: str, prefix: str = "") -> list[EventMatch]:
        return [r.strikes for r in res if r.part == part and r.name.startswith(prefix)]

    def bgroup(part: str, prefix: str = "") -> list[EventMatch]:
        return [r.baseline for r in res if r.part == part and r.name.startswith(prefix)]

    summary: dict[str, Any] = {}
    for part in ("test", "tune"):
        ctrl, allr = pool(group(part, "control")), pool(group(part))
        summary[part] = {
            "controls_pooled": ctrl.as_dict(), "all_pooled": allr.as_dict(),
            "worst_recall": min(m.recall for m in group(part)),
            "worst_recall_record": min(group(part), key=lambda m: m.recall).record,
            "worst_precision": min(m.precision for m in group(part)),
            "worst_median_abs_dt_s": max(m.median_abs_dt_s for m in group(part)),
            "baseline_controls_pooled": pool(bgroup(part, "control")).as_dict(),
            "baseline_all_pooled": pool(bgroup(part)).as_dict(),
            "baseline_worst_recall": min(m.recall for m in bgroup(part)),
            "baseline_worst_precision": min(m.precision for m in bgroup(part)),
        }
    t = summary["test"]
    targets = {
        "controls_recall": t["controls_pooled"]["recall"] >= TARGET_CONTROL_RECALL,
        "controls_precision": t["controls_pooled"]["precision"] >= TARGET_CONTROL_PRECISION,
        "median_abs_dt": t["worst_median_abs_dt_s"] <= TARGET_MEDIAN_ABS_DT_S,
        "every_record": t["worst_recall"] >= TARGET_EVERY_RECORD_RECALL,
    }
    results = {"split": {"tune": list(split.gaitndd_tune), "test": list(split.gaitndd_test),
                         "seed": split.seed},
               "tuning": {"chosen": tuning.chosen, "objective": tuning.objective,
                          "shipped": shipped, "n_points": len(tuning.table),
                          "n_feasible": int(sum(tuning.feasible))},
               "baseline_threshold": thr, "summary": summary, "targets": targets,
               "records": [{"strikes": r.strikes.as_dict(), "toe_offs": r.toe_offs.as_dict(),
                            "baseline": r.baseline.as_dict(), "part": r.part} for r in res]}
    grid_txt = "; ".join(f"`{k}` in {{{', '.join(f'{v:g}' for v in vals)}}}"
                         for k, vals in GRID.items())
    lines = [
        "## PRM heel strikes on gaitndd (300 Hz footswitches)", "",
        "Left heel strikes (and toe-offs) detected causally by the PRM (batch face, identical "
        "to the streaming one) against column 1 of each record's `.ts` (toe-off: stride start "
        "+ stance time, columns 1, 2 and 8). Matching is one-to-one within "
        f"{1000 * MATCH_S:.0f} ms (`kneectl.evaluation.events`); detections outside the "
        "reference's span are not counted. Non-finite samples are held (the default; the "
        "count is shown).", "",
        f"**Protocol.** Fixed split (`data/prm_split.toml`, seed {split.seed}, drawn per "
        f"group before measuring): tune = {', '.join(split.gaitndd_tune)}; test = "
        f"{', '.join(split.gaitndd_test)}. The detector's fractions were chosen on the tune "
        f"records only by `prm_validation.tune_detector`: grid {grid_txt} "
        f"({len(tuning.table)} points, {sum(tuning.feasible)} meeting the latency target on "
        "every tune record); objective the mean per-record F1 at "
        f"{1000 * TUNE_TOLERANCE_S:.0f} ms. Chosen: "
        + ", ".join(f"`{k}` = {v:g}" for k, v in tuning.chosen.items())
        + f" (objective {tuning.objective:.4f}); shipped in `prm.toml`: "
        + ", ".join(f"`{k}` = {v:g}" for k, v in shipped.items())
        + ". The latency constraint was added after a first run without it had chosen "
        + ", ".join(f"`{k}` = {v:g}" for k, v in FIRST_RUN_CHOICE.items())
        + f" (median abs dt {_ms(first_worst_tune.median_abs_dt_s)} ms on the tune record "
        f"{first_worst_tune.record}; test records with it: controls recall "
        f"{_pct(first_ctrl.recall)}, precision {_pct(first_ctrl.precision)}, worst record "
        f"{_pct(min(m.recall for m in first_test))}). Before "
        "issue 10 the detector had been tuned on all 16 records, and the design of the "
        "optional loading-rate test was looked at on control5 and hunt1 (test records), so "
        "these records are not truly unseen: the lead's held-out recordings are the check. "
        "**Baseline**: a plain fixed threshold on the normalized heel pressure (strike when it "
        "reaches the threshold after >= 0.1 s below), threshold chosen on the same tune "
        f"records by the same objective: {thr:g} (fraction of the standing total).", "",
        "Targets (test records): controls pooled recall >= "
        f"{100 * TARGET_CONTROL_RECALL:.1f} % with precision >= "
        f"{100 * TARGET_CONTROL_PRECISION:.1f} %, every record's median abs dt <= 10 ms, every "
        f"record's recall >= {100 * TARGET_EVERY_RECORD_RECALL:.0f} %.", "",
        f"- controls, pooled: recall **{_pct(t['controls_pooled']['recall'])}**, precision "
        f"**{_pct(t['controls_pooled']['precision'])}** ({_ok(targets['controls_recall'])}, "
        f"{_ok(targets['controls_precision'])}); baseline "
        f"{_pct(t['baseline_controls_pooled']['recall'])} / "
        f"{_pct(t['baseline_controls_pooled']['precision'])}",
        f"- worst record: recall **{_pct(t['worst_recall'])}** ({t['worst_recall_record']}; "
        f"{_ok(targets['every_record'])}), worst precision {_pct(t['worst_precision'])}; "
        f"baseline {_pct(t['baseline_worst_recall'])} / "
        f"{_pct(t['baseline_worst_precision'])}",
        f"- largest per-record median abs dt: **{_ms(t['worst_median_abs_dt_s'])} ms** "
        f"({_ok(targets['median_abs_dt'])}); the latency is causal: the median signed dt is "
        "the detector's delay behind the reference", "",
        "Heel strikes, pooled and worst records (PRM, then the baseline on the same records):",
        ""] + _MATCH_HEAD
    for part, label in (("test", "test"), ("tune", "tune (in-sample)")):
        lines.append(_match_row(f"{label}, controls", pool(group(part, "control"))))
        lines.append(_match_row(f"{label}, all", pool(group(part))))
        lines.append(_match_row(f"{label}, all - baseline", pool(bgroup(part))))
    lines += ["", "Toe-offs (not a target; the detector fires when the foot has unloaded by "
              "85 % of its range, so it leads the reference end of contact on slowly unloading "
              "feet):", ""] + _MATCH_HEAD
    for part, label in (("test", "test"), ("tune", "tune (in-sample)")):
        lines.append(_match_row(f"{label}, all",
                                pool([r.toe_offs for r in res if r.part == part])))
    lines += ["", "| record | part | calibration | repaired samples | reference strikes | "
              "recall | precision | F1 | median abs dt (ms) | dt p5 / p95 (ms) | baseline "
              "recall | baseline precision | baseline median abs dt (ms) | toe-off recall | "
              "toe-off precision | toe-off median dt (ms) | walking share | quiet standing (s) "
              "| as STA |", "|" + "---|" * 19]
    for r in res:
        m, b, to = r.strikes, r.baseline, r.toe_offs
        ws, qs, qshare = extra[r.name]
        lines.append(
            f"| {r.name} | {r.part} | {r.calibration} | {r.repaired_samples} | "
            f"{m.n_reference} | {_pct(m.recall)} | {_pct(m.precision)} | {_pct(m.f1)} | "
            f"{_ms(m.median_abs_dt_s)} | {_ms(m.dt_percentile_s(5))} / "
            f"{_ms(m.dt_percentile_s(95))} | {_pct(b.recall)} | {_pct(b.precision)} | "
            f"{_ms(b.median_abs_dt_s)} | {_pct(to.recall, '.1f')} | "
            f"{_pct(to.precision, '.1f')} | {_ms(to.median_dt_s)} | {_pct(ws)} | {qs:.1f} | "
            f"{_pct(qshare, '.1f')} |")
    lines.append("")
    return Section("prm-heel-strikes", lines, results)


# --- PRM cadence on gaitpdb ------------------------------------------------------------------

TARGET_CADENCE = {"control": 1.0, "pd": 2.0}


@cache
def _pdb_run(path: Path) -> RecognitionRun:
    return run_recognition(path)


@cache
def prm_cadence_section(data: Path) -> Section | None:
    """gaitpdb cadence (and left strikes against the total-force reference), with baselines."""
    from kneectl.evaluation.prm_tuning import load_split, threshold_strikes, tune_baseline

    folder = data / "physionet-gaitpdb"
    if not folder.is_dir():
        return None
    split = load_split()
    ndd = data / "physionet-gaitndd"
    thr = (float(tune_baseline(ndd, split).chosen["threshold"]) if (ndd / "raw").is_dir()
           else 0.08)
    paths = sorted(folder.glob("Ga*_01.txt"))
    rows: list[dict[str, Any]] = []
    refs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for path in paths:
        run = _pdb_run(path)
        rec = run.recording
        fs = rec.sampling_rate_hz
        rl = rec.t[reference_strikes_total(rec.channel("L_total"), fs)]
        rr = rec.t[reference_strikes_total(rec.channel("R_total"), fs)]
        refs[path.stem] = (rl, rr)
        hl, hr = run.heel_strike_times
        f = run.result.f
        bl = rec.t[threshold_strikes(f[:, 0], thr, fs)]
        br = rec.t[threshold_strikes(f[:, 2], thr, fs)]
        m = match_events(hl, rl, MATCH_S, path.stem, "heel_strike")
        qs, qshare = standing_share(run)
        rows.append({"record": path.stem, "part": split.part("gaitpdb", path.stem),
                     "group": "control" if "Co" in path.stem else "pd",
                     "calibration": run.calibration.method,
                     "cadence": cadence_steps_per_min(hl, hr)[0],
                     "reference": cadence_steps_per_min(rl, rr)[0],
                     "baseline_threshold": cadence_steps_per_min(bl, br)[0],
                     "recall": m.recall, "precision": m.precision,
                     "walking_share": walking_share(run, [rl, rr]), "quiet_s": qs,
                     "quiet_sta": qshare})
    tune_refs = [r["reference"] for r in rows if r["part"] == "tune"]
    const = float(np.mean(tune_refs)) if tune_refs else float("nan")
    worst: dict[str, dict[str, float]] = {}
    for part in ("test", "tune"):
        for g in ("control", "pd"):
            sel = [r for r in rows if r["part"] == part and r["group"] == g]
            if not sel:
                continue
            worst[f"{part}:{g}"] = {
                "prm": max(abs(r["cadence"] - r["reference"]) for r in sel),
                "baseline_threshold": max(abs(r["baseline_threshold"] - r["reference"])
                                          for r in sel),
                "baseline_constant": max(abs(const - r["reference"]) for r in sel)}
    targets = {g: worst[f"test:{g}"]["prm"] <= TARGET_CADENCE[g]
               for g in ("control", "pd") if f"test:{g}" in worst}
    ws_min = min(r["walking_share"] for r in rows)
    lines = [
        "## PRM cadence on gaitpdb (100 Hz insoles)", "",
        "Cadence of steady walking (`recognition.gait_events.cadence_steps_per_min`): 60 x "
        "(step intervals between alternating left/right heel strikes, each at least "
        f"{MIN_STEP_S:g} s and <= 2 s and within "
        "0.5-1.5 x the record's median step interval, so that turns and stops do not count) / "
        "their total duration. PRM strikes come from the heel sensors (sensor 1) through "
        "calibration and the detector tuned on gaitndd; the reference strikes from the "
        "total-force columns 18-19 with a fixed offline threshold "
        f"({100 * REF_FRACTION:.0f} % of the foot's 95th-percentile total, at least "
        f"{REF_MIN_OFF_S:g} s below it before a strike), the same cadence definition applied. "
        "No parameter was tuned on gaitpdb; the split (`data/prm_split.toml`) marks which "
        f"records are test ({', '.join(split.gaitpdb_test)}). Baselines on the same records: "
        f"the fixed-threshold detector ({thr:g} of the standing total on the heel sensor, tuned "
        "on gaitndd) and a constant cadence (the mean reference cadence of the tune records, "
        f"{const:.2f} steps/min).", ""]
    for part in ("test", "tune"):
        for g in ("control", "pd"):
            w = worst.get(f"{part}:{g}")
            if w is None:
                continue
            tgt = (f" (target <= {TARGET_CADENCE[g]:g}: {_ok(targets[g])})"
                   if part == "test" else " (in-sample records)")
            lines.append(f"- {part}, {'controls' if g == 'control' else 'PD'}: worst |PRM - "
                         f"reference| **{w['prm']:.2f}** steps/min{tgt}; baselines: fixed "
                         f"threshold {w['baseline_threshold']:.2f}, constant "
                         f"{w['baseline_constant']:.2f}")
    lines += [f"- worst share of steady walking in walking portions: **{_pct(ws_min)}** "
              "(target >= 99 %)", "",
              "| record | part | group | calibration | PRM cadence (steps/min) | reference | "
              "difference | baseline threshold: difference | baseline constant: difference | "
              "left strikes vs total-force reference: recall / precision | walking share | "
              "quiet standing (s) | as STA |", "|" + "---|" * 13]
    for r in rows:
        lines.append(
            f"| {r['record']} | {r['part']} | {r['group']} | {r['calibration']} | "
            f"{r['cadence']:.2f} | {r['reference']:.2f} | {r['cadence'] - r['reference']:+.2f} | "
            f"{r['baseline_threshold'] - r['reference']:+.2f} | {const - r['reference']:+.2f} | "
            f"{_pct(r['recall'], '.1f')} / {_pct(r['precision'], '.1f')} | "
            f"{_pct(r['walking_share'])} | {r['quiet_s']:.2f} | {_pct(r['quiet_sta'], '.1f')} |")
    lines += ["", "Sensitivity of the comparison to the reference detector's settings (largest "
              "|PRM - reference| cadence difference over all records, steps/min, controls / "
              "PD):", "", "| reference threshold | min. time off 0.10 s | 0.15 s | 0.20 s | "
              "0.25 s |", "|---|---|---|---|---|"]
    for frac in (0.05, 0.10, 0.20):
        cells = []
        for off in (0.10, 0.15, 0.20, 0.25):
            wc = wp = 0.0
            for path in paths:
                run = _pdb_run(path)
                rec = run.recording
                fs = rec.sampling_rate_hz
                rl = rec.t[reference_strikes_total(rec.channel("L_total"), fs, frac, off)]
                rr = rec.t[reference_strikes_total(rec.channel("R_total"), fs, frac, off)]
                d = abs(cadence_steps_per_min(*run.heel_strike_times)[0]
                        - cadence_steps_per_min(rl, rr)[0])
                if "Co" in path.stem:
                    wc = max(wc, d)
                else:
                    wp = max(wp, d)
            cells.append(f"{wc:.2f} / {wp:.2f}")
        lines.append(f"| {100 * frac:.0f} % of p95 | " + " | ".join(cells) + " |")
    lines.append("")
    results = {"rows": rows, "worst": worst, "targets": targets, "constant_baseline": const,
               "baseline_threshold": thr, "worst_walking_share": ws_min}
    return Section("prm-cadence", lines, results)
