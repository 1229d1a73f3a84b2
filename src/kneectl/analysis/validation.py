"""Validation of the PRM on the real recordings in ``../shared/data`` (``kneectl validate``).

* gaitndd (raw 300 Hz footswitch records): detected left heel strikes against the left
  heel-strike times in column 1 of the record's ``.ts`` file: share of reference strikes with a
  detection within 50 ms, median |dt| of the matched ones, median signed dt (detection minus
  reference; the causal latency), and the share of detections inside the reference span that
  match a reference strike (precision).
* gaitpdb (100 Hz insoles): cadence from the PRM's heel strikes (heel sensors 1) against the
  same cadence definition applied to heel strikes found offline on the total-force columns 18-19
  (a rise above 10 % of the foot's 95th-percentile total after at least 0.1 s below it; the
  report also shows how the comparison moves with these two reference settings).
* both: share of steady-walking time spent in walking portions (steady walking: between
  successive reference strikes of one foot at most 2 s apart) and share of quiet standing
  (every 1 s window with both feet loaded and a steady four-sensor total) labelled STA.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kneectl.analysis.pipeline import RecognitionRun, run_recognition
from kneectl.recognition.gait_events import cadence_steps_per_min
from kneectl.recognition.portion import WALKING_PORTIONS, Portion

MATCH_S = 0.05
MAX_STRIDE_S = 2.0


@dataclass
class StrikeMatch:
    n_reference: int
    n_matched: int
    median_abs_dt_s: float
    median_dt_s: float
    precision: float

    @property
    def share(self) -> float:
        return self.n_matched / self.n_reference if self.n_reference else float("nan")


def match_strikes(detected: np.ndarray, reference: np.ndarray,
                  tol_s: float = MATCH_S) -> StrikeMatch:
    """Match each reference strike to the nearest detection (one-to-one, greedy by distance)."""
    det = np.sort(np.asarray(detected, float))
    ref = np.asarray(reference, float)
    if det.size == 0 or ref.size == 0:
        return StrikeMatch(int(ref.size), 0, float("nan"), float("nan"), float("nan"))
    pos = np.clip(np.searchsorted(det, ref), 1, det.size - 1)
    left, right = det[pos - 1], det[pos]
    nearest = np.where(np.abs(left - ref) <= np.abs(right - ref), left, right)
    dt = nearest - ref
    ok = np.abs(dt) < tol_s
    used = np.unique(nearest[ok])
    inside = det[(det >= ref.min() - tol_s) & (det <= ref.max() + tol_s)]
    prec = float(np.isin(inside, used).mean()) if inside.size else float("nan")
    return StrikeMatch(int(ref.size), int(ok.sum()),
                       float(np.median(np.abs(dt[ok]))) if ok.any() else float("nan"),
                       float(np.median(dt[ok])) if ok.any() else float("nan"), prec)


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


def _pct(x: float) -> str:
    return "n/a" if np.isnan(x) else f"{100 * x:.1f} %"


def _fmt(x: float, spec: str = ".1f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, spec)


def validate_gaitndd(folder: Path) -> tuple[list[str], dict[str, float]]:
    rows = ["| record | calibration | repaired samples | reference strikes | matched (50 ms) | "
            "median abs dt (ms) | median dt (ms) | precision | toe-offs matched (50 ms) | "
            "toe-off median dt (ms) | walking share | cadence | quiet standing (s) | as STA |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    ctrl_ref = ctrl_match = 0
    all_dt: list[float] = []
    worst = 1.0
    worst_ctrl = 1.0
    for hea in sorted((folder / "raw").glob("*.hea")):
        name = hea.stem
        ts_path = folder / f"{name}.ts"
        if not ts_path.exists():
            continue
        table = np.loadtxt(ts_path)
        ref = table[:, 0]
        # toe-off of each stride: its start (end - stride interval) + its stance time
        ref_to = table[:, 0] - table[:, 1] + table[:, 7]
        run = run_recognition(hea, nan_policy="hold")
        hl, hr = run.heel_strike_times
        m = match_strikes(hl, ref)
        mt = match_strikes(run.toe_off_times[0], ref_to)
        ws = walking_share(run, [ref])
        cad, _ = cadence_steps_per_min(hl, hr)
        qs, qshare = standing_share(run)
        worst = min(worst, m.share)
        if name.startswith("control"):
            ctrl_ref += m.n_reference
            ctrl_match += m.n_matched
            worst_ctrl = min(worst_ctrl, m.share)
        all_dt.append(m.median_abs_dt_s)
        rows.append(f"| {name} | {run.calibration.method} | "
                    f"{run.recording.meta.get('repaired_samples', '0')} | {m.n_reference} | "
                    f"{100 * m.share:.2f} % | {_fmt(1000 * m.median_abs_dt_s)} | "
                    f"{_fmt(1000 * m.median_dt_s)} | {_fmt(100 * m.precision)} % | "
                    f"{100 * mt.share:.1f} % | {_fmt(1000 * mt.median_dt_s)} | "
                    f"{_fmt(100 * ws, '.2f')} % | {_fmt(cad)} | {qs:.1f} | {_pct(qshare)} |")
    stats = {"controls_pooled_share": ctrl_match / ctrl_ref if ctrl_ref else float("nan"),
             "controls_worst_share": worst_ctrl, "all_worst_share": worst,
             "worst_median_abs_dt_s": max(all_dt) if all_dt else float("nan")}
    return rows, stats


def validate_gaitpdb(folder: Path) -> tuple[list[str], dict[str, float]]:
    rows = ["| record | group | calibration | PRM cadence (steps/min) | reference cadence | "
            "difference | tolerance | left strikes matched (50 ms) | walking share | "
            "quiet standing (s) | as STA |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    worst = {"control": 0.0, "pd": 0.0}
    ws_min = 1.0
    runs: list[RecognitionRun] = []
    for path in sorted(folder.glob("Ga*_01.txt")):
        run = run_recognition(path)
        rec = run.recording
        fs = rec.sampling_rate_hz
        rl = rec.t[reference_strikes_total(rec.channel("L_total"), fs)]
        rr = rec.t[reference_strikes_total(rec.channel("R_total"), fs)]
        ref_cad, _ = cadence_steps_per_min(rl, rr)
        hl, hr = run.heel_strike_times
        cad, _ = cadence_steps_per_min(hl, hr)
        group = "control" if "Co" in path.stem else "pd"
        tol = 1.0 if group == "control" else 2.0
        diff = cad - ref_cad
        worst[group] = max(worst[group], abs(diff))
        m = match_strikes(hl, rl)
        ws = walking_share(run, [rl, rr])
        ws_min = min(ws_min, ws)
        qs, qshare = standing_share(run)
        runs.append(run)
        rows.append(f"| {path.stem} | {group} | {run.calibration.method} | {cad:.2f} | "
                    f"{ref_cad:.2f} | {diff:+.2f} | {tol:.0f} | {100 * m.share:.1f} % | "
                    f"{100 * ws:.2f} % | {qs:.2f} | {_pct(qshare)} |")
    rows += ["", "Sensitivity of the comparison to the reference detector's settings (largest "
             "|PRM - reference| cadence difference, steps/min, controls / PD):", "",
             "| reference threshold | min. time off 0.10 s | 0.15 s | 0.20 s | 0.25 s |",
             "|---|---|---|---|---|"]
    for frac in (0.05, 0.10, 0.20):
        cells = []
        for off in (0.10, 0.15, 0.20, 0.25):
            wc = wp = 0.0
            for run in runs:
                rec = run.recording
                fs = rec.sampling_rate_hz
                rl = rec.t[reference_strikes_total(rec.channel("L_total"), fs, frac, off)]
                rr = rec.t[reference_strikes_total(rec.channel("R_total"), fs, frac, off)]
                d = abs(cadence_steps_per_min(*run.heel_strike_times)[0]
                        - cadence_steps_per_min(rl, rr)[0])
                if "Co" in rec.path.stem:
                    wc = max(wc, d)
                else:
                    wp = max(wp, d)
            cells.append(f"{wc:.2f} / {wp:.2f}")
        rows.append(f"| {100 * frac:.0f} % of p95 | " + " | ".join(cells) + " |")
    return rows, {"worst_control_diff": worst["control"], "worst_pd_diff": worst["pd"],
                  "worst_walking_share": ws_min}


def write_validation_report(data: Path, out: Path) -> str:
    """Re-run every validation on ``data`` and write the Markdown report to ``out``."""
    from kneectl.errors import InputError

    if not data.is_dir():
        raise InputError(f"{data}: data folder not found (the report is left as it was)")
    t0 = time.perf_counter()
    lines = ["# kneectl validation on real recordings", "",
             "Regenerate with `make validate` (runs `kneectl validate`). Every number below is "
             "computed by `kneectl.analysis.validation` from the files in `../shared/data`; "
             "nothing is typed in by hand.", ""]
    ndd = data / "physionet-gaitndd"
    pdb = data / "physionet-gaitpdb"
    if ndd.is_dir():
        rows, st = validate_gaitndd(ndd)
        lines += ["## PRM heel strikes on gaitndd (300 Hz footswitches)", "",
                  "Left heel strikes detected causally by the streaming-equivalent PRM against "
                  "column 1 of each record's `.ts`. Records with non-finite samples are read "
                  "with `--nan hold` (the count is shown). Detection parameters were tuned on "
                  "these records (see docs/prm.md); gaitpdb below is an independent check.", "",
                  f"- controls, pooled: **{100 * st['controls_pooled_share']:.2f} %** matched "
                  f"(target >= 99.5 %); worst control record "
                  f"{100 * st['controls_worst_share']:.2f} %",
                  f"- every record >= {100 * st['all_worst_share']:.2f} % (target >= 98 %)",
                  f"- largest per-record median |dt|: {1000 * st['worst_median_abs_dt_s']:.1f} "
                  "ms (target <= 10 ms)",
                  "- toe-offs (not a target; reference = stride start + stance time from the "
                  "`.ts`): the detector fires when the foot has unloaded by 85 % of its range, "
                  "so it leads the reference end of contact by a few tens of ms on slowly "
                  "unloading feet", ""] + rows + [""]
    if pdb.is_dir():
        rows, st = validate_gaitpdb(pdb)
        lines += ["## PRM cadence on gaitpdb (100 Hz insoles)", "",
                  "Cadence = 60 x (step intervals between alternating left/right heel strikes, "
                  "each <= 2 s) / their total duration. PRM strikes come from the heel sensors "
                  "(sensor 1) through calibration and the adaptive detector; the reference "
                  "strikes from the total-force columns 18-19 with a fixed offline threshold "
                  f"({100 * REF_FRACTION:.0f} % of the foot's 95th-percentile total, at least "
                  f"{REF_MIN_OFF_S:g} s below it before a strike). The main difference between "
                  "the two is at the turns of the walkway, where steps are short and the foot "
                  "pivots (see the sensitivity table).", "",
                  f"- worst |difference|: controls **{st['worst_control_diff']:.2f}** steps/min "
                  f"(target <= 1), PD **{st['worst_pd_diff']:.2f}** (target <= 2)",
                  f"- worst share of steady walking in walking portions: "
                  f"**{100 * st['worst_walking_share']:.2f} %** (target >= 99 %)", ""]
        lines += rows + [""]
    if (data / "bovi2011-multitask-normative").is_dir():
        from kneectl.analysis.tg_validation import tg_markdown

        lines += tg_markdown(data)
    if pdb.is_dir():
        from kneectl.analysis.run_outputs import closed_loop_markdown

        lines += closed_loop_markdown(pdb)
    if len(lines) <= 5:
        lines += ["No data folder found at `" + str(data) + "`.", ""]
    lines += [f"_Generated in {time.perf_counter() - t0:.1f} s by kneectl on "
              f"{os.cpu_count()} cores._", ""]
    text = "\n".join(lines)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text
