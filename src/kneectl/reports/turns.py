"""docs/turns.md: the curve portion on real turns (issue 20, item 2), generated from code.

The biomechZoo turning-gait trials (``../shared/data/biomechzoo-turning-gait``, MIT: children,
Plug-in-Gait markers, 100 Hz; 4 ``Turn_*`` trials, a 90 deg turn each, and 4 ``Straight_*``
walks) read by ``kneectl recognize`` (format c3d, default layout: the EVENT group's contacts).
The C3D reader derives ``gyro_yaw_pelvis`` from the pelvis markers
(:mod:`kneectl.sensing.pelvis`: the ASIS pair's heading, its rate averaged over a centred 1 s
window); the PRM's curve rules (``enable_curve``, portions.toml ``curve = true``) enter ECW from
CTW while ``|gyro_yaw_pelvis| >= turn_rate_rad_s`` (0.5 rad/s) and leave it at the first frame
below, once 0.5 s in ECW.

Per trial: the frames where the pelvis turns faster than 0.5 rad/s (``|gyro_yaw_pelvis|``), the
share of them the PRM calls ECW, and on the straight walks the share of all frames in ECW, for

* ``kneectl``: the shipped reading above;
* ``causal window``: the same with the rate's window trailing (what a real-time pelvis IMU
  through the same 1 s window would give, half a window late);
* ``threshold`` (baseline): ``|gyro_yaw_pelvis| > 0.5`` alone, no PRM state machine;
* ``threshold, unsmoothed`` (baseline): ``|d heading / dt| > 0.5`` by central differences,
  no window (a raw pelvis gyro): the pelvis's rotation within each stride.

The TG during a turn: the PRM's portions, heel strikes, cadence and contacts through
:func:`kneectl.trajectory.generator.generate_batch` as ``kneectl trajectory`` runs a pressure
recording through the PRM (on a C3D file the command takes the file's events instead), on the
shipped table; its knee angle with the curve rules on and off, the
portion and cadence it used, and its RMS difference from the file's ``RKneeAngles`` (prosthesis
on the right, prm.toml) on turning and other frames.

Bars (issue 20, fixed before measuring): ECW on >= 50 % of the turning frames of the Turn
trials, on <= 5 % of the frames of the Straight trials.

``python -m kneectl.reports.turns [DATA]`` writes docs/turns.json and docs/turns.md;
``make turns-doc`` runs it; tests/test_turns.py checks both against a fresh run.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.recognition.config import PRMConfig
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import recognize_batch
from kneectl.reports._docfile import write_doc
from kneectl.resources import default_table_path
from kneectl.runtime.recognition import RecognitionRun, run_recognition
from kneectl.sensing.c3d import pelvis_markers, read_c3d
from kneectl.sensing.pelvis import YAW_WINDOW_S, pelvis_heading_rad, yaw_rate_rad_s
from kneectl.trajectory.generator import generate_batch
from kneectl.trajectory.table import FALLBACK_ENTRY, CompiledTable, load_table

FOLDER = "biomechzoo-turning-gait"
EXTRA = (("c3d-org-gait-samples", "gait-pig.c3d"), ("bmclab-bmc-gait", "Gait.c3d"))
"""Other straight walks with pelvis markers (not in the bar: not Straight_* files)."""
VARIANTS = ("kneectl", "causal window", "threshold", "threshold, unsmoothed")
BAR_TURN = 0.50
BAR_STRAIGHT = 0.05


def _portions(run: RecognitionRun, yaw: np.ndarray, cfg: PRMConfig) -> np.ndarray:
    aux = {**run.pressures.aux, "gyro_yaw_pelvis": yaw}
    res, _ = recognize_batch(cfg, run.calibration, run.recording.sampling_rate_hz,
                             run.pressures.raw, run.pressures.available, aux)
    return np.asarray(res.portion)


def _tg(run: RecognitionRun, portion: np.ndarray, table: CompiledTable) -> dict[str, np.ndarray]:
    """The TG on the PRM's output, as ``kneectl trajectory`` runs a pressure recording."""
    res = run.result
    s = 1 if run.config.prosthetic_side == "right" else 0
    return generate_batch(table, run.recording.sampling_rate_hz, portion.astype(np.int64),
                          res.heel_strike[:, s], res.cadence_steps_per_min, res.f,
                          run.config.prosthetic_side, "time", res.contact[:, [s, 1 - s]],
                          res.f[:, 2 * s] + res.f[:, 2 * s + 1])


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return round(float(np.sqrt(np.mean(x ** 2))), 2) if x.size else None


