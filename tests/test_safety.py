"""Issue 9: hazards detected, a safe state that holds, recovery, stance rules (docs/safety.md)."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from kneectl.errors import InputError
from kneectl.evaluation.closed_loop import LoopResult, run_closed_loop
from kneectl.runtime.faults import FAULT_KINDS, Injection, list_faults, parse_injection
from kneectl.runtime.safety import (
    HAZARDS,
    SafeMode,
    SafetySupervisor,
    load_safety_config,
)

DT = 0.001  # the loop's control period on the 100 Hz sample (10 steps per frame)
RUN_S = 14.0
CFG = load_safety_config()
TH = CFG.thresholds
TH_RECOVERY_TRACKING = CFG.hazards["tracking_error"].recovery_s


@lru_cache(maxsize=1)
def _baseline() -> LoopResult:
    res, _ = run_closed_loop(None, None, None, max_duration_s=RUN_S)
    return res


def _first_time(mask: np.ndarray, t: np.ndarray, after: float) -> float:
    idx = np.flatnonzero(mask & (t >= after))
    assert idx.size, "no frame satisfies the condition"
    return float(t[idx[0]])


def _onset(kind: str) -> tuple[float, float]:
    """(injection time, extra delay the hazard's own rule needs) for each kind, chosen on the
    fault-free run so that the rule's precondition holds (a moving knee, a loaded motor)."""
    b = _baseline()
    vel = np.gradient(np.radians(b.knee_deg), b.t)
    if kind == "encoder_frozen":
        # inside a fast stretch (above 3 rad/s for 50 ms on): the rule's precondition (a
        # moving knee) then holds from the injection on, whatever the last period's rate
        fast = np.abs(vel) > 3.0
        held = fast.copy()
        for k in range(1, 6):
            held[:-k] &= fast[k:]
        return _first_time(held, b.t, 5.0), TH.encoder_frozen_s
    if kind in ("motor_dead", "motor_reversed", "motor_weak"):
        return _first_time(np.abs(b.torque_nm) > 40.0, b.t, 5.0), TH.disagreement_s
    if kind == "stuck":
        # a loaded prosthetic MP sensor while the heel moves: a stance
        return _first_time(b.grf_vertical_n > 300, b.t, 5.0), TH.stuck_s
    if kind == "overload":
        return _first_time(b.grf_vertical_n > 0.5 * 83 * 9.81, b.t, 5.0), 0.0
    if kind == "dropout":
        return 5.3, TH.max_frame_age_s
    if kind == "overrun":
        return 5.3, TH.overrun_budget * DT
    return 5.3, 0.0


def test_every_hazard_has_an_injection_kind_or_a_unit_test() -> None:
    injected = {k.hazard for k in FAULT_KINDS.values()}
    # the two raised without an injection: the thermal budget (test below) and the rejected
    # events of the stance rules (test_mid_stance_heel_strike_is_rejected, ...)
    assert set(HAZARDS) - injected == {"motor_thermal", "implausible_event", "torque_saturated",
                                       "tracking_error", "flexion_under_load"}
    assert len(HAZARDS) >= 12


@pytest.mark.parametrize("kind", sorted(FAULT_KINDS))
def test_injected_fault_is_detected_within_two_periods_held_and_recovered(kind: str) -> None:
    fk = FAULT_KINDS[kind]
    t0, rule_delay = _onset(kind)
    inj = Injection(kind, t0, fk.duration_s, fk.default_channel)
    res, summary = run_closed_loop(None, None, None, injections=[inj], max_duration_s=RUN_S)
    n = int(round(RUN_S * 100))
    assert res.t.size == n and summary["stop_reason"] == "end_of_input"  # no lost frame
    starts = [f for f in res.faults if f.event == "start" and f.code == fk.hazard]
    assert starts, f"{kind}: {fk.hazard} not raised; got {summary['hazard_codes']}"
    first = starts[0]
    if kind == "overload":
        # detected when a prosthetic pressure first exceeds the range under the tripled load
        assert first.t < t0 + 0.3
    else:
        assert first.t - t0 <= rule_delay + 2 * DT + 1e-9, (kind, first.t - t0)
    # the safe state: every torque finite and within the limit, never a buckle
    assert np.isfinite(res.torque_nm).all() and np.abs(res.torque_nm).max() <= 80.0
    assert not summary["buckled"], (kind, summary["knee_max_flexion_under_load_deg"])
    k = int(round(first.t * 100))
    assert res.safe_state[k]
    # recovery: back to normal control before the end, unless the hazard is latched
    latched = CFG.hazards[fk.hazard].latched
    end = [f for f in res.faults if f.event == "end" and f.code == fk.hazard]
    if latched:
        assert not end and res.safe_state[-1]
    else:
        assert end, f"{kind}: {fk.hazard} never ended"
        assert not res.safe_state[-100:].any(), f"{kind}: still in the safe state at the end"


def test_braked_knee_holds_at_twenty_phases_of_a_cycle() -> None:
    """A permanent fault (pressures NaN from then on) at 20 evenly spaced phases of one gait
    cycle: the knee stays within a stated band and the simulation never diverges."""
    b = _baseline()
    strikes = b.t[np.flatnonzero(np.diff((b.grf_vertical_n > 20).astype(int)) == 1) + 1]
    strikes = strikes[strikes > 6.0]
    c0, c1 = float(strikes[0]), float(strikes[1])
    worst = 0.0
    for i in range(20):
        t = round(c0 + (c1 - c0) * i / 20, 2)
        res, s = run_closed_loop(None, None, None, max_duration_s=t + 4.0,
                                 injections=[Injection("nan", t, 100.0, "fr3")])
        assert s["stop_reason"] == "end_of_input", (t, s["stop_detail"])
        k = int(round(t * 100))
        after = res.knee_deg[k:]
        assert res.safe_state[k:].all()
        # under load the knee never flexes beyond 25 deg (the stance envelope's cap) and
        # never hyperextends past the stop by more than 2 deg; the walk goes on for 4 s
        loaded = res.grf_vertical_n[k:] >= 0.5 * 83 * 9.81
        if loaded.any():
            worst = max(worst, float(after[loaded].max()))
        assert after.min() > -2.0 and after.max() < 70.0, t
    assert worst < 25.0


def test_safe_state_latches_only_what_must_latch_and_reset_clears() -> None:
    sup = SafetySupervisor(CFG, DT)
    sup.frame(0.0, 0.0, (0.1, 0.1, 0.3, 0.3))
    sup.check(0.0, 0.1, 0.1, 0.0, 5.0)
    for k in range(1, 10):  # commanded 50, delivered 0: a dead motor
        sup.check(k * DT, 0.1, 0.1, 0.0, 50.0, measured_torque_nm=0.0)
    assert sup.safe and sup.mode is SafeMode.TORQUE_OFF
    assert "actuator_disagreement" in sup.active_codes
    for k in range(10, 3000):  # healthy again for 3 s: a latched hazard stays
        if k % 10 == 0 and k > 0:
            sup.frame(k * DT, k * DT, (0.1, 0.1, 0.3, 0.3))
        sup.check(k * DT, 0.1, 0.1, 0.0, 0.0, measured_torque_nm=0.0)
    assert sup.safe and "actuator_disagreement" in sup.active_codes
    sup.reset()
    assert not sup.safe and sup.active_codes == [] and sup.mode is SafeMode.OK


def test_tracking_error_and_saturation_rules_fire_at_their_times() -> None:
    sup = SafetySupervisor(CFG, DT)
    sup.frame(0.0, 0.0, (0.1, 0.1, 0.3, 0.3))
    k = 0
    while not sup.safe:
        sup.check(k * DT, 1.0, 0.2, 0.0, 10.0)  # 46 deg behind its set point
        k += 1
        assert k < 1000
    assert sup.log[0].code == "tracking_error"
    assert abs(k * DT - TH.tracking_error_s) <= 2 * DT
    sup2 = SafetySupervisor(CFG, DT)
    k = 0
    while not sup2.safe:
        if k % 10 == 0:
            sup2.frame(k * DT, k * DT, (0.1, 0.1, 0.3, 0.3))
        sup2.check(k * DT, 0.2, 0.2, 0.0, 80.0, measured_torque_nm=80.0)
        k += 1
        assert k < 1000
    assert sup2.log[0].code == "torque_saturated"
    assert abs(k * DT - TH.saturation_s) <= 2 * DT


def test_tracking_error_spares_a_knee_closing_the_gap() -> None:
    """A set point that jumped (a landing cuts the swing set point to stance: GaCo07_01 at
    49.7 s, the knee 37 deg above it and extending at 5 rad/s) is no tracking fault while the
    knee closes the gap at ``tracking_closing_rate_rad_s`` or more; a knee that moves toward
    it more slowly (a weak motor) or away from it is one."""
    for setpoint, velocity, faults in ((0.2, -3.0, False), (0.2, -0.5, True), (1.0, -3.0, True)):
        sup = SafetySupervisor(CFG, DT)
        # the knee starts 46 deg from its set point (above it; below it in the last case);
        # |error| > 30 deg for 90 ms even when it closes the gap at 3 rad/s
        start = 1.0 if setpoint < 0.5 else 0.2
        for k in range(90):
            if k % 10 == 0:
                sup.frame(k * DT, k * DT, (0.1, 0.1, 0.3, 0.3))
            sup.check(k * DT, setpoint, start + velocity * k * DT, velocity, -10.0)
        assert ("tracking_error" in {r.code for r in sup.log}) is faults, (setpoint, velocity)


def test_tracking_error_does_not_end_while_the_error_lasts() -> None:
    """In the safe state a tracking error that persists (a knee held 46 deg from its set point,
    stress GaPt20_01 stop15) stays active: its end record ("healthy for 0.5 s") comes only once
    the knee is back within the band."""
    sup = SafetySupervisor(CFG, DT)
    n = 2000
    for k in range(n + 1000):
        if k % 10 == 0:
            sup.frame(k * DT, k * DT, (0.1, 0.1, 0.3, 0.3))
        knee = 1.0 if k < n else 0.2  # 2 s off by 46 deg, then on the set point
        sup.check(k * DT, 0.2, knee, 0.0, -10.0)
    recs = [r for r in sup.log if r.code == "tracking_error"]
    assert [r.event for r in recs] == ["start", "end"]
    assert recs[1].t >= n * DT + TH_RECOVERY_TRACKING - 2 * DT


def test_thermal_budget_trips_and_cools() -> None:
    sup = SafetySupervisor(CFG, DT)
    k = 0
    while "motor_thermal" not in sup.active_codes:
        if k % 10 == 0:
            sup.frame(k * DT, k * DT, (0.3, 0.3, 0.3, 0.3))
        sup.check(k * DT, 0.0, 0.0, 0.0, 70.0, measured_torque_nm=70.0)
        k += 1
        assert k < 60000
    expect = TH.thermal_budget_nm2_s / (70.0 ** 2 - TH.continuous_torque_nm ** 2)
    assert abs(k * DT - expect) < 0.01
    while "motor_thermal" in sup.active_codes:
        if k % 10 == 0:
            sup.frame(k * DT, k * DT, (0.3, 0.3, 0.3, 0.3))
        sup.check(k * DT, 0.0, 0.0, 0.0, 0.0, measured_torque_nm=0.0)
        k += 1
        assert k < 200000


def test_every_command_leaving_the_supervisor_is_finite_and_limited() -> None:
    sup = SafetySupervisor(CFG, DT, limit_nm=80.0)
    sup.frame(0.0, 0.0, (0.1, 0.1, 0.3, 0.3))
    for k, cmd in enumerate((math.nan, math.inf, -1e9, 1e9, 5.0)):
        out = sup.check(k * DT, 0.1, 0.1, 0.0, cmd)
        assert math.isfinite(out) and abs(out) <= 80.0
    assert sup.log[0].code == "command_invalid"


def test_stance_envelope_caps_the_set_point_under_load() -> None:
    sup = SafetySupervisor(CFG, DT)
    sup.frame(0.0, 0.0, (0.0, 0.0, 0.4, 0.4))  # the prosthetic (right) foot carries 0.8
    assert sup.limit_setpoint(0.0, 1.0) == CFG.limits.stance_max_flexion_rad
    assert any(f.code == "implausible_event" for f in sup.log)
    sup.frame(0.01, 0.01, (0.4, 0.4, 0.0, 0.0))  # in the air: no cap
    assert sup.limit_setpoint(0.01, 1.0) == 1.0


def test_mid_stance_heel_strike_is_rejected_and_a_loaded_swing_lands() -> None:
    from kneectl.resources import default_table_path
    from kneectl.trajectory.generator import TrajectoryGenerator
    from kneectl.trajectory.table import (
        STRIKE_FROM_LOAD,
        STRIKE_REJECTED,
        CompiledTable,
        load_table,
    )

    tg = TrajectoryGenerator.from_config(CompiledTable(load_table(default_table_path())), 100.0)
    ctw = 2
    tg.step(ctw, True, 110.0, None, (True, True), 1.0)  # a strike, the foot loads
    for _ in range(40):
        o = tg.step(ctw, False, 110.0, None, (True, False), 1.0)
    frac = o.cycle_fraction
    o = tg.step(ctw, True, 110.0, None, (True, False), 1.0)  # the heel loads late: no new step
    assert o.flags & STRIKE_REJECTED and o.cycle_fraction >= frac
    for _ in range(20):
        o = tg.step(ctw, False, 110.0, None, (False, True), 0.0)  # toe-off, swing
    assert o.cycle_fraction < 0.85
    o = tg.step(ctw, False, 110.0, None, (True, True), 0.6)  # weight on the foot mid-swing
    assert o.flags & STRIKE_FROM_LOAD and o.cycle_fraction == 0.0


def test_cadence_change_per_step_is_bounded() -> None:
    from kneectl.resources import default_table_path
    from kneectl.trajectory.generator import TrajectoryGenerator
    from kneectl.trajectory.table import CADENCE_LIMITED, CompiledTable, load_table

    tg = TrajectoryGenerator.from_config(CompiledTable(load_table(default_table_path())), 100.0)
    o = tg.step(2, True, 110.0, None, (True, True), 1.0)
    o = tg.step(2, False, 77.0, None, (True, False), 1.0)  # one slow step's estimate
    assert o.flags & CADENCE_LIMITED
    assert o.cadence_steps_per_min == pytest.approx(110.0 / 1.15)


def test_injection_syntax_and_listing() -> None:
    assert parse_injection("stuck@2.5:fr1") == Injection("stuck", 2.5, 1.0, "fr1")
    assert parse_injection("nan@3+0.2") == Injection("nan", 3.0, 0.2, "fr3")
    for bad in ("nan", "bogus@1", "nan@x", "nan@1:knee", "dropout@1:fr1", "nan@-1", "nan@inf"):
        with pytest.raises(InputError):
            parse_injection(bad)
    lines = list_faults()
    assert len(lines) == len(FAULT_KINDS) and all("\t-> " in ln for ln in lines)
    with pytest.raises(InputError, match="outside"):
        run_closed_loop(None, None, None, injections=[parse_injection("nan@99")])
    # --inject-nan-at is relative to the recording's start: before it is outside the run too
    with pytest.raises(InputError, match="outside"):
        run_closed_loop(None, None, -1.0)
    with pytest.raises(InputError, match="--mass"):
        run_closed_loop(None, math.inf, None)


def test_a_biased_insole_is_caught_by_the_load_cell() -> None:
    """A constant +2 body-weight offset on the prosthetic heel (a spike that stays): the
    insole then reads far more than the pylon load cell carries, and is not trusted."""
    res, s = run_closed_loop(None, None, None, max_duration_s=RUN_S,
                             injections=[Injection("spike", 5.0, 100.0, "fr3")])
    biased = [f for f in res.faults if f.code == "sensor_out_of_range" and f.channel == "insole"]
    # in stance the biased insole and the load cell both read high; the rule fires once the
    # foot unloads (the next swing), within a stride
    assert biased and biased[0].t - 5.0 <= 1.2
    assert not s["buckled"] and res.safe_state[-1]


@pytest.mark.parametrize(("kind", "duration_s"), [
    ("motor_dead", 1.0), ("motor_reversed", 1.0), ("overload", 1.0), ("encoder_frozen", 100.0),
    ("encoder_jump", 100.0)])
def test_hard_faults_at_six_phases_never_buckle(kind: str, duration_s: float) -> None:
    """The red-team's critical cases: actuator faults in swing, a tripled load, an encoder
    that freezes or slips for good - at six phases of a cycle, never a buckle or a diverged
    simulation."""
    fk = FAULT_KINDS[kind]
    for t in np.linspace(6.0, 7.1, 6):
        _, s = run_closed_loop(None, None, None, max_duration_s=10.0,
                               injections=[Injection(kind, round(float(t), 2), duration_s,
                                                     fk.default_channel)])
        assert s["stop_reason"] == "end_of_input" and not s["buckled"], (kind, t)
        assert s["knee_max_flexion_while_flexing_under_load_deg"] < 30.0, (kind, t)


@lru_cache(maxsize=1)
def _startup_baseline() -> dict:
    _, s = run_closed_loop(None, None, None, max_duration_s=7.0)
    return s


@pytest.mark.parametrize("kind", ["nan", "inf", "out_of_range", "spike", "dropout",
                                  "time_back", "time_jump", "overload"])
def test_fault_during_startup_calibration_is_detected_and_spares_the_calibration(
        kind: str) -> None:
    """Before the online calibration completes (the first ~5 s of the bundled sample) the
    link, timestamp and finiteness rules hold from the first frame and the pressure rules on
    a provisional scale; the faulty frames do not enter the calibration."""
    fk = FAULT_KINDS[kind]
    base = _startup_baseline()
    assert base["calibration"]["done_at_s"] > 3.0 and not base["hazard_codes"]
    delay = TH.max_frame_age_s if kind == "dropout" else 0.0
    t0 = 2.0
    if kind == "overload":
        # a loaded prosthetic foot (the pylon load cell sees 3x the force)
        b = _baseline()
        t0 = _first_time(b.grf_vertical_n > 0.9 * 83 * 9.81, b.t, 1.5)
        assert t0 < 4.5
    inj = Injection(kind, t0, fk.duration_s, fk.default_channel)
    res, s = run_closed_loop(None, None, None, injections=[inj], max_duration_s=7.0)
    starts = [f for f in res.faults if f.event == "start" and f.code == fk.hazard]
    assert starts, f"{kind}: {fk.hazard} not raised during start-up; got {s['hazard_codes']}"
    assert starts[0].t - t0 <= delay + 2 * DT + 1e-9, (kind, starts[0].t - t0)
    assert s["calibration"]["done_at_s"] > t0 + fk.duration_s
    w0 = base["calibration"]["weight"]
    # frames a rule rejects stay out of the window (1 %: the window loses a few frames); an
    # overload is seen only while 3x the force exceeds the load cell's threshold, and the
    # frames of the same overload below it are indistinguishable from a heavier user: the
    # bound is then that they do not set the weight (with them all, +39 %)
    bound = 0.05 if kind == "overload" else 0.01
    assert abs(s["calibration"]["weight"] - w0) <= bound * w0, (kind, s["calibration"])
    assert np.isfinite(res.torque_nm).all() and not s["buckled"]


def test_second_channel_of_an_active_hazard_gets_its_own_record() -> None:
    sup = SafetySupervisor(CFG, DT, 80.0, (0.0, 0.0, 0.0, 0.0), 100.0)
    sup.frame(0.0, 0.0, (10.0, 10.0, 10.0, 10.0))
    sup.frame(0.01, 0.01, (math.nan, 10.0, 10.0, 10.0))
    sup.frame(0.02, 0.02, (math.nan, 10.0, math.nan, 10.0))
    sup.frame(0.03, 0.03, (math.nan, 10.0, math.nan, 10.0))
    nf = [(f.event, f.channel) for f in sup.log if f.code == "sensor_nonfinite"]
    assert nf == [("start", "fr1"), ("channel", "fr3")]
    for k in range(60):
        t = 0.04 + k * 0.01
        sup.frame(t, t, (10.0, 10.0, 10.0, 10.0))
        for _ in range(10):
            sup.check(t, 0.1, 0.1, 0.0, 0.0)
    end = [f for f in sup.log if f.code == "sensor_nonfinite" and f.event == "end"]
    assert len(end) == 1 and end[0].channel == "fr1,fr3"


def test_flexion_reflex_brakes_only_a_knee_flexing_beyond_its_set_point() -> None:
    sup = SafetySupervisor(CFG, DT, 80.0, (0.0, 0.0, 0.0, 0.0), 100.0)
    m = CFG.limits.flexion_reflex_margin_rad
    sup.check(0.0, 1.0, 1.0, 0.0, 10.0)
    assert not sup.brake and not sup.safe
    sup.check(0.001, 1.0 - m - 0.005, 1.0, 3.0, 10.0)   # beyond the margin, flexing
    assert sup.brake and not sup.safe
    sup.check(0.002, 1.0 - m - 0.005, 1.0, -3.0, 10.0)  # beyond it but extending: free
    assert not sup.brake
    sup.check(0.003, 1.0 - m + 0.01, 1.0, 3.0, 10.0)    # flexing within the margin
    assert not sup.brake and not sup.safe


def test_a_frozen_insole_is_caught_by_the_load_cell() -> None:
    """A hung insole task that keeps sending its last frame (every channel unchanged; red team
    F6: 60 s of walking on a knee locked straight, nothing logged) is sensor_stuck once the
    load cell, an independent witness, moves; the same still frames with a still load cell
    (quiet standing on quantized sensors) are not."""
    for cell_moves, faults in ((True, True), (False, False)):
        sup = SafetySupervisor(CFG, DT)
        sup.calibrated((0.0, 0.0, 0.0, 0.0), 1.0)
        frame = (0.25, 0.25, 0.2, 0.3)
        for k in range(100):  # 1 s of frames at 100 Hz
            t = k * 0.01
            sup.frame(t, t, frame)
            sup.axial_load(t, 0.5 + (0.4 * math.sin(6.0 * t) if cell_moves else 0.0))
        recs = [r for r in sup.log if r.code == "sensor_stuck"]
        assert bool(recs) is faults
        if faults:
            assert recs[0].channel == "insole" and recs[0].t <= TH.stuck_s + 0.03


# -- issue 21: faults that end when they end -------------------------------------------------

@lru_cache(maxsize=1)
def _cycle() -> list[float]:
    """Twelve instants spread over one gait cycle of the bundled walk, from a heel strike
    once the TG drives the knee (it engages at ~7.1 s, after the online calibration)."""
    b = _baseline()
    assert b.engaged is not None and b.grf_vertical_n is not None
    on = float(b.t[np.flatnonzero(b.engaged)[0]])
    contact = np.asarray(b.grf_vertical_n > 20, dtype=int)
    strikes = b.t[np.flatnonzero(np.diff(contact) == 1) + 1]
    strikes = strikes[strikes > on + 1.0]
    c0, c1 = float(strikes[0]), float(strikes[1])
    return [round(c0 + (c1 - c0) * i / 12, 3) for i in range(12)]


def test_a_short_encoder_loss_recovers_at_every_phase_of_a_cycle() -> None:
    """Issue 21 item 1: a 50 ms encoder NaN is a transient loss, not a jump: the reading that
    comes back (the knee moved meanwhile, up to 0.26 rad in swing) is re-acquired against the
    knee dead-reckoned from the velocity sensor, sensor_nonfinite ends and normal control
    resumes; before, encoder_jump fired at the return and stayed latched for the rest of the
    walk."""
    fk = FAULT_KINDS["encoder_nan"]
    rec = CFG.hazards["sensor_nonfinite"].recovery_s
    for t0 in _cycle():
        res, s = run_closed_loop(None, None, None, max_duration_s=t0 + 2.5,
                                 injections=[Injection("encoder_nan", t0, fk.duration_s,
                                                       "knee_angle")])
        assert "encoder_jump" not in s["hazard_codes"], (t0, s["faults"])
        nf = [f for f in res.faults if f.code == "sensor_nonfinite"]
        assert [f.event for f in nf] == ["start", "end"] and nf[0].t - t0 <= 2 * DT, t0
        k = int(round((t0 + fk.duration_s) * 100))
        back = np.flatnonzero(~res.safe_state[k:])
        # the bound: the hazard's healthy time, then the resume band (within a stride)
        assert back.size and back[0] / 100.0 <= rec + 0.5, (t0, back[:1])
        assert not res.safe_state[-50:].any() and not s["buckled"], t0


def test_a_broken_encoder_still_latches() -> None:
    """A reading that stays lost beyond encoder_loss_max_s, or comes back elsewhere than the
    knee went, or jumps without a gap: encoder_jump, latched, at three phases."""
    lost = TH.encoder_loss_max_s
    for t0 in _cycle()[::4]:
        cases = [
            ([Injection("encoder_nan", t0, 100.0, "knee_angle")], t0 + lost),
            # lost for 50 ms and back 0.5 rad off (a magnet that slipped during the gap)
            ([Injection("encoder_nan", t0, 0.05, "knee_angle"),
              Injection("encoder_jump", t0, 0.2, "knee_angle")], t0 + 0.05),
            ([Injection("encoder_jump", t0, 0.2, "knee_angle")], t0),
        ]
        for inj, when in cases:
            res, s = run_closed_loop(None, None, None, max_duration_s=t0 + 2.0,
                                     injections=inj)
            jumps = [f for f in res.faults if f.code == "encoder_jump"]
            assert jumps and jumps[0].event == "start", (t0, inj, s["hazard_codes"])
            assert -DT - 1e-9 <= jumps[0].t - when <= 2 * DT + 1e-9, (t0, inj, jumps[0].t - when)
            assert not [f for f in jumps if f.event == "end"] and res.safe_state[-1]
            assert not s["buckled"], (t0, inj)


def test_encoder_reacquisition_without_a_velocity_sensor_is_bounded_by_the_velocity_limit(
        ) -> None:
    """With the velocity lost too, the reading back after a gap is plausible when the knee
    could have got there at the velocity limit in the elapsed time."""
    gap = 0.02
    for step, jumps in ((0.9 * TH.velocity_limit_rad_s * gap, False),
                        (1.5 * TH.velocity_limit_rad_s * (gap + DT), True)):
        sup = SafetySupervisor(CFG, DT)
        sup.check(0.0, 0.3, 0.3, 0.0, 0.0)
        n = int(round(gap / DT))
        for k in range(1, n + 1):
            sup.check(k * DT, 0.3, math.nan, math.nan, 0.0)
        sup.check((n + 1) * DT, 0.3, 0.3 + step, 0.0, 0.0)
        assert ("encoder_jump" in sup.active_codes) is jumps, step


def test_overload_recovery_is_earned_under_load_at_every_phase_of_a_cycle() -> None:
    """Issue 21 item 2: a tripled load (1 s) injected at twelve phases of a cycle: once
    detected, the supervisor does not return to normal control while the overload lasts (a
    foot in the air reads healthy; before, 13 of 30 phases resumed and the next landing at ~3
    body weights came under normal control), and it does return after it, within the next
    loaded stance."""
    fk = FAULT_KINDS["overload"]
    for t0 in _cycle():
        res, s = run_closed_loop(None, None, None, max_duration_s=t0 + 4.0,
                                 injections=[Injection("overload", t0, fk.duration_s, "")])
        starts = [f for f in res.faults if f.code == "sensor_out_of_range"
                  and f.event == "start"]
        assert starts, t0
        k0, k1 = int(round(starts[0].t * 100)), int(round((t0 + fk.duration_s) * 100))
        assert res.safe_state[k0:k1].all(), (t0, "normal control under the overload")
        back = np.flatnonzero(~res.safe_state[k1:])
        assert back.size and back[0] / 100.0 <= 1.5, (t0, back[:1])
        assert not s["buckled"], t0


def test_a_load_fault_does_not_end_in_the_air() -> None:
    """The supervisor alone: an overload on the prosthetic heel, then the foot in the air
    with healthy frames for 2 s - still active; then a plausible stance - it ends after
    load_fault_recovery_s."""
    sup = SafetySupervisor(CFG, DT)
    sup.calibrated((0.0, 0.0, 0.0, 0.0), 1.0)
    t = 0.0
    k = 0

    def frames(raw: tuple[float, float, float, float], s: float) -> None:
        nonlocal t, k
        for _ in range(int(round(s / DT))):
            if k % 10 == 0:
                sup.frame(t, t, raw)
            sup.check(t, 0.05, 0.05, 0.0, 0.0)
            k += 1
            t = k * DT

    frames((0.3, 0.3, 0.5, 0.5), 0.2)
    frames((0.3, 0.3, 3.5, 0.5), 0.05)  # above the range: a load fault
    assert "sensor_out_of_range" in sup.active_codes
    frames((0.6, 0.6, 0.0, 0.0), 2.0)    # the prosthetic foot in the air, healthy
    assert "sensor_out_of_range" in sup.active_codes and sup.safe
    frames((0.3, 0.3, 0.4, 0.4), TH.load_fault_recovery_s - 0.02)
    assert "sensor_out_of_range" in sup.active_codes
    frames((0.3, 0.3, 0.4, 0.4), 0.05)
    assert "sensor_out_of_range" not in sup.active_codes


def test_max_flexion_under_load_is_the_control_periods_maximum(tmp_path: Path) -> None:
    """Issue 21 item 5: summary.json's knee_max_flexion_under_load_deg is the largest flexion
    over the log's control periods (1 kHz), not over the pressure samples' last periods
    (100 Hz, which miss what happens between two samples: a load that crosses the
    threshold in the middle of one, a peak between two). Body masses that put the load
    threshold at different instants of the loading and the unloading, and a dead motor at
    three phases of a cycle (before: 0.75 deg under-reported at 45 kg, 0.51 at 95 kg)."""
    from kneectl.evaluation.buckle import BUCKLE_LOAD_SHARE
    from kneectl.runtime.log import read_log

    runs: list[tuple[float, Injection | None]] = [(m, None) for m in (45.0, 65.0, 95.0)]
    runs += [(83.0, Injection("motor_dead", t0, 1.0, "motor")) for t0 in _cycle()[::4]]
    for i, (mass, inj) in enumerate(runs):
        out = tmp_path / str(i)
        _, s = run_closed_loop(None, mass, None, max_duration_s=14.0,
                               injections=[inj] if inj else None, out=out)
        tab = read_log(out)
        knee = np.degrees(tab.column("knee_true_rad").to_numpy())
        grf = tab.column("grf_vertical_n").to_numpy()
        want = float(np.max(knee[np.nan_to_num(grf) >= BUCKLE_LOAD_SHARE * mass * 9.81]))
        assert s["knee_max_flexion_under_load_deg"] == round(want, 2), (mass, inj, want)
