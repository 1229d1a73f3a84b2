"""Closing the loop on the prosthesis model: a regulator drives the knee, the "amputee" drives
the hip, and the knee angle must follow a desired trajectory.

The hip torque is the amputee's: the inverse-dynamics hip torque of the desired motion plus a
PD on the thigh angle (stiff, so that the thigh follows its recorded path). The knee torque comes
from the regulator under test, in **flexion** convention: the regulator's output tau_flex > 0
flexes the knee (the model's u1 = M_K extends it, so u1 = -tau_flex). The knee flexion angle is
theta = phi_T - phi_S (rad).

Which closed-loop simulator is which: this one is the **design study's** (Popović 1991,
``kneectl study torque-limits``): one gait cycle of the full two-joint model, RK4, the hip
torque prescribed, the ground reaction of the recorded trial - it compares regulators
(:mod:`kneectl.regulation.protocol`, the runtime's own) on a known desired motion. The
**runtime's** closed loop is the controller on a :class:`~kneectl.devices.device.Device`; its
simulated leg is :class:`kneectl.devices.sim.SimulatedLeg` (``kneectl run``). Nothing else
simulates the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kneectl.datasets.gait_input import DesiredMotion
from kneectl.plant.model import AKPModel, GaitInput

# (k, theta_desired, theta, dtheta, tau_flex_ff, measured_moment) -> tau_flex (N·m); the
# measured moment is the external moment on the shank a pylon load cell would read, in the
# flexion sign (the torque the knee must add to cancel it).
KneeLaw = Callable[[int, float, float, float, float, float], float]


@dataclass
class KneeTrackingResult:
    t: np.ndarray
    knee_desired_rad: np.ndarray
    knee_rad: np.ndarray
    knee_torque_flex_nm: np.ndarray

    @property
    def rms_error_deg(self) -> float:
        return float(np.degrees(np.sqrt(np.mean((self.knee_rad - self.knee_desired_rad) ** 2))))

    @property
    def max_error_deg(self) -> float:
        return float(np.degrees(np.max(np.abs(self.knee_rad - self.knee_desired_rad))))


def track_knee(model: AKPModel, motion: DesiredMotion, law: KneeLaw,
               hip_kp_nm_per_rad: float = 800.0, hip_kd_nms_per_rad: float = 40.0,
               substeps: int = 2) -> KneeTrackingResult:
    """Simulate one cycle at the motion's period h with the knee law in the loop."""
    n = motion.n_cycle
    h = motion.h_s
    ff_knee, ff_hip = model.inverse_dynamics(
        motion.phi_s, motion.phi_t, motion.dphi_s, motion.dphi_t, motion.ddphi_s,
        motion.ddphi_t, motion.inputs)
    x = (float(motion.phi_s[0]), float(motion.dphi_s[0]), float(motion.phi_t[0]),
         float(motion.dphi_t[0]))
    theta_d = motion.phi_t - motion.phi_s
    knee = np.empty(n + 1)
    tau = np.empty(n)
    knee[0] = x[2] - x[0]
    for k in range(n):
        inp = GaitInput(*motion.inputs[k])
        # an ideal pylon load cell: the external moment on the shank about the knee (ground
        # reaction, gravity, hip-acceleration and coupling terms: F1 of Eq. 9), in flexion sign
        moment = model.forces(x, inp)[0]
        theta = x[2] - x[0]
        dtheta = x[3] - x[1]
        tau_flex = law(k, float(theta_d[k + 1]), theta, dtheta, -float(ff_knee[k]), moment)
        u1 = -tau_flex
        u2 = (float(ff_hip[k]) + hip_kp_nm_per_rad * (float(motion.phi_t[k]) - x[2])
              + hip_kd_nms_per_rad * (float(motion.dphi_t[k]) - x[3]))
        for _ in range(substeps):
            x = model.step_rk4(x, (u1, u2), inp, h / substeps)
        tau[k] = tau_flex
        knee[k + 1] = x[2] - x[0]
    return KneeTrackingResult(motion.cycle(motion.t), motion.cycle(theta_d), knee, tau)
