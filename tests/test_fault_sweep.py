"""Issue 21 items 3 and 6: each fault kind's detection bound, over the gait cycle.

The in-suite sweep: three kinds (a stuck pressure channel, a dead motor, a frozen encoder) at
ten evenly spaced fractions of one stride of the bundled walk; ``make fault-sweep`` runs every
kind at 3 x 10 points (docs/fault_sweep.json, docs/safety.md). The supervisor-only tests pin
each new witness, and a still sensor, knee or motor without one is not a fault.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import pytest
from pydantic import ValidationError

from kneectl.evaluation.fault_sweep import (
    FRAME_S,
    SweepPoint,
    clean_walks,
    gait_points,
    latency_bound_periods,
    run_point,
)
from kneectl.evaluation.stress import RECORDS
from kneectl.runtime.safety import SafetySupervisor, SafetyThresholds, load_safety_config

DT = 0.001
CFG = load_safety_config()
TH = CFG.thresholds


@lru_cache(maxsize=1)
def _points() -> list[tuple[int, float, float]]:
    return gait_points(10, 1)


@pytest.mark.parametrize("kind", ["stuck", "motor_dead", "encoder_frozen"])
def test_fault_sweep_over_a_stride_meets_each_bound(kind: str) -> None:
    """Ten points of a stride: detected by the kind's hazard within its bound (the fixed one,
    or the rule's precondition found in the run's log plus the rule's time), never a buckle,
    never back in normal control while the fault lasts, back after it unless latched. Before:
    a stuck channel took 500-740 periods wherever it froze (in the air too), a dead motor up to
    60, a frozen encoder on a slow knee until the knee sped up."""
    pts: list[SweepPoint] = [run_point(kind, s, f, t, CFG) for s, f, t in _points()]
    for p in pts:
        where = (kind, p.fraction, p.t_s, p.latency_periods, p.bound_periods)
        assert p.detected and p.latency_periods is not None, where
        assert p.bound_periods is not None and p.latency_periods <= p.bound_periods, where
        assert not p.buckled and p.resumed_under_fault == 0, where
        assert p.recovered is not p.latched, where
    if kind == "stuck":
        # frozen with the foot in the air (the load cell reads it unloaded): the fixed bound
        fixed = latency_bound_periods("stuck", CFG)
        assert fixed is not None
        air = [p for p in pts if p.bound_periods == fixed]
        assert len(air) >= 3 and all(p.latency_periods is not None
                                     and p.latency_periods <= fixed for p in air)
        assert max(p.latency_periods or 0 for p in pts) < 509  # the best case


# -- the witnesses, on the supervisor alone ---------------------------------------------------

def _stuck_run(frames: int, fr4: float, partner: list[float], cell: list[float] | None,
               side: str = "right") -> SafetySupervisor:
    """Frames at 100 Hz: sensor fr4 (or fr2 on the left) frozen at ``fr4``, its partner and the
    load cell as given per frame."""
    sup = SafetySupervisor(CFG, DT, prosthetic_side="right")
    sup.calibrated((0.0, 0.0, 0.0, 0.0), 1.0)
    for k in range(frames):
        t = k * FRAME_S
        raw = (0.3, 0.3, partner[k], fr4) if side == "right" else (partner[k], fr4, 0.3, 0.3)
        sup.frame(t, t, raw)
        if cell is not None:
            sup.axial_load(t, cell[k])
    return sup


def _stuck_at(sup: SafetySupervisor) -> float | None:
    recs = [r for r in sup.log if r.code == "sensor_stuck" and r.event == "start"]
    return recs[0].t if recs else None


def test_a_stuck_sensor_in_the_air_is_confirmed_by_the_load_cell() -> None:
    """The prosthetic MP frozen at 0.4 while the load cell reads the leg unloaded (a swing):
    stuck after stuck_confirm_s, not stuck_s (before: 0.5 s and only once the heel moved)."""
    n = 100
    sup = _stuck_run(n, 0.4, [0.0] * n, [0.01] * n)
    t = _stuck_at(sup)
    assert t is not None and t <= TH.stuck_confirm_s + 2 * FRAME_S + 1e-9, t


def test_a_stuck_sensor_is_confirmed_by_the_load_cell_moving() -> None:
    """Frozen at 0.6 in stance while the leg's load swings by 0.8 body weights."""
    n = 100
    cell = [0.9 - 0.8 * min(1.0, k / 8) for k in range(n)]
    sup = _stuck_run(n, 0.6, [0.2] * n, cell)
    t = _stuck_at(sup)
    assert t is not None and t <= TH.stuck_confirm_s + 2 * FRAME_S + 1e-9, t


def test_a_stuck_sound_foot_sensor_is_confirmed_by_a_large_partner_move() -> None:
    """The sound foot has no load cell: its heel moving by 0.7 confirms a frozen MP."""
    n = 100
    partner = [0.1 + 0.7 * min(1.0, k / 10) for k in range(n)]
    sup = _stuck_run(n, 0.5, partner, None, side="left")
    t = _stuck_at(sup)
    assert t is not None and t <= TH.stuck_confirm_s + 2 * FRAME_S + 1e-9, t


