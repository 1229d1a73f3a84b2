"""docs/safety.md: the hazard table, generated from ``data/safety.toml`` and the fault kinds.

One row per hazard: cause, detection (its rule with the thresholds the supervisor loads, and
the latency), safe behaviour in stance and in swing, recovery, the injection that exercises it
and the test that checks it. Nothing in the table is typed by hand, so it cannot disagree with
the supervisor; ``tests/test_safety_doc.py`` checks the committed file against this renderer.
"""

from __future__ import annotations

import math
from typing import Any

from kneectl.evaluation.flexion_load import CRITERION as FLEXION_CRITERION
from kneectl.plant.leg import KneeActuator, largest_flexion_rad
from kneectl.plant.model import AKPModel
from kneectl.runtime.faults import FAULT_KINDS
from kneectl.runtime.safety import HAZARDS, SafetyConfig, load_safety_config
from kneectl.trajectory.config import load_tg_config

_BEHAVIOUR = {
    "lock": ("hold the knee where it is (stiff, damped; may straighten, never flex further) "
             "+ stance brake",
             "extend to {ext} rad at {rate} rad/s, then hold (lands on a straight knee)"),
    "torque_off": ("motor torque ramps to 0 in {ramp} s; stance brake carries the load",
                   "motor torque ramps to 0 in {ramp} s; the knee swings free until it is "
                   "straighter than {brake} rad, then the brake holds it"),
    "reject": ("the event is dropped, control continues (logged)",
               "the event is dropped, control continues (logged)"),
    "stop": ("the run stops", "the run stops"),
}

_TESTS = {
    "motor_thermal": "test_safety.py::test_thermal_budget_trips_and_cools",
    "implausible_event": "test_safety.py::test_mid_stance_heel_strike_is_rejected_and_a_loaded_"
                         "swing_lands, ::test_stance_envelope_caps_the_set_point_under_load",
    "tracking_error": "test_safety.py::test_tracking_error_and_saturation_rules_fire_at_their_"
                      "times",
    "torque_saturated": "test_safety.py::test_tracking_error_and_saturation_rules_fire_at_their_"
                        "times",
    "flexion_under_load": "test_safety.py::test_braked_knee_holds_at_twenty_phases_of_a_cycle; "
                          "test_runtime.py::test_walking_leg_on_whole_gaitpdb_recordings",
    "command_invalid": "test_safety.py::test_every_command_leaving_the_supervisor_is_finite_"
                       "and_limited",
    "sensor_stuck": "test_safety.py::test_injected_fault_is_detected_within_two_periods_held_"
                    "and_recovered; test_fault_sweep.py::test_fault_sweep_over_a_stride_meets_"
                    "each_bound, ::test_a_stuck_sensor_in_the_air_is_confirmed_by_the_load_"
                    "cell, ::test_a_still_loaded_sensor_without_a_witness_is_not_stuck",
    "actuator_disagreement": "test_safety.py::test_injected_fault_is_detected_within_two_periods_"
                             "held_and_recovered; test_fault_sweep.py::test_fault_sweep_over_a_"
                             "stride_meets_each_bound, ::test_a_motor_fault_at_a_small_command_"
                             "is_detected",
    "encoder_frozen": "test_safety.py::test_injected_fault_is_detected_within_two_periods_held_"
                      "and_recovered; test_fault_sweep.py::test_fault_sweep_over_a_stride_meets_"
                      "each_bound, ::test_a_frozen_encoder_on_a_slow_knee_is_detected",
}