def trial_row(path: Path, table: CompiledTable, group: str) -> dict[str, Any]:
    """One trial: turning frames, ECW shares under every variant, the TG during the turn."""
    run = run_recognition(path)
    rec = run.recording
    yaw = rec.channels["gyro_yaw_pelvis"]
    d = read_c3d(path)
    got = pelvis_heading_rad(d.points, d.labels, pelvis_markers(d.labels))
    assert got is not None  # the recording has the channel
    heading = got[0]
    causal = yaw_rate_rad_s(heading, d.t, YAW_WINDOW_S, centred=False)
    fin = np.isfinite(heading)
    hu = np.unwrap(heading[fin])  # the heading over the trial (its finite frames)
    raw = np.full(heading.size, np.nan)
    raw[fin] = np.gradient(hu, d.t[fin])
    thr = run.config.portion.turn_rate_rad_s
    turning = np.abs(yaw) > thr
    ecw = int(Portion.ECW)
    off_cfg = run.config.model_copy(update={"enable_curve": False})
    in_curve = {"kneectl": np.asarray(run.result.portion) == ecw,
                "causal window": _portions(run, causal, run.config) == ecw,
                "threshold": turning,
                "threshold, unsmoothed": np.abs(np.nan_to_num(raw)) > thr}
    n = rec.n_frames
    row: dict[str, Any] = {
        "trial": path.name, "group": group, "layout": run.layout_name, "frames": n,
        "turning_frames": int(turning.sum()),
        "heading_change_deg": round(float(np.degrees(hu[-1] - hu[0])), 1),
        "peak_yaw_rad_s": round(float(yaw[np.argmax(np.abs(yaw))]), 2),
        "yaw_source": rec.meta.get("gyro_yaw_pelvis", "")}
    for v, m in in_curve.items():
        row[v] = {"turning_in_curve": (round(float(m[turning].mean()), 4) if turning.any()
                                       else None),
                  "frames_in_curve": int(m.sum()),
                  "share_in_curve": round(float(m.mean()), 4)}
    por = np.asarray(run.result.portion)
    missed = turning & (por != ecw)
    row["kneectl"]["missed_turning_by_portion"] = {
        Portion(int(p)).name: int(np.sum(missed & (por == p))) for p in np.unique(por[missed])}
    row["kneectl"]["curve_frames_not_turning"] = int(np.sum((por == ecw) & ~turning))
    # the TG: with the curve rules and without (everything else equal)
    por_off = _portions(run, yaw, off_cfg)
    tg_on = _tg(run, np.asarray(run.result.portion), table)
    tg_off = _tg(run, por_off, table)
    knee = d.point_series("RKneeAngles" if run.config.prosthetic_side == "right"
                          else "LKneeAngles")
    res = run.result
    s = 1 if run.config.prosthetic_side == "right" else 0
    strikes = np.flatnonzero(res.heel_strike[:, s])
    running = np.zeros(n, dtype=bool)
    if strikes.size:
        running[strikes[0]:] = True  # the TG follows the gait cycle from the first strike
    m_ecw = in_curve["kneectl"]
    diff = (tg_on["knee_angle_deg"] - knee) if knee is not None else np.full(n, np.nan)
    cad = np.asarray(res.cadence_steps_per_min)
    row["tg"] = {
        "knee_angle_max_abs_change_curve_on_off_deg": round(float(np.max(np.abs(
            tg_on["knee_angle_deg"] - tg_off["knee_angle_deg"]))), 6),
        "portions_used_in_turn": sorted({Portion(int(p)).name
                                         for p in np.asarray(res.portion)[turning]}),
        "fallback_frames_in_ecw": int(np.sum((tg_on["flags"][m_ecw] & FALLBACK_ENTRY) != 0)),
        "cadence_in_turn_steps_per_min": (round(float(np.nanmedian(cad[turning])), 1)
                                          if np.isfinite(cad[turning]).any() else None),
        "cadence_other_steps_per_min": (round(float(np.nanmedian(cad[~turning])), 1)
                                        if np.isfinite(cad[~turning]).any() else None),
        "knee_rms_turning_deg": _rms(diff[running & turning]),
        "knee_rms_other_deg": _rms(diff[running & ~turning]),
        "tg_frames_turning": int((running & turning).sum()),
        "tg_frames_other": int((running & ~turning).sum())}
    return row


