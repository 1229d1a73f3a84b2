"""Simulated legs for the closed loop, behind the interface a real knee would offer.

A leg is sensed and actuated once per control step - :meth:`Leg.sense` then
:meth:`Leg.actuate` - like a knee actuator with an encoder and a pylon load cell; the runtime
loop sees nothing else, so a hardware driver with the same three members can take a simulated
leg's place. Legs are context managers (``with leg: ...``; a simulation has nothing to open).

Two simulations of Popović's thigh/shank model (Table 1 body, :class:`AKPModel`), hip joint
fixed in space, state (phi_S, dphi_S, phi_T, dphi_T) in rad, rad/s, knee flexion
theta = phi_T - phi_S, torques in the flexion sign (the model's u1 = M_K extends the knee, so
u1 = -tau), integrated semi-implicitly (symplectic Euler) at the control period:

* :class:`KneeTestRig`: thigh held vertical and still; the shank-with-foot swings under gravity,
  optionally loaded at its end by a vertical force (:meth:`KneeTestRig.load`);
* :class:`WalkingLegSim`: the thigh follows a template (:mod:`kneectl.plant.thigh`) through a
  critically damped second-order follower; in stance a vertical force acts at a centre of
  pressure a given distance ahead of the shank end, directed from there to the hip joint; the
  knee has a mechanical extension stop. Per frame the caller says where the gait cycle is
  (:meth:`WalkingLegSim.set_gait`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import NamedTuple

from kneectl.plant.model import AKPModel, GaitInput
from kneectl.plant.thigh import ThighTemplate


class LegReading(NamedTuple):
    """One control step's sensors: knee flexion (rad), its rate (rad/s), and the external
    moment on the shank about the knee (ground reaction, gravity, the thigh's coupling), given
    as the flexion torque that cancels it (N·m; F1 of Eq. 9: what an ideal pylon load cell
    gives the measured-moment regulator, Eq. 25-27)."""

    knee_angle_rad: float
    knee_velocity_rad_s: float
    external_moment_nm: float


class Leg(ABC):
    """A knee to sense and actuate once per control step."""

    tag: str = "leg"

    def __enter__(self) -> Leg:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @abstractmethod
    def sense(self) -> LegReading:
        """This control step's readings (call once per step, before :meth:`actuate`)."""

    @abstractmethod
    def actuate(self, torque_flexion_nm: float, dt_s: float) -> None:
        """Apply the knee torque (N·m, flexion positive) for one control period (s)."""

    @property
    @abstractmethod
    def thigh_angle_rad(self) -> float:
        """phi_T (rad, from the downward vertical, knee forward positive)."""

    @property
    @abstractmethod
    def knee_angle_rad(self) -> float:
        """Knee flexion now (rad), without the side effects of :meth:`sense`."""


class KneeTestRig(Leg):
    """Thigh held vertical and still; the shank swings below the knee (see module docstring)."""

    tag = "knee-test-rig"

    def __init__(self, model: AKPModel | None = None) -> None:
        self.model = model or AKPModel()
        self.x = (0.0, 0.0, 0.0, 0.0)
        self._inp = GaitInput(0.0, 0.0, 0.0, 0.0, 0.0)
        self._f1 = 0.0

    def load(self, vertical_force_n: float) -> None:
        """A vertical force (N, upwards) at the shank end until the next call; 0 unloads."""
        fz = vertical_force_n
        self._inp = GaitInput(0.0, 0.0, 0.0, fz, 1.0 if fz > 0 else 0.0)

    @property
    def thigh_angle_rad(self) -> float:
        return 0.0

    @property
    def knee_angle_rad(self) -> float:
        return self.x[2] - self.x[0]

    def sense(self) -> LegReading:
        ps, dps, pt, dpt = self.x
        self._f1 = self.model.forces(self.x, self._inp)[0]
        return LegReading(pt - ps, dpt - dps, self._f1)

    def actuate(self, torque_flexion_nm: float, dt_s: float) -> None:
        # the shank's own equation (Eq. 9, first row, with the thigh still)
        ps, dps, _, _ = self.x
        dds = (self._f1 - torque_flexion_nm) / self.model.a1
        vs = dps + dt_s * dds
        self.x = (ps + dt_s * vs, vs, 0.0, 0.0)


class WalkingLegSim(Leg):
    """Thigh replaying a template, shank loaded by the ground reaction in stance.

    Parameters
    ----------
    thigh : ThighTemplate
    thigh_bandwidth_hz : float
        Bandwidth of the thigh's follower of the template.
    extension_stop_rad, stop_stiffness_nm_per_rad, stop_damping_nms_per_rad : float
        The knee's mechanical extension stop: below this flexion a stiff spring-damper pushes
        back (without it a braked knee under body weight hyperextends without limit once the
        brake reaches the motor's limit).
    model : AKPModel, optional
    """

    tag = "walking-leg-sim"

    def __init__(self, thigh: ThighTemplate, thigh_bandwidth_hz: float = 6.0,
                 extension_stop_rad: float = 0.0, stop_stiffness_nm_per_rad: float = 5000.0,
                 stop_damping_nms_per_rad: float = 50.0,
                 model: AKPModel | None = None) -> None:
        self.model = model or AKPModel()
        self.thigh = thigh
        self.w = 2.0 * math.pi * thigh_bandwidth_hz
        self.stop_rad = extension_stop_rad
        self.stop_k = stop_stiffness_nm_per_rad
        self.stop_b = stop_damping_nms_per_rad
        self.x = (0.0, 0.0, 0.0, 0.0)
        self._walking = False
        self._frac = 0.0
        self._period = 1.0
        self._steps_per_frame = 1
        self._fs = 1.0
        self._j = 0
        self._fz = 0.0
        self._cop_forward = 0.0
        self._f1 = 0.0
        self._ddt = 0.0

    @property
    def thigh_angle_rad(self) -> float:
        return self.x[2]

    @property
    def knee_angle_rad(self) -> float:
        return self.x[2] - self.x[0]

    def set_gait(self, walking: bool, cycle_fraction: float, stride_s: float,
                 vertical_force_n: float, cop_forward_m: float, steps_per_frame: int,
                 frame_rate_hz: float) -> None:
        """Where the next frame is: whether the thigh walks (else it is held vertical), the
        gait-cycle fraction at the frame and the stride time (s), the foot's vertical force
        (N; 0 in swing) and the centre of pressure's distance ahead of the shank end (m),
        the frame rate (Hz) and how many control steps a frame has."""
        self._walking = walking
        self._frac = cycle_fraction
        self._period = stride_s
        self._fz = vertical_force_n
        self._cop_forward = cop_forward_m
        self._steps_per_frame = steps_per_frame
        self._fs = frame_rate_hz
        self._j = 0

    def sense(self) -> LegReading:
        ps, dps, pt, dpt = self.x
        w = self.w
        # the amputee's thigh: follows the template (or vertical) with bandwidth w
        if self._walking:
            c = min(self._frac + (self._j + 1) / (self._steps_per_frame * self._fs
                                                  * self._period), 1.0 - 1e-9)
            ref, dref, ddref = self.thigh.evaluate(c, self._period)
        else:
            ref = dref = ddref = 0.0
        self._ddt = ddref + w * w * (ref - pt) + 2.0 * w * (dref - dpt)
        fz = self._fz
        if fz > 0.0:
            # centre of pressure on the ground below the shank end, moved forward by the foot
            # model; the force points from it to the hip joint (the origin)
            b = self.model.body
            kx, ky = b.l_thigh_m * math.sin(pt), -b.l_thigh_m * math.cos(pt)
            cx = kx + b.l_shank_m * math.sin(ps) + self._cop_forward
            cy = ky - b.l_shank_m * math.cos(ps)
            fx = fz * cx / cy
            rx, ry = cx - kx, cy - ky
            sn, cs = math.sin(ps), math.cos(ps)
            inp = GaitInput(0.0, 0.0, fx, fz, 1.0, rx * sn - ry * cs, rx * cs + ry * sn)
        else:
            inp = GaitInput(0.0, 0.0, 0.0, 0.0, 0.0)
        self._f1 = self.model.forces(self.x, inp)[0]
        return LegReading(pt - ps, dpt - dps, self._f1)

    def actuate(self, torque_flexion_nm: float, dt_s: float) -> None:
        ps, dps, pt, dpt = self.x
        theta = pt - ps
        stop = 0.0  # flexion torque of the extension stop
        if theta < self.stop_rad:
            stop = (self.stop_k * (self.stop_rad - theta)
                    - self.stop_b * min(dpt - dps, 0.0))
        m = self.model
        dds = (self._f1 - torque_flexion_nm - stop - m.a2 * math.cos(pt - ps) * self._ddt) / m.a1
        vs = dps + dt_s * dds
        vt = dpt + dt_s * self._ddt
        self.x = (ps + dt_s * vs, vs, pt + dt_s * vt, vt)
        self._j += 1
