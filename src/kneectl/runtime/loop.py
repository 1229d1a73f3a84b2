"""The closed loop PRM -> TG -> REG -> simulated leg, with the safety supervisor.

Two simulated legs (:mod:`kneectl.plant.leg`, which the loop only senses and actuates once per
control step, as it would a real knee), both Popović's thigh/shank model (Table 1 body) with an
ideal knee motor limited to +-``limit_nm``, hip joint fixed in space:

* **knee test rig** (``walking=None``): the thigh is held vertical and still and the
  shank-with-foot swings below the knee under gravity. Optionally (``foot_force_n``) the
  prosthetic foot's recorded vertical force loads the shank end during its contacts - an
  axially loaded knee, which buckles as soon as the regulator saturates (a test of the safe
  state, not a walking simulation).
* **walking leg** (``walking=WalkingLeg(WalkingLegSim(template), force)``): the amputee's thigh
  replays a thigh-angle template (:mod:`kneectl.plant.thigh`) locked to the TG's gait cycle (a
  critically damped second-order follower, 6 Hz by default, so that it starts from standing
  and changes cadence smoothly; vertical while not walking), the shank's equation carries the
  thigh's motion (coupling terms of Eq. 9), and in stance the prosthetic foot's recorded
  vertical force acts at a centre of pressure moved between the Table 1 heel and MP sites by
  the foot's own heel/MP pressures, directed from there towards the hip joint (the horizontal
  force an insole cannot measure). The knee has a mechanical extension stop at 0 deg. The TG
  moment (N·m/kg x body mass) is the regulator's feed-forward.

Per recording frame (the PRM's rate, e.g. 100 Hz): the streaming PRM recognizes the frame, the
streaming TG gives the desired knee angle and moment, and the regulator - the patent's PID
(Eq. 23) - runs ``control_substeps`` times per frame (1 kHz for 100 Hz data) on the simulated
leg, each step checked by the :class:`~kneectl.runtime.safety.SafetySupervisor`.

What the walking leg is not: the hip does not translate (no vertical oscillation, no hip
accelerations), the foot is not kinematically constrained by the ground (the ground reaction is
an applied force), the contralateral leg and the trunk are absent. It exercises the knee under
body weight and thigh motion, which the rig does not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kneectl.plant.leg import KneeTestRig, WalkingLegSim
from kneectl.recognition.config import PRMConfig
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import PhaseRecognizer
from kneectl.regulation.pid import (
    AdaptivePIDRegulator,
    ImpedanceController,
    MeasuredMomentPID,
    PIDRegulator,
    RegulatorConfig,
    adaptive_table,
    impedance_table,
    pid_coefficients,
)
from kneectl.runtime.safety import FaultRecord, SafetyConfig, SafetySupervisor
from kneectl.sensing.calibration import Calibration
from kneectl.trajectory.config import TGConfig
from kneectl.trajectory.foot_model import HEEL_SITE, MP_SITE
from kneectl.trajectory.generator import TrajectoryGenerator
from kneectl.trajectory.table import NO_GAIT_EVENT, CompiledTable

REGULATORS = ("pid", "adaptive", "measured-moment", "impedance")
# portions in which the thigh replays the walking template (level walking; the others hold it
# vertical: no thigh data for stairs, ramps or sitting)
_WALKING = frozenset(int(p) for p in (Portion.BTW, Portion.CTW, Portion.ETW, Portion.ECW))


@dataclass(frozen=True)
class WalkingLeg:
    """The walking-leg simulation and its inputs (see the module docstring).

    Parameters
    ----------
    sim : WalkingLegSim
        The simulated leg (thigh template, thigh follower, extension stop); it keeps its
        state, so give each run a fresh one.
    foot_force_n : ndarray, shape (n,)
        The prosthetic foot's total vertical force per frame (N), e.g. gaitpdb's ``R_total``.
    foot_length_m : float
        Foot length; the centre of pressure moves between the Table 1 sites (0.14 and 0.76 of
        it from the heel).
    ankle_fraction : float
        Where the shank's axis meets the foot, as a fraction of the foot length from the heel.
    """

    sim: WalkingLegSim
    foot_force_n: np.ndarray
    foot_length_m: float = 0.26
    ankle_fraction: float = 0.25


@dataclass
class LoopResult:
    t: np.ndarray
    portion: np.ndarray
    desired_deg: np.ndarray
    knee_deg: np.ndarray
    torque_nm: np.ndarray
    safe_state: np.ndarray
    step_us: np.ndarray
    faults: list[FaultRecord] = field(default_factory=list)
    tg_deg: np.ndarray | None = None             # the TG's angle before the rate limit (deg)
    thigh_deg: np.ndarray | None = None          # walking leg: thigh angle (deg, knee forward +)
    grf_vertical_n: np.ndarray | None = None     # walking leg: applied vertical force (N)

    @property
    def rms_error_deg(self) -> float:
        """Knee against its set point (the rate-limited TG angle), outside the safe state."""
        ok = ~self.safe_state
        if not ok.any():
            return float("nan")
        return float(np.sqrt(np.mean((self.knee_deg[ok] - self.desired_deg[ok]) ** 2)))

    @property
    def rms_error_vs_tg_deg(self) -> float:
        """Knee against the TG's angle before the rate limit, outside the safe state."""
        ok = ~self.safe_state
        if not ok.any() or self.tg_deg is None:
            return float("nan")
        return float(np.sqrt(np.mean((self.knee_deg[ok] - self.tg_deg[ok]) ** 2)))