def results(data: Path) -> dict[str, Any]:
    folder = data / FOLDER
    turns = sorted(folder.glob("Turn_*.c3d"))
    straight = sorted(folder.glob("Straight_*.c3d"))
    if not turns or not straight:
        raise FileNotFoundError(f"{folder}: no Turn_*.c3d / Straight_*.c3d trials")
    table = CompiledTable(load_table(default_table_path()))
    rows = ([trial_row(p, table, "turn") for p in turns]
            + [trial_row(p, table, "straight") for p in straight])
    for sub, name in EXTRA:
        p = data / sub / name
        if p.is_file():
            rows.append(trial_row(p, table, "other straight"))
    summary = {}
    for v in VARIANTS:
        t_rows = [r for r in rows if r["group"] == "turn"]
        s_rows = [r for r in rows if r["group"] == "straight"]
        hit = sum(round(r[v]["turning_in_curve"] * r["turning_frames"]) for r in t_rows)
        den = sum(r["turning_frames"] for r in t_rows)
        s_hit = sum(r[v]["frames_in_curve"] for r in s_rows)
        s_den = sum(r["frames"] for r in s_rows)
        worst_t = min(t_rows, key=lambda r: r[v]["turning_in_curve"])
        worst_s = max(s_rows, key=lambda r: r[v]["share_in_curve"])
        summary[v] = {"turning_in_curve": round(hit / den, 4), "turning_frames": den,
                      "straight_in_curve": round(s_hit / s_den, 4), "straight_frames": s_den,
                      "worst_turn": [worst_t["trial"], worst_t[v]["turning_in_curve"]],
                      "worst_straight": [worst_s["trial"], worst_s[v]["share_in_curve"]],
                      "meets_bars": bool(worst_t[v]["turning_in_curve"] >= BAR_TURN
                                         and worst_s[v]["share_in_curve"] <= BAR_STRAIGHT)}
    return {"source": f"../shared/data/{FOLDER}",
            "bars": {"turning_in_curve_min": BAR_TURN, "straight_in_curve_max": BAR_STRAIGHT,
                     "turning": "|gyro_yaw_pelvis| > 0.5 rad/s"},
            "summary": summary, "rows": rows}


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def render(res: dict[str, Any]) -> str:
    rows = res["rows"]
    turn_rows = [r for r in rows if r["group"] == "turn"]
    out = ["# The curve portion on real turns", "",
           "Generated by `make turns-doc` (`kneectl.reports.turns`, from `docs/turns.json`); "
           "do not edit.", "",
           "The biomechZoo turning-gait trials (`../shared/data/biomechzoo-turning-gait`, MIT; "
           "Dixon et al. 2017: children, Plug-in-Gait markers, 100 Hz): four `Turn_*` trials "
           "with a 90 deg turn and four `Straight_*` walks, read by `kneectl recognize` "
           "(format c3d, default layout: "
           + ", ".join(f"`{x}`" for x in sorted({r["layout"] for r in rows
                                                  if r["group"] != "other straight"}))
           + ", each foot's contact from the EVENT group). "
           "The C3D reader derives `gyro_yaw_pelvis` (rad/s, + = counter-clockwise seen from "
           "above) from the pelvis markers: the heading of the left -> right ASIS pair, "
           "unwrapped, its rate averaged over a centred 1 s window (about one stride: the "
           "pelvis's rotation within a stride cancels; `sensing/pelvis.py`). The PRM's curve "
           "rules (`prm.toml` `enable_curve = true`, `portions.toml` `curve = true`): CTW -> ECW "
           "while `|gyro_yaw_pelvis| >= 0.5 rad/s`, ECW -> CTW at the first frame below it once "
           "0.5 s in ECW.", "",
           "A frame is *turning* where `|gyro_yaw_pelvis| > 0.5 rad/s`. Bars (issue 20, fixed "
           f"before measuring): ECW on >= {100 * BAR_TURN:g} % of the turning frames of every "
           f"Turn trial, on <= {100 * BAR_STRAIGHT:g} % of the frames of every Straight trial.",
           "", "Variants: **kneectl** as shipped; **causal window**: the rate's 1 s window "
           "trailing instead of centred (a real-time pelvis IMU through the same window: half a "
           "window late); baselines with no PRM state machine: **threshold** "
           "`|gyro_yaw_pelvis| > 0.5` alone, and **threshold, unsmoothed** the heading's rate "
           "by central differences with no window (what a raw pelvis gyro reports).", "",
           "## Per trial", "",
           "Turn trials: ECW share of the turning frames. Straight walks: share of all frames in "
           "ECW.", "",
           "| trial | frames | turning frames | heading change | peak rate | "
           + " | ".join(VARIANTS) + " |",
           "|---|---|---|---|---|" + "---|" * len(VARIANTS)]
    for r in rows:
        key = "turning_in_curve" if r["group"] == "turn" else "share_in_curve"
        label = r["trial"] + ("" if r["group"] != "other straight" else " (other)")
        out.append(f"| {label} | {r['frames']} | {r['turning_frames']} | "
                   f"{r['heading_change_deg']:+.1f} deg | {r['peak_yaw_rad_s']:+.2f} rad/s | "
                   + " | ".join(_pct(r[v][key]) for v in VARIANTS) + " |")
    out += ["", "## Summary", "",
            "| variant | turning frames in ECW (pooled) | worst Turn trial | straight frames in "
            "ECW (pooled) | worst Straight trial | bars |", "|---|---|---|---|---|---|"]
    for v in VARIANTS:
        s = res["summary"][v]
        out.append(f"| {v} | {_pct(s['turning_in_curve'])} of {s['turning_frames']} | "
                   f"{s['worst_turn'][0]} {_pct(s['worst_turn'][1])} | "
                   f"{_pct(s['straight_in_curve'])} of {s['straight_frames']} | "
                   f"{s['worst_straight'][0]} {_pct(s['worst_straight'][1])} | "
                   f"{'met' if s['meets_bars'] else 'not met'} |")
    out += ["", "The *(other)* rows (c3d.org's gait-pig.c3d, an adult's straight walk; BMClab "
            "Gait.c3d) are straight walks outside the bar, shown for what the reader and the "
            "rule do on other labs' marker sets.", "",
            "What the PRM adds over the threshold: the curve portion is entered only from "
            "cyclic walking (CTW), so turning frames before the walk is cyclic are not curve "
            "walking; on the straight walks the rate's edge frames (a shrunken window at the "
            "trial's start) pass the plain threshold but fall in STA. The unsmoothed baseline "
            "shows why the channel is a window mean: the pelvis's rotation within each stride "
            "alone exceeds 0.5 rad/s on most straight-walk frames. Where the shipped PRM "
            "missed turning frames, and its ECW frames that are not turning (ECW lasts at "
            "least 0.5 s):", ""]
    for r in turn_rows:
        k = r["kneectl"]
        miss = ", ".join(f"{n} in {p}" for p, n in k["missed_turning_by_portion"].items())
        out.append(f"- {r['trial']}: missed {miss or 'none'}; ECW on "
                   f"{k['curve_frames_not_turning']} frames not turning.")
    change = max(r["tg"]["knee_angle_max_abs_change_curve_on_off_deg"] for r in rows)
    out += ["",
            "## The TG during a turn", "",
            "The TG on the PRM's output for the trial, as `kneectl trajectory` runs a "
            "pressure recording (phase gated by the PRM's contacts, time equations, the "
            "shipped table; on a C3D file the command itself takes the file's strikes and "
            "toe-offs instead, docs/validation.md), prosthesis on the right. "
            "The shipped table has no ECW entries: ECW falls back to CTW "
            "(`trajectory/build.py` `DEFAULT_FALLBACKS`, flag `fallback_entry`), at the cadence "
            "of the PRM's Equation 5 (no turning-specific speed or curve). So during a turn "
            "the knee follows the level-walking curve, phase by phase, "
            + ("exactly as it would with the curve rules off" if change == 0.0 else
               f"within {change:g} deg of what it would with the curve rules off")
            + ". The file's knee angle is Plug-in-Gait `RKneeAngles` (no "
            "offset learned: the RMS includes the child's own knee zero).", "",
            "| trial | portions in the turn | ECW frames on the CTW table | TG knee change, "
            "curve on vs off | cadence in turn / other | knee RMS vs file, turning / other "
            "frames |", "|---|---|---|---|---|---|"]
    for r in rows:
        g = r["tg"]

        def cad(x: float | None) -> str:
            return "-" if x is None else f"{x:g}"

        def deg(x: float | None) -> str:
            return "-" if x is None else f"{x:.2f}"

        out.append(f"| {r['trial']} | {', '.join(g['portions_used_in_turn']) or '-'} | "
                   f"{g['fallback_frames_in_ecw']} | "
                   f"{g['knee_angle_max_abs_change_curve_on_off_deg']:g} deg | "
                   f"{cad(g['cadence_in_turn_steps_per_min'])} / "
                   f"{cad(g['cadence_other_steps_per_min'])} steps/min | "
                   f"{deg(g['knee_rms_turning_deg'])} ({g['tg_frames_turning']} fr) / "
                   f"{deg(g['knee_rms_other_deg'])} ({g['tg_frames_other']} fr) deg |")
    both = [r["tg"] for r in turn_rows if r["tg"]["knee_rms_turning_deg"] is not None
            and r["tg"]["knee_rms_other_deg"] is not None]
    if both:
        k_turn = [g["knee_rms_turning_deg"] for g in both]
        k_oth = [g["knee_rms_other_deg"] for g in both]
        out += ["", f"On the {len(both)} Turn trials with TG frames of both kinds the TG's knee "
                f"is {np.mean(k_turn):.2f} deg RMS from the file's during the turning frames "
                f"and {np.mean(k_oth):.2f} deg on the others (mean over those trials). "
                "Not done: a turn-specific table (a trial here has one "
                "or two turning strides, too few to build one; the inner and outer leg of a "
                "turn differ), and the controller (`kneectl run`) does not feed "
                "`gyro_yaw_pelvis` to its PRM (`runtime/controller.py` `PRM_AUX_CHANNELS`), "
                "so on the device the curve portion needs that wiring first."]
    return "\n".join(out) + "\n"


def write(data: Path, docs: Path) -> dict[str, Any]:
    return write_doc(docs, "turns", results(data), render)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    data = Path(args[0]) if args else Path("../shared/data")
    res = write(data, Path("docs"))
    for v in VARIANTS:
        s = res["summary"][v]
        ok = "met" if s["meets_bars"] else "not met"
        print(f"{v}: turning frames in ECW {100 * s['turning_in_curve']:.1f} %, straight "
              f"{100 * s['straight_in_curve']:.1f} %: bars {ok}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
