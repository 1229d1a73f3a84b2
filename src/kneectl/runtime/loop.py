"""The closed loop PRM -> TG -> REG -> simulated knee, with the safety supervisor.

The simulated leg is a knee test rig: the thigh is held vertical and still (hip fixed) and the
shank-with-foot of Popović's model (Table 1 body) swings below the knee under gravity. Optionally
(``foot_force_n``) the prosthetic foot's recorded vertical force loads the shank end during its
contacts - an axially loaded knee, which buckles as soon as the regulator saturates (a test of
the safe state, not a walking simulation). The knee motor is ideal and limited to
+-``limit_nm``.

Per recording frame (the PRM's rate, e.g. 100 Hz): the streaming PRM recognizes the frame, the
streaming TG gives the desired knee angle and moment (N·m/kg x body mass), and the regulator -
the patent's PID (Eq. 23; the TG moment as feed-forward only with ``moment_feedforward``, since
the rig's shank carries no body weight) - runs ``control_substeps`` times
per frame (1 kHz for 100 Hz data) on the simulated knee, each step checked by the
:class:`~kneectl.runtime.safety.SafetySupervisor`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from kneectl.plant.model import AKPModel, GaitInput
from kneectl.recognition.config import PRMConfig
from kneectl.recognition.prm import PhaseRecognizer
from kneectl.regulation.pid import PIDRegulator, RegulatorConfig, pid_coefficients
from kneectl.runtime.safety import FaultRecord, SafetyConfig, SafetySupervisor
from kneectl.sensing.calibration import Calibration
from kneectl.trajectory.generator import TrajectoryGenerator
from kneectl.trajectory.table import CompiledTable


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

    @property
    def rms_error_deg(self) -> float:
        ok = ~self.safe_state
        if not ok.any():
            return float("nan")
        return float(np.sqrt(np.mean((self.knee_deg[ok] - self.desired_deg[ok]) ** 2)))


def run_loop(prm_config: PRMConfig, calibration: Calibration, sampling_rate_hz: float,
             raw: np.ndarray, available: tuple[bool, bool, bool, bool], table: CompiledTable,
             reg: RegulatorConfig, safety: SafetyConfig, mass_kg: float = 70.0,
             foot_force_n: np.ndarray | None = None, control_substeps: int = 10,
             faults_at: dict[int, str] | None = None,
             moment_feedforward: bool = False) -> LoopResult:
    """Run the loop over a recording's raw pressures (n, 4).

    ``foot_force_n`` (n,) is the prosthetic foot's vertical force that loads the rig (default:
    none). ``faults_at`` injects faults for tests and demonstrations: frame -> ``"nan"``
    (a NaN pressure sample).
    """
    fs = float(sampling_rate_hz)
    n = raw.shape[0]
    dt = 1.0 / (fs * control_substeps)
    prm = PhaseRecognizer(prm_config, calibration, fs, available)
    side = 1 if prm_config.prosthetic_side == "right" else 0
    tg = TrajectoryGenerator(table, fs, prm_config.prosthetic_side)
    lim = reg.output_limit_nm
    pid = PIDRegulator(pid_coefficients(reg.pid, dt), -lim, lim)
    sup = SafetySupervisor(safety, dt)
    model = AKPModel()
    # state: (phi_S, dphi_S, phi_T, dphi_T); thigh fixed at 0, knee flexion = -phi_S
    x = (0.0, 0.0, 0.0, 0.0)
    out_t = np.arange(n) / fs
    desired = np.empty(n)
    knee = np.empty(n)
    torque = np.empty(n)
    safe = np.zeros(n, dtype=bool)
    portion = np.empty(n, dtype=np.int8)
    step_us = np.empty(n)
    faults_at = faults_at or {}
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        row = raw[k]
        frame = (float(row[0]), float(row[1]), float(row[2]), float(row[3]))
        if faults_at.get(k) == "nan":
            frame = (math.nan, frame[1], frame[2], frame[3])
        finite = all(math.isfinite(v) or not av for v, av in zip(frame, available, strict=True))
        if finite:
            rec = prm.step(frame)
            o = tg.step(rec.portion, rec.heel_strike[side], rec.cadence_steps_per_min)
            portion[k] = rec.portion
            # set points are kept inside the knee's range of motion (no hyperextension)
            theta_d = min(max(math.radians(o.knee_angle_deg), 0.0), safety.max_angle_rad - 0.1)
            # The TG moment is a walking leg's; on the unloaded rig it would only disturb the
            # knee, so it is applied as feed-forward only when asked (a loaded leg).
            ff = -o.knee_moment_nm_per_kg * mass_kg if moment_feedforward else 0.0
            contact = rec.contact[side]
        else:
            portion[k] = portion[k - 1] if k else 0
            theta_d = desired[k - 1] if k else 0.0
            ff = 0.0
            contact = False
        fz = float(foot_force_n[k]) if foot_force_n is not None and contact else 0.0
        inp = GaitInput(0.0, 0.0, 0.0, fz, 1.0 if fz > 0 else 0.0)
        tau = 0.0
        # the TG runs at the frame rate; the 1 kHz regulator follows a linear ramp between
        # successive set points (a step would kick the derivative term into saturation)
        prev_d = desired[k - 1] if k else theta_d
        for j in range(control_substeps):
            theta = -x[0]
            dtheta = -x[1]
            sp = prev_d + (theta_d - prev_d) * (j + 1) / control_substeps
            cmd = pid.step(sp, theta, ff)
            tau = sup.check(k / fs, sp, theta, dtheta, cmd, lim, finite)
            # thigh held by the rig: the shank's own equation (Eq. 9, first row, with the
            # thigh still), integrated semi-implicitly (symplectic Euler) at the control rate
            f1, _ = model.forces(x, inp)
            dds = (f1 - tau) / model.a1
            v = x[1] + dt * dds
            x = (x[0] + dt * v, v, 0.0, 0.0)
        desired[k] = theta_d
        knee[k] = -x[0]
        torque[k] = tau
        safe[k] = sup.safe
        step_us[k] = (clock() - t0) * 1e6
    return LoopResult(out_t, portion, np.degrees(desired), np.degrees(knee), torque, safe,
                      step_us, list(sup.log))