def test_a_still_loaded_sensor_without_a_witness_is_not_stuck() -> None:
    """Quiet standing on quantized sensors: every reading constant, the load cell steady (and
    a small partner move, below the confirming one, before stuck_s): no fault."""
    n = 200
    sup = _stuck_run(n, 0.4, [0.4] * n, [0.8] * n)
    assert _stuck_at(sup) is None
    n = int(TH.stuck_s / FRAME_S) - 5
    partner = [0.2 + 0.3 * min(1.0, k / 10) for k in range(n)]
    sup = _stuck_run(n, 0.4, partner, [0.8 + 0.3 * min(1.0, k / 10) for k in range(n)])
    assert _stuck_at(sup) is None


def _motor(command: float, delivered: float, steps: int) -> SafetySupervisor:
    sup = SafetySupervisor(CFG, DT)
    sup.frame(0.0, 0.0, (0.1, 0.1, 0.3, 0.3))
    for k in range(steps):
        sup.check(k * DT, 0.1, 0.1, 0.0, command, measured_torque_nm=delivered)
    return sup


def test_a_motor_fault_at_a_small_command_is_detected() -> None:
    """A dead (0 of 8 N·m), reversed (-4 of 4) or weak (20 % of 8) motor below the 15 N·m tier:
    actuator_disagreement within disagreement_low_s (before: never, until the command grew);
    a motor delivering 70 % of a small command is not one."""
    n = int(round(TH.disagreement_low_s / DT)) + 3
    for cmd, got, fault in ((8.0, 0.0, True), (4.0, -4.0, True), (8.0, 1.6, True),
                            (8.0, 5.6, False), (3.0, 0.0, False)):
        sup = _motor(cmd, got, n)
        assert ("actuator_disagreement" in sup.active_codes) is fault, (cmd, got)


def test_a_frozen_encoder_on_a_slow_knee_is_detected() -> None:
    """The angle frozen while the velocity sensor reads 0.5 rad/s (a mid-stance knee, below
    the 1 rad/s rule): encoder_frozen once the dead-reckoned knee moved drift_rad (40 ms;
    before: never while the knee stayed slow); a still knee with a velocity bias of 0.02
    rad/s is not frozen, however long it stands."""
    for v, steps, fault in ((0.5, 60, True), (0.02, 5000, False), (-0.5, 60, True)):
        sup = SafetySupervisor(CFG, DT)
        for k in range(steps):
            if k % 10 == 0:
                sup.frame(k * DT, k * DT, (0.3, 0.3, 0.3, 0.3))
            sup.check(k * DT, 0.2, 0.2, v, 0.0)
        codes = {r.code for r in sup.log}
        assert ("encoder_frozen" in codes) is fault, (v, codes)
        if fault:
            t = next(r.t for r in sup.log if r.code == "encoder_frozen")
            assert t <= TH.encoder_frozen_drift_rad / abs(v) + 3 * DT, t


def test_a_velocity_spike_is_not_a_frozen_encoder() -> None:
    """A still knee whose velocity sensor reads 40 rad/s for 10 ms: velocity_limit (the
    sensor's fault), not a latched encoder_frozen (the drift rule, first written without the
    limit, blamed the encoder in 18 of 30 sweep points)."""
    sup = SafetySupervisor(CFG, DT)
    for k in range(100):
        if k % 10 == 0:
            sup.frame(k * DT, k * DT, (0.3, 0.3, 0.3, 0.3))
        sup.check(k * DT, 0.2, 0.2, 40.0 if 50 <= k < 60 else 0.0, 0.0)
    codes = {r.code for r in sup.log}
    assert "velocity_limit" in codes and "encoder_frozen" not in codes, codes


def test_the_confirming_tiers_may_only_shorten_a_rule() -> None:
    for bad in ({"stuck_confirm_s": 0.6}, {"stuck_confirm_min_load": 0.01},
                {"disagreement_low_nm": 20.0}, {"disagreement_low_fraction": 0.2},
                {"encoder_frozen_drift_rad": 0.0}):
        with pytest.raises(ValidationError):
            SafetyThresholds(**bad)  # type: ignore[arg-type]


def test_clean_walks_raise_no_new_hazard(shared_data: Path) -> None:
    """The stress report's three gaitpdb walks, clean: no sensor_stuck, no
    actuator_disagreement, no encoder_frozen - nothing but the rejected events they always
    had (docs/safety.md gives all 15 walks' counts from make fault-sweep)."""
    walks = clean_walks(shared_data / "physionet-gaitpdb", RECORDS)
    for w in walks:
        assert set(w["hazards"]) <= {"implausible_event"}, w
    assert len(walks) == len(RECORDS)
