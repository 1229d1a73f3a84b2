"""The closed-loop section of docs/validation.md, rendered from
:func:`kneectl.evaluation.closed_loop.closed_loop_results` (no number typed in)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kneectl.evaluation.closed_loop import (
    ClosedLoopRecord,
    buckle_criterion,
    closed_loop_results,
)


def render_closed_loop(results: list[ClosedLoopRecord]) -> list[str]:
    rows = ["| recording | duration (s) | knee RMS outside / whole run (deg) | knee RMS vs the "
            "TG angle (deg) | at the torque limit (s) | hazards (safe state) | time in safe "
            "state (s) | largest flexion under load (deg) | ... while flexing: kneectl / "
            "envelope off (deg) | buckled: kneectl / envelope off |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        rows.append(
            f"| {r.name} | {r.duration_s:.1f} | {r.rms_deg:.2f} / {r.rms_whole_run_deg:.2f} | "
            f"{r.rms_vs_tg_deg:.2f} | {r.saturated_s:.2f} | {'; '.join(r.hazards) or '-'} | "
            f"{r.safe_state_s:.2f} | {r.max_flexion_under_load_deg:.1f} | "
            f"{r.max_flexion_flexing_under_load_deg:.1f} / "
            f"{r.baseline_max_flexion_flexing_under_load_deg:.1f} | "
            f"{'yes' if r.buckled else 'no'} / {'yes' if r.baseline_buckled else 'no'} |")
    n = len(results)
    clean = sum(1 for r in results if not r.hazards)
    buckles = sum(r.buckled for r in results)
    base_buckles = sum(r.baseline_buckled for r in results)
    worst = max(results, key=lambda r: r.max_flexion_flexing_under_load_deg)
    rms = [r.rms_deg for r in results]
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
            f"{np.nanmin(rms):.2f}-{np.nanmax(rms):.2f} deg", ""] + rows + [""]


def closed_loop_markdown(gaitpdb: Path) -> list[str]:
    """:func:`closed_loop_results` rendered."""
    return render_closed_loop(closed_loop_results(gaitpdb))
