"""The closed-loop section of docs/validation.md, rendered from
:func:`kneectl.evaluation.closed_loop.closed_loop_results` (no number typed in)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kneectl.evaluation.closed_loop import (
    MIN_SWING_S,
    SWING_FORCE_N,
    ClosedLoopRecord,
    buckle_criterion,
    closed_loop_results,
    closed_loop_results_own_mass,
)
from kneectl.evaluation.flexion_load import CRITERION as FLEXION_CRITERION


def render_closed_loop(results: list[ClosedLoopRecord]) -> list[str]:
    rows = ["| recording | duration (s) | knee RMS outside / whole run (deg) | knee RMS vs the "
            "TG angle (deg) | at the torque limit (s) | hazards (safe state) | time in safe "
            "state (s) | largest flexion under load (deg) | ... while flexing: kneectl / "
            "envelope off (deg) | buckled: kneectl / envelope off | swings | median peak "
            "swing flexion: kneectl / envelope off (deg) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        rows.append(
            f"| {r.name} | {r.duration_s:.1f} | {r.rms_deg:.2f} / {r.rms_whole_run_deg:.2f} | "
            f"{r.rms_vs_tg_deg:.2f} | {r.saturated_s:.2f} | {'; '.join(r.hazards) or '-'} | "
            f"{r.safe_state_s:.2f} | {r.max_flexion_under_load_deg:.1f} | "
            f"{r.max_flexion_flexing_under_load_deg:.1f} / "
            f"{r.baseline_max_flexion_flexing_under_load_deg:.1f} | "
            f"{'yes' if r.buckled else 'no'} / {'yes' if r.baseline_buckled else 'no'} | "
            f"{r.swings} | {r.swing_peak_median_deg:.1f} / "
            f"{r.baseline_swing_peak_median_deg:.1f} |")
    n = len(results)
    clean = sum(1 for r in results if not r.hazards)
    buckles = sum(r.buckled for r in results)
    base_buckles = sum(r.baseline_buckled for r in results)
    worst = max(results, key=lambda r: r.max_flexion_flexing_under_load_deg)
    rms = [r.rms_deg for r in results]
    peaks = [r.swing_peak_median_deg for r in results]
    base_peaks = [r.baseline_swing_peak_median_deg for r in results]
    return ["## Closed loop: the walking leg on whole gaitpdb recordings", "",
            "`kneectl run` (walking leg, PID, time-dependent equations, 70 kg) on each "
            "recording's full length: PRM -> TG -> PID at 1 kHz -> supervisor -> Popović's "
            "model with the replayed thigh and the recorded foot force, which acts whatever "
            f"the PRM makes of it (docs/runtime.md, docs/safety.md). A buckle: "
            f"{buckle_criterion()}. The baseline is the same "
            "loop with the supervisor's stance envelope off. The TG's contact gate, its stance "
            "rules, the set-point rate limit and the safety thresholds were developed on these "
            "recordings; there is no held-out set with foot forces for the loop.", "",
            f"- buckles: **{buckles} of {n}** (envelope off: {base_buckles} of {n}); "
            f"recordings that never needed the safe state: {clean} of {n}; largest flexion "
            f"while flexing under load {worst.max_flexion_flexing_under_load_deg:.1f} deg "
            f"({worst.name}); knee tracking RMS outside the safe state "
            f"{np.nanmin(rms):.2f}-{np.nanmax(rms):.2f} deg; median peak flexion of the "
            f"world foot's swings (its force below {SWING_FORCE_N:g} N for {MIN_SWING_S:g} s "
            "or longer: a knee kept straight would never buckle, and would trip its user) "
            f"{np.nanmin(peaks):.1f}-{np.nanmax(peaks):.1f} deg (envelope off "
            f"{np.nanmin(base_peaks):.1f}-{np.nanmax(base_peaks):.1f})", ""] + rows + [""]


def render_own_mass(results: list[ClosedLoopRecord]) -> list[str]:
    """The runs at the subjects' own masses, right and left prosthetic side side by side."""
    by = {(r.name, r.side): r for r in results}
    names = sorted({r.name for r in results})
    rows = ["| recording | body mass (kg) | right: buckled | right: largest flexion under load "
            "/ while flexing (deg) | right: hazards (safe state) | right: time in safe state "
            "(s) | right: median peak swing flexion (deg) | right: loaded swing starts / "
            "flexed landings | left: buckled | left: largest flexion under load / while "
            "flexing (deg) | left: hazards (safe state) | left: time in safe state (s) | left: "
            "median peak swing flexion (deg) | left: loaded swing starts / flexed landings |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n in names:
        cells = [n, f"{by[(n, 'right')].mass_kg:g}"]
        for side in ("right", "left"):
            r = by[(n, side)]
            cells += ["yes" if r.buckled else "no",
                      f"{r.max_flexion_under_load_deg:.1f} / "
                      f"{r.max_flexion_flexing_under_load_deg:.1f}",
                      "; ".join(r.hazards) or "-", f"{r.safe_state_s:.2f}",
                      f"{r.swing_peak_median_deg:.1f}",
                      f"{r.loaded_swing_starts} / {r.flexed_landings}"]
        rows.append("| " + " | ".join(cells) + " |")
    summary = []
    for side in ("right", "left"):
        rs = [r for r in results if r.side == side]
        worst = max(rs, key=lambda r: r.max_flexion_flexing_under_load_deg)
        summary.append(
            f"- prosthesis on the {side}: buckles **{sum(r.buckled for r in rs)} of "
            f"{len(rs)}**; recordings that never needed the safe state: "
            f"{sum(1 for r in rs if not r.hazards)} of {len(rs)}; largest flexion while "
            f"flexing under load {worst.max_flexion_flexing_under_load_deg:.1f} deg "
            f"({worst.name}); loaded swing starts {sum(r.loaded_swing_starts for r in rs)}, "
            f"flexed landings {sum(r.flexed_landings for r in rs)}"
            + "".join(f" ({r.name}: {r.worst_flexion_event})" for r in rs
                      if r.worst_flexion_event))
    masses = [r.mass_kg for r in results]
    return ["### At each subject's own body mass, prosthesis on either side", "",
            "The same loop at the body mass in gaitpdb's `demographics.txt` (70 kg where it "
            f"has none; {min(masses):g}-{max(masses):g} kg), with the prosthetic side the "
            "recording's right foot and, separately, its left (`--side left`): a heavier body "
            "loads the same knee more, and the other foot's steps are another set of steps. "
            "The TG's thigh rule (`tg.toml` `toe_off_thigh_rate_rad_s`, docs/safety.md) was "
            "designed on these runs (GaCo07_01 at 95 kg; GaCo01_01, GaCo05_01 and GaCo09_01 "
            "on the left), so they too are not held out.", "",
            "The graded flexion under load (`summary.json` `flexion_under_load`, over every "
            f"control period; {FLEXION_CRITERION}): a swing started on a loaded foot, or a "
            "foot landing on a flexed knee, counts here though it stays under the buckle "
            "criterion. The stance envelope's pre-swing knot (`safety.toml` "
            "`envelope_preswing_load`, `preswing_max_flexion_rad`; docs/safety.md) is there "
            "to keep the first at zero.", ""] + summary + [""] + rows + [""]


def closed_loop_markdown(gaitpdb: Path) -> list[str]:
    """:func:`closed_loop_results` and :func:`closed_loop_results_own_mass` rendered."""
    return (render_closed_loop(closed_loop_results(gaitpdb))
            + render_own_mass(closed_loop_results_own_mass(gaitpdb)))