def run_loop(prm_config: PRMConfig, calibration: Calibration, sampling_rate_hz: float,
             raw: np.ndarray, available: tuple[bool, bool, bool, bool], table: CompiledTable,
             reg: RegulatorConfig, safety: SafetyConfig, mass_kg: float = 70.0,
             foot_force_n: np.ndarray | None = None, control_substeps: int = 10,
             faults_at: dict[int, str] | None = None,
             moment_feedforward: bool = False,
             walking: WalkingLeg | None = None, regulator: str = "pid",
             tg_mode: str = "time", setpoint_rate_rad_s: float | None = None,
             tg_config: TGConfig | None = None) -> LoopResult:
    """Run the loop over a recording's raw pressures (n, 4).

    ``walking``: the walking leg (its feed-forward is always on); ``None``: the knee test rig,
    loaded by ``foot_force_n`` (n,) when given, with the TG moment as feed-forward only with
    ``moment_feedforward``. ``faults_at`` injects faults for tests and demonstrations:
    frame -> ``"nan"`` (a NaN pressure sample).

    ``regulator`` (the patent's REG, gains in ``data/regulator.toml``, coefficients at the
    control period): ``"pid"`` Eq. 23; ``"adaptive"`` Eq. 24, gains per portion of
    locomotion; ``"measured-moment"`` Eq. 25-27, the PID increment on top of the measured
    moment - an ideal pylon load cell: the external moment on the shank about the knee (F1 of
    Eq. 9), which replaces the TG feed-forward; ``"impedance"`` stiffness and damping per
    portion about the TG's angle, plus the feed-forward. ``tg_mode``: the TG's time-dependent
    equations (``"time"``), static characteristics (``"static"``) or FIG. 20-21's linear
    variant (``"linear"``) on the PRM's normalized pressures, with the gate of ``tg_config``
    (default: the packaged ``tg.toml``). ``setpoint_rate_rad_s``: the set point's largest rate
    (default: the regulator config's, 10 rad/s = 573 deg/s, above the 350-450 deg/s of the
    knee's fastest swing in the training data).
    """
    if setpoint_rate_rad_s is None:
        setpoint_rate_rad_s = reg.setpoint_rate_rad_s
    if regulator not in REGULATORS:
        raise ValueError(f"regulator must be one of {', '.join(REGULATORS)}, got '{regulator}'")
    fs = float(sampling_rate_hz)
    n = raw.shape[0]
    dt = 1.0 / (fs * control_substeps)
    prm = PhaseRecognizer(prm_config, calibration, fs, available)
    side = 1 if prm_config.prosthetic_side == "right" else 0
    heel_col, mp_col = (2, 3) if side == 1 else (0, 1)
    tg = TrajectoryGenerator.from_config(table, fs, prm_config.prosthetic_side, tg_mode,
                                         tg_config)
    use_pressures = tg_mode != "time"
    lim = reg.output_limit_nm
    co = pid_coefficients(reg.pid, dt)
    pid = PIDRegulator(co, -lim, lim)
    ada = AdaptivePIDRegulator(adaptive_table(reg, dt), co, -lim, lim)
    mmp = MeasuredMomentPID(co, reg.device_gain, -lim, lim)
    imp = ImpedanceController(impedance_table(reg), reg.impedance_default, -lim, lim)
    names = {int(p): p.name for p in Portion}
    sup = SafetySupervisor(safety, dt)
    use_ff = moment_feedforward or walking is not None
    leg: KneeTestRig | WalkingLegSim = KneeTestRig() if walking is None else walking.sim
    out_t = np.arange(n) / fs
    desired = np.empty(n)
    tg_out = np.empty(n)
    knee = np.empty(n)
    torque = np.empty(n)
    safe = np.zeros(n, dtype=bool)
    portion = np.empty(n, dtype=np.int8)
    step_us = np.empty(n)
    thigh_out = np.empty(n) if walking is not None else None
    grf_out = np.empty(n) if walking is not None else None
    faults_at = faults_at or {}
    clock = time.perf_counter
    frac = 0.0
    period = 1.0
    walking_now = False
    step_max = setpoint_rate_rad_s / fs  # rad per frame
    for k in range(n):
        t0 = clock()
        row = raw[k]
        frame = (float(row[0]), float(row[1]), float(row[2]), float(row[3]))
        if faults_at.get(k) == "nan":
            frame = (math.nan, frame[1], frame[2], frame[3])
        finite = all(math.isfinite(v) or not av for v, av in zip(frame, available, strict=True))
        if finite:
            rec = prm.step(frame)
            o = tg.step(rec.portion, rec.heel_strike[side], rec.cadence_steps_per_min,
                        rec.f if use_pressures else None,
                        (rec.contact[side], rec.contact[1 - side]),
                        rec.f[heel_col] + rec.f[mp_col])
            portion[k] = rec.portion
            # set points are kept inside the knee's range of motion (no hyperextension)
            theta_d = min(max(math.radians(o.knee_angle_deg), 0.0), safety.max_angle_rad - 0.1)
            tg_out[k] = theta_d
            if k:
                # the set point moves no faster than a knee can (the contact gate and the
                # table's phase boundaries make steps, which the PID would meet saturated)
                prev = desired[k - 1]
                theta_d = min(max(theta_d, prev - step_max), prev + step_max)
            # The TG moment is a walking leg's; on the unloaded rig it would only disturb the
            # knee, so there it is applied as feed-forward only when asked (a loaded leg).
            ff = -o.knee_moment_nm_per_kg * mass_kg if use_ff else 0.0
            contact = rec.contact[side]
            cad = o.cadence_steps_per_min  # the TG's: implausible estimates rejected
            frac = o.cycle_fraction
            period = 120.0 / cad if cad == cad and cad > 0 else period
            walking_now = int(rec.portion) in _WALKING and not o.flags & NO_GAIT_EVENT
        else:
            portion[k] = portion[k - 1] if k else 0
            theta_d = desired[k - 1] if k else 0.0
            tg_out[k] = tg_out[k - 1] if k else 0.0
            ff = 0.0
            contact = False
        if isinstance(leg, KneeTestRig):
            fz = float(foot_force_n[k]) if foot_force_n is not None and contact else 0.0
            leg.load(fz)
        elif walking is not None:
            f = float(walking.foot_force_n[k])
            fz = f if contact and f > 20.0 else 0.0
            heel, mp = frame[heel_col], frame[mp_col]
            tot = heel + mp
            share_mp = mp / tot if finite and tot > 0 else 0.5
            foot = (HEEL_SITE + (MP_SITE - HEEL_SITE) * share_mp - walking.ankle_fraction)
            leg.set_gait(walking_now, frac, period, fz, foot * walking.foot_length_m,
                         control_substeps, fs)
        tau = 0.0
        # the TG runs at the frame rate; the 1 kHz regulator follows a linear ramp between
        # successive set points (a step would kick the derivative term into saturation)
        prev_d = desired[k - 1] if k else theta_d
        chi = names[int(portion[k])]  # the adaptive and impedance tables' key
        for j in range(control_substeps):
            theta, dtheta, moment = leg.sense()
            sp = prev_d + (theta_d - prev_d) * (j + 1) / control_substeps
            if regulator == "pid":
                cmd = pid.step(sp, theta, ff)
            elif regulator == "adaptive":
                cmd = ada.step(sp, theta, chi, ff)
            elif regulator == "impedance":
                cmd = imp.step(theta, dtheta, chi, ff, sp)
            else:
                cmd = mmp.step(sp, theta, moment)
            tau = sup.check(k / fs, sp, theta, dtheta, cmd, lim, finite)
            leg.actuate(tau, dt)
        desired[k] = theta_d
        knee[k] = leg.knee_angle_rad
        torque[k] = tau
        safe[k] = sup.safe
        if thigh_out is not None and grf_out is not None:
            thigh_out[k] = math.degrees(leg.thigh_angle_rad)
            grf_out[k] = fz
        step_us[k] = (clock() - t0) * 1e6
    return LoopResult(out_t, portion, np.degrees(desired), np.degrees(knee), torque, safe,
                      step_us, list(sup.log), np.degrees(tg_out), thigh_out, grf_out)