DOC_MASS_KG = 70.0  # the closed-loop reports' default body mass


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_safety_doc(cfg: SafetyConfig | None = None,
                      sweep: dict[str, Any] | None = None) -> str:
    """The whole of docs/safety.md; ``sweep``: ``docs/fault_sweep.json`` (its section says
    to run ``make fault-sweep`` without it)."""
    from kneectl.reports.fault_sweep import render_sweep_section

    cfg = cfg or load_safety_config()
    ss = cfg.safe_state
    lim = cfg.limits
    th = cfg.thresholds
    gate = load_tg_config().gate
    act = KneeActuator()
    body = AKPModel().body
    heavy = 110.0

    def flex_deg(torque_nm: float, mass_kg: float) -> float:
        return math.degrees(largest_flexion_rad(torque_nm, mass_kg * 9.81, body.l_thigh_m,
                                                body.l_shank_m))

    ext70, ext_heavy = flex_deg(act.motor_limit_nm, DOC_MASS_KG), flex_deg(act.motor_limit_nm,
                                                                           heavy)
    cap = act.motor_limit_nm + act.brake_capacity_nm
    hold70, hold_heavy = flex_deg(cap, DOC_MASS_KG), flex_deg(cap, heavy)
    fmt = {"ext": f"{ss.extension_target_rad:g}", "rate": f"{ss.extend_rate_rad_s:g}",
           "ramp": f"{ss.torque_off_ramp_s:g}", "brake": f"{ss.torque_off_brake_below_rad:g}"}
    kinds: dict[str, list[str]] = {}
    for k in FAULT_KINDS.values():
        kinds.setdefault(k.hazard, []).append(f"`{k.name}`")
    out = [
        "# Safety: hazards, detection, safe behaviour, recovery",
        "",
        "<!-- generated by kneectl.reports.safety from src/kneectl/data/safety.toml; "
        "do not edit: tests/test_safety_doc.py checks it -->",
        "",
        "The hazard that matters most for an above-knee prosthesis user is the knee flexing "
        "under body weight: a fall. kneectl's supervisor (`runtime/safety.py`) checks every "
        "sensor frame and every control step against the rules below, drives the knee to a "
        "safe state chosen for the phase (under load or in the air), logs a start and an end "
        "record per hazard (`faults.jsonl`: time, code, detail, channel) and returns to normal "
        "control after a stated time of healthy signals, where the TG's set point is within "
        f"{ss.resume_band_rad:g} rad of the knee (a bumpless transfer). The table follows the "
        "hazard -> cause -> detection -> safe behaviour -> recovery -> test chain of ISO 14971 "
        "risk control and IEC 62304 traceability; it is the supervisor's own configuration "
        "rendered, so it cannot go stale.",
        "",
        "Latency: a rule is evaluated at the control step (or sensor frame) its inputs arrive; "
        "the hazard is raised at most one control period after the rule's condition (its "
        "threshold and, for timed rules, its duration) becomes true - the injection tests "
        "assert at most two periods on the walking leg at 1 kHz. That is a bound from the "
        "condition, not from the fault: a stuck sensor, an overload, a motor fault and a "
        "frozen encoder are seen only once the gait makes them contradict a witness (a load "
        "cell, a command, a moving knee); the section [Detection latency over the gait "
        "cycle](#detection-latency-over-the-gait-cycle-fault-sweep) states each kind's bound "
        "from the fault and measures it at every phase of the cycle.",
        "",
        "| hazard | cause | detection | safe behaviour in stance | in swing | recovery | "
        "injection (`--inject`) | test |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for code in HAZARDS:
        h = cfg.hazards[code]
        st, sw = _BEHAVIOUR[h.action]
        rec = ("latched: only a reset (service) ends it" if h.latched else
               f"after {h.recovery_s:g} s of healthy signals")
        if code == "motor_thermal":
            rec += (f" and the I²t below {cfg.thresholds.thermal_recover_fraction:g} of its "
                    "budget")
        if code == "sensor_out_of_range":
            rec += ("; a load fault (a prosthetic pressure above its range, the load cell's "
                    "overload; not a biased insole, which the load cell contradicts) only once "
                    "the foot then carried a plausible "
                    f"load for {th.load_fault_recovery_s:g} s in a row (earned under load)")
        test = _TESTS.get(code, "test_safety.py::test_injected_fault_is_detected_within_two_"
                                "periods_held_and_recovered")
        out.append(f"| `{code}` | {_cell(h.cause)} | {_cell(cfg.detection_text(code))} | "
                   f"{_cell(st.format(**fmt))} | {_cell(sw.format(**fmt))} | {rec} | "
                   f"{', '.join(kinds.get(code, [])) or '-'} | {test} |")
    nf_rec = cfg.hazards["sensor_nonfinite"].recovery_s
    out += [
        "",
        "## Faults that end when they end",
        "",
        "A fault that is over ends its hazard; one that is still there, or a sensor that is "
        "broken rather than interrupted, does not (issue 21):",
        "",
        f"- **A knee-angle reading lost for a moment** (non-finite for up to "
        f"{th.encoder_loss_max_s:g} s: a dropped packet, a glitch) is `sensor_nonfinite`, "
        "not a broken encoder: meanwhile the knee is dead-reckoned from the velocity sensor, "
        "and the first reading back is re-acquired when it is within "
        f"{th.encoder_reacquire_rad:g} rad of that estimate (with the velocity lost too: "
        f"when the knee could have got there at {th.velocity_limit_rad_s:g} rad/s in the "
        f"elapsed time). The hazard then ends after {nf_rec:g} s of healthy signals and "
        "normal control resumes in the resume band: the safe state ends at most "
        f"{nf_rec + 0.5:g} s after the reading is back "
        "(test_safety.py::test_a_short_encoder_loss_recovers_at_every_phase_of_a_cycle, "
        "twelve phases of a cycle; before, the reading back after 50 ms in swing, 0.06-0.26 "
        "rad from the last one, was an `encoder_jump`, latched for the rest of the walk). A "
        "reading back elsewhere, a gap longer than "
        f"{th.encoder_loss_max_s:g} s or a step without a gap is `encoder_jump`, latched "
        "(test_safety.py::test_a_broken_encoder_still_latches).",
        "- **A load fault is not over in the air**: an overload or a short on the prosthetic "
        "foot's insole reads healthy once the foot leaves the ground; its "
        "`sensor_out_of_range` ends only after the healthy time *and* a plausible loaded "
        f"stance of {th.load_fault_recovery_s:g} s (the load above "
        f"{lim.loaded_fraction:g}, fresh, every reading in range), so the next landing under "
        "the fault is met in the safe state (stance lock) and raises it again. Bound: no "
        "return to normal control while the fault lasts, and back within 1.5 s of its end "
        "(test_safety.py::test_overload_recovery_is_earned_under_load_at_every_phase_of_a_"
        "cycle, twelve phases of a cycle; before, 13 of 30 phases resumed during a 1 s "
        "tripled load). The cost: a user who stays off the foot after a load fault (sitting "
        "down) keeps the knee locked in extension until the next stance.",
        "- **Figures over the control periods**: `summary.json`'s "
        "`knee_max_flexion_under_load_deg` is the largest knee flexion over every control "
        "period with the foot under load, not over the pressure samples' last periods, which "
        "missed the periods between two samples (a landing whose load crosses the threshold "
        "while the knee is still extending from swing: several degrees on the gaitpdb walks, "
        "docs/validation.md) "
        "(test_safety.py::test_max_flexion_under_load_is_the_control_periods_maximum). It "
        "counts a knee extending under load too; the buckle verdict uses the figure while "
        "flexing, per pressure sample as before.",
        "- **Flexion under load, graded** (`summary.json` `flexion_under_load`, "
        "`kneectl.evaluation.flexion_load`, over every control period): the time in each "
        "cell of load band (0.10-0.25, 0.25-0.50, 0.50 body weight or more) by knee flexion "
        "(20, 35, 50 deg or more), the largest flexion per band, and two events the buckle "
        f"criterion does not see: {FLEXION_CRITERION}. A swing started with 0.1-0.2 body "
        "weight still on the foot (the knee from 22 to 63 deg in 0.14 s on an unseen walk) "
        "is stopped by the stance envelope's pre-swing knot (the table below); the counts on "
        "the 15 gaitpdb walks at their subjects' masses, both sides, are in docs/validation.md "
        "(test_flexion_load.py::test_no_swing_starts_on_a_loaded_foot_on_gaco09). A landing "
        "on a flexed knee (the foot coming down early in swing) is counted, not prevented: "
        "the envelope caps the set point from 0.05 body weight on, but the knee cannot "
        "extend faster than its motor.",
        "",
        *render_sweep_section(sweep, cfg),
        "## Stance is sacred: the rules that keep a loaded knee straight",
        "",
        "Rules applied before any hazard, each with its reason (Popović's 'artificial "
        "reflexes' and the patent's portion rules are their model):",
        "",
        "| rule | where | parameter | reason |",
        "|---|---|---|---|",
        "| a heel strike while the prosthetic foot has been loaded since the last strike, "
        "with no toe-off between, is rejected | TG (`trajectory/generator.py`) | - | a heel "
        "that loads late in a long stance is not a new step; restarting the cycle there sends "
        "the knee into the next stride's motion under body weight |",
        f"| in swing, a foot that takes {gate.landing_load:g} standing totals has landed | TG "
        "| `tg.toml` `landing_load` | after one slow step the clock is late and would keep the "
        "knee in swing flexion on a loaded foot |",
        f"| the swing starts only after the foot took {gate.landing_load:g} standing totals "
        f"for {gate.landing_hold_s:g} s since the strike, no sooner than "
        f"{gate.min_stance_s:g} s after it, and once it unloaded to {gate.toe_off_load:g}; "
        "until then the clock may not carry the phase past the end of stance (past terminal "
        "stance if the foot never took the load) | TG | `tg.toml` `landing_load`, "
        "`landing_hold_s`, `min_stance_s`, `toe_off_load` | a strike found in the noise of a "
        "foot in the air (single noisy samples reach the landing load; a stance lasts 0.4 s "
        "or more up to 180 steps/min) would otherwise start a second swing just before the "
        "real landing, which then finds the knee flexed |",
        "| with a thigh gyro, the swing starts only while the thigh swings forward at "
        f"{gate.toe_off_thigh_rate_rad_s:g} rad/s or more in two samples in a row, within "
        f"{gate.toe_off_thigh_window_s:g} s of the contact's end; a foot lifted without it "
        "waits at terminal stance | TG | `tg.toml` `toe_off_thigh_rate_rad_s`, "
        "`toe_off_thigh_window_s` | hip flexion starts "
        "a swing (the thigh flexes at 1-3 rad/s at toe-off); a foot lifted with the thigh "
        "still or moving back (a shuffle, a weight shift, a stop) is down again within "
        "0.1-0.3 s, and a swing started there lands the body on a knee flexed 40-50 deg "
        "(GaCo07_01 at its subject's 95 kg buckled so) |",
        f"| the clock's cadence changes by at most {gate.max_cadence_change_per_step:g} of "
        "itself per accepted strike | TG | `tg.toml` `max_cadence_change_per_step` | one slow "
        "or hurried step does not move the whole next cycle |",
        f"| with the prosthetic foot carrying {lim.envelope_full_load:g} standing totals or "
        f"more, the set point is capped at {lim.stance_max_flexion_rad:g} rad; the cap rises "
        f"linearly to {lim.preswing_max_flexion_rad:g} rad at {lim.envelope_preswing_load:g} "
        f"and to none at {lim.envelope_free_load:g} | supervisor "
        "(`SafetySupervisor.limit_setpoint`) | `safety.toml` `[limits]` | whatever the PRM "
        "and the TG decide (a portion change, a glitch), a loaded knee is not commanded into "
        "swing flexion; pre-swing flexes it as the foot unloads, and a swing does not start "
        "on a foot that still carries a tenth of the body |",
        f"| in normal control, a knee flexing while more than {lim.flexion_reflex_margin_rad:g} "
        "rad beyond its set point gets the one-way brake until it is back within the margin "
        "| supervisor (`SafetySupervisor.check`, `Command.brake`) | `safety.toml` "
        "`flexion_reflex_margin_rad` | a swing thrown past its peak by a fast thigh (the motor "
        "at its limit cannot stop it) would land the foot on a deeply flexed knee, and a "
        "stance that gives way is met before the buckle rule's timer: the flexion resistance "
        "of a hydraulic knee, as an artificial reflex |",
        "",
        "## The device's physical limits (simulated leg)",
        "",
        f"- motor: +-{act.motor_limit_nm:g} N·m (the regulator's `output_limit_nm`); the plant "
        "delivers no more whatever is commanded;",
        f"- mechanical stops: extension at {act.extension_stop_rad:g} rad, a spring-damper of "
        f"{act.stop_k:g} N·m/rad and {act.stop_b:g} N·m·s/rad; flexion at "
        f"{act.flexion_stop_rad:g} rad ({math.degrees(act.flexion_stop_rad):.0f} deg), hard "
        "and inelastic (the frame: a knee that gives way ends there);",
        f"- a stance brake of {act.brake_capacity_nm:g} N·m (a friction brake: it stops the "
        "knee when it can and slips at its capacity), engaged by the safe state while the "
        "foot is loaded or its load unknown; it resists flexion only (like the flexion valve "
        "of a hydraulic knee), so the motor can still straighten a held knee. **This is an "
        "assumption of the simulated device**, "
        "of the kind microprocessor knees carry (hydraulic or spring-applied stance "
        "resistance), not a measured one; the Open-Source Leg has none;",
        "- a simulation whose state becomes non-finite or absurd stops the run "
        "(`stop_reason = plant_diverged`, non-zero exit); the log keeps every frame up to it.",
        "",
        "## Residual risks",
        "",
        "- **Motor dead or reversed**: the supervisor detects it (`actuator_disagreement`) "
        "and switches the motor off; the knee then relies on the stance brake alone, which "
        f"engages under load and, in swing, once the knee has straightened below "
        f"{ss.torque_off_brake_below_rad:g} rad (so the foot lands on a straight knee). On a "
        "device without a brake a motor failure under load is a fall: detection is all the "
        "supervisor can give.",
        "- **Landing on a flexed knee**: a swing cut short (a stumble, a foot put down "
        "mid-swing, a hurried step beyond the table's cadences) lands the foot with the knee "
        "still in swing flexion, before any rule can straighten it. The supervisor sees the "
        "flexion under load (`tracking_error`, `flexion_under_load`); the stance lock's brake "
        "stops further flexion and the motor drives the knee back toward the stance range with "
        "all its torque (the hold's damping resists flexion only). How far that goes is "
        "physics: with the thigh vertical and the whole body weight on the foot "
        f"({DOC_MASS_KG:g} kg; {heavy:g} kg), the motor alone straightens a knee landed at "
        f"up to {ext70:.0f} deg ({ext_heavy:.0f} deg), and motor + brake stop a knee from "
        f"flexing further up to {hold70:.0f} deg ({hold_heavy:.0f} deg) "
        "(`plant.leg.largest_flexion_rad`). Between the two the knee is held flexed under the "
        "body (the closed-loop reports count 40 deg or more of it as a buckle: the user "
        "falls); beyond, it collapses onto the flexion stop. docs/stress.md (`make stress`) "
        "shows where the altered recordings get there.",
        "- **Encoder faults are latched**: after a jump, a freeze or a loss longer than "
        f"{th.encoder_loss_max_s:g} s the encoder is not trusted again until a reset "
        "(service); the knee stays locked, its angle dead-reckoned from the velocity sensor. "
        "A shorter loss is re-acquired against that estimate: a velocity sensor biased by "
        f"more than {th.encoder_reacquire_rad:g} rad over the gap makes a good reading a jump "
        "(latched, safe); an encoder that slipped by less than that during a gap is accepted "
        "with its offset.",
        "- **Loads beyond motor + brake**: a flexed knee under several body weights cannot be "
        "held by any setting here; the stance envelope keeps the knee straight enough under "
        "load that the extension stop, not the actuator, carries the body.",
        "- **Toe loading the insole misses**: the TG sees the heel and MP sensors only, and so "
        "does the supervisor on a device without a pylon load cell: load on the toes in late "
        "stance then reads as an unloading foot. With a load cell (the simulated legs give an "
        "ideal one; the Open-Source Leg has one) the supervisor takes the larger of the two.",
        "- **The thigh rate decides when a swing may start**: the gyro is used while "
        "plausible (`[thigh_gyro]` in `safety.toml`: finite, in range, not stuck and, where "
        "the thigh angle is known, agreeing with the angle's rate; otherwise the angle's rate "
        "stands in, and an `implausible_event` on channel `gyro_thigh` says so while it "
        "lasts; `summary.json` `thigh_rate_source` gives the shares). With neither (the knee "
        "rig, an insole-only replay, the LSL device, the OSL adapter as shipped, which opens "
        "no IMU) the rule is off and a shuffle step can again start a swing that lands "
        "flexed. A gyro-only device cannot have its gyro checked against an angle: one that "
        "reads 0 is caught as stuck, but one mounted reversed (`OSLKnee` `thigh_gyro_sign`) "
        "or biased by more than the swing threshold holds real swings and starts swings on "
        "shuffles; an IMU mirrored as a whole reverses its angle too and passes the check.",
        "- The thresholds were set on the 15 shared gaitpdb recordings (the only recordings "
        "with foot forces here) and the bundled sample; they are checked again on recordings "
        "kneectl has not seen.",
        "",
    ]
    return "\n".join(out)


def sweep_main(args: list[str]) -> None:
    """``python -m kneectl.reports.safety --sweep [GAITPDB_DIR] [--kinds K1,K2]``: the fault
    sweep (:mod:`kneectl.evaluation.fault_sweep`), the clean walks, docs/fault_sweep.json and
    docs/safety.md."""
    import json
    import sys
    from pathlib import Path

    from kneectl.evaluation.fault_sweep import (
        POINTS,
        STRIDES,
        clean_walks,
        config_digest,
        run_sweep,
    )
    from kneectl.reports.fault_sweep import SWEEP_JSON, load_sweep

    kinds: list[str] | None = None
    if "--kinds" in args:
        # re-run only these kinds (a change that can affect no other), keep the rest
        i = args.index("--kinds")
        kinds = args[i + 1].split(",")
        del args[i:i + 2]
    gaitpdb = Path(args[0] if args else "../shared/data/physionet-gaitpdb")
    docs = Path("docs")
    old = load_sweep(docs / SWEEP_JSON)
    points = run_sweep(kinds, progress=lambda s: print(s, file=sys.stderr, flush=True))
    new = [p.as_dict() for p in points]
    if kinds is not None:
        if old is None or old["digest"] != config_digest():
            sys.exit("kneectl.reports.fault_sweep: --kinds needs a sweep of this configuration")
        keep = [p for p in old["points"] if p["kind"] not in kinds]
        order = list(FAULT_KINDS)
        new = sorted(keep + new, key=lambda p: order.index(p["kind"]))
    data: dict[str, Any] = {"digest": config_digest(), "strides": STRIDES,
                            "points_per_stride": POINTS, "points": new}
    if gaitpdb.is_dir() and kinds is None:
        data["clean_walks"] = clean_walks(gaitpdb)
    elif old and old.get("clean_walks"):
        data["clean_walks"] = old["clean_walks"]
    (docs / SWEEP_JSON).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    (docs / "safety.md").write_text(render_safety_doc(sweep=data), encoding="utf-8")


def main() -> None:
    """``python -m kneectl.reports.safety [PATH]``: write docs/safety.md from data/safety.toml
    and docs/fault_sweep.json; ``--sweep [GAITPDB_DIR]``: run the fault sweep first
    (:func:`sweep_main`)."""
    import sys
    from pathlib import Path

    from kneectl.reports.fault_sweep import SWEEP_JSON, load_sweep

    if sys.argv[1:2] == ["--sweep"]:
        sweep_main(sys.argv[2:])
        return
    path = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/safety.md")
    path.write_text(render_safety_doc(sweep=load_sweep(path.parent / SWEEP_JSON)),
                    encoding="utf-8")


if __name__ == "__main__":
    main()
