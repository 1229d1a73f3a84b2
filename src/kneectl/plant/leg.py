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

import numpy as np

from kneectl.errors import PlantDivergedError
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


class KneeActuator:
    """The knee's physical limits, shared by the simulated legs.

    Parameters
    ----------
    motor_limit_nm : float
        The motor's peak torque (N·m): whatever is commanded, no more is delivered.
    extension_stop_rad, flexion_stop_rad : float
        Mechanical stops of the joint (rad of flexion). Beyond the extension stop a stiff
        spring-damper (``stop_stiffness_nm_per_rad``, ``stop_damping_nms_per_rad``) pushes
        back (the heel-strike impacts of normal walking reach it). The flexion stop is a hard,
        inelastic one (:meth:`flexion_stop`): a knee that gives way under body weight ends
        on the frame at about 130 deg and stays there. (A spring stop let such a knee sink to
        170 deg, where the ground reaction's line of action, from the foot to the hip, becomes
        singular, and bounce back to hyperextension: neither is a knee's behaviour.)
    brake_capacity_nm : float
        A passive stance brake (:meth:`Leg.set_brake`): while engaged it opposes the knee's
        flexion (not its extension, like the flexion-resistance valve of a hydraulic knee)
        with up to this torque - it stops the knee when it can (stick) and slips at
        its capacity when it cannot (a friction brake, integrated exactly so it adds no
        stiffness to the step). This is an assumption of the simulated device - a
        spring-applied brake or a hydraulic stance lock of the kind microprocessor knees carry,
        150 N·m by default - not a measured one: the Open-Source Leg has none (set 0); the
        hazard table in docs/safety.md states what is lost without it.

    Attributes
    ----------
    gain : float
        The actuator's health, for fault injection: delivered = gain x commanded torque
        (1 healthy, 0 dead, -1 reversed, 0 < gain < 1 weak).
    stuck_nm : float or None
        A driver stuck at this torque (fault injection).
    """

    def __init__(self, motor_limit_nm: float = 80.0, extension_stop_rad: float = 0.0,
                 flexion_stop_rad: float = 2.27, stop_stiffness_nm_per_rad: float = 5000.0,
                 stop_damping_nms_per_rad: float = 50.0,
                 brake_capacity_nm: float = 150.0) -> None:
        self.motor_limit_nm = motor_limit_nm
        self.extension_stop_rad = extension_stop_rad
        self.flexion_stop_rad = flexion_stop_rad
        self.stop_k = stop_stiffness_nm_per_rad
        self.stop_b = stop_damping_nms_per_rad
        self.brake_capacity_nm = brake_capacity_nm
        self.gain = 1.0
        self.stuck_nm: float | None = None
        self.brake = False
        self.delivered_nm = 0.0

    def torque(self, commanded_nm: float, theta: float, dtheta: float) -> float:
        """The flexion torque on the joint (N·m): the motor's (limited, after any injected
        fault) and the stops'; the brake acts in :meth:`brake_shank_velocity`."""
        lim = self.motor_limit_nm
        m = commanded_nm * self.gain if self.stuck_nm is None else self.stuck_nm
        m = lim if m > lim else -lim if m < -lim else m
        self.delivered_nm = m
        tau = m
        if theta < self.extension_stop_rad:
            tau += self.stop_k * (self.extension_stop_rad - theta) - self.stop_b * min(dtheta, 0.0)
        return tau

    def flexion_stop(self, shank: float, shank_rate: float, thigh: float,
                     thigh_rate: float) -> tuple[float, float]:
        """The shank's angle and rate (rad, rad/s) after the hard flexion stop, given both
        segments at the end of a step: a knee past ``flexion_stop_rad`` is put back on it and
        its flexing rate removed (an inelastic impact on the frame)."""
        if thigh - shank <= self.flexion_stop_rad:
            return shank, shank_rate
        # flexing (thigh faster than shank): the frame takes the relative rate
        return thigh - self.flexion_stop_rad, (thigh_rate if thigh_rate > shank_rate
                                               else shank_rate)

    def brake_shank_velocity(self, shank_rate: float, thigh_rate: float, inertia: float,
                             dt_s: float) -> float:
        """The shank's rate after the brake (rad/s), given its rate and the thigh's at the end
        of the step without the brake: the brake stops the knee (equal rates) if that takes no
        more than its capacity over the step, else it removes capacity x dt / inertia."""
        if not self.brake or self.brake_capacity_nm <= 0:
            return shank_rate
        need = (shank_rate - thigh_rate) * inertia / dt_s  # torque that stops the knee
        if need > 0:
            return shank_rate  # the knee extends: a stance brake resists flexion only
        cap = self.brake_capacity_nm
        tb = cap if need > cap else -cap if need < -cap else need
        return shank_rate - dt_s * tb / inertia


def load_flexion_moment_nm(flexion_rad: float, force_n: float, l_thigh_m: float,
                           l_shank_m: float) -> float:
    """The flexion moment (N·m) a foot force puts on the knee, thigh vertical, the force on
    the line from the shank's end to the hip (as :class:`WalkingLegSim` applies it, centre of
    pressure under the shank end): ``F l_T l_S sin(theta) / |hip - foot|``."""
    fx = -l_shank_m * math.sin(flexion_rad)
    fy = -l_thigh_m - l_shank_m * math.cos(flexion_rad)
    return force_n * l_thigh_m * l_shank_m * math.sin(flexion_rad) / math.hypot(fx, fy)


def largest_flexion_rad(torque_nm: float, force_n: float, l_thigh_m: float,
                        l_shank_m: float) -> float:
    """The largest knee flexion (rad, up to pi/2) at which ``torque_nm`` balances the load's
    flexion moment of :func:`load_flexion_moment_nm` (bisection; it rises with the flexion)."""
    lo, hi = 0.0, math.pi / 2
    if load_flexion_moment_nm(hi, force_n, l_thigh_m, l_shank_m) <= torque_nm:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if load_flexion_moment_nm(mid, force_n, l_thigh_m, l_shank_m) <= torque_nm:
            lo = mid
        else:
            hi = mid
    return lo


def _check_state(tag: str, x: tuple[float, float, float, float]) -> None:
    """A simulation whose state is non-finite or absurd has diverged: stop, say so."""
    ps, dps, pt, dpt = x
    if not (abs(ps) < 10.0 and abs(pt) < 10.0 and abs(dps) < 200.0 and abs(dpt) < 200.0):
        raise PlantDivergedError(
            f"{tag}: the simulation diverged (shank {ps:.3g} rad, {dps:.3g} rad/s; thigh "
            f"{pt:.3g} rad, {dpt:.3g} rad/s)")


class Leg(ABC):
    """A knee to sense and actuate once per control step."""

    tag: str = "leg"
    actuator: KneeActuator

    @property
    def measured_torque_nm(self) -> float:
        """The motor torque delivered in the last step (N·m, flexion positive), as the
        actuator's current sensing reports it; NaN when the device cannot measure it."""
        return self.actuator.delivered_nm

    def set_brake(self, on: bool) -> None:
        """Engage (or release) the passive stance brake of :class:`KneeActuator`."""
        self.actuator.brake = on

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
    def thigh_rate_rad_s(self) -> float:
        """d phi_T / dt (rad/s, knee forward positive): what a thigh IMU's gyro reads."""

    @property
    @abstractmethod
    def knee_angle_rad(self) -> float:
        """Knee flexion now (rad), without the side effects of :meth:`sense`."""


class KneeTestRig(Leg):
    """Thigh held vertical and still; the shank swings below the knee (see module docstring)."""

    tag = "knee-test-rig"

    def __init__(self, model: AKPModel | None = None,
                 actuator: KneeActuator | None = None) -> None:
        self.model = model or AKPModel()
        self.actuator = actuator or KneeActuator()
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
    def thigh_rate_rad_s(self) -> float:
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
        tau = self.actuator.torque(torque_flexion_nm, -ps, -dps)
        dds = (self._f1 - tau) / self.model.a1
        vs = self.actuator.brake_shank_velocity(dps + dt_s * dds, 0.0, self.model.a1, dt_s)
        ps, vs = self.actuator.flexion_stop(ps + dt_s * vs, vs, 0.0, 0.0)
        self.x = (ps, vs, 0.0, 0.0)
        _check_state(self.tag, self.x)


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
    actuator : KneeActuator, optional
        Motor limit, stops and passive brake; by default one with the stop given here.
    engage_s : float
        The thigh template fades in over this time when walking starts (and out when it
        stops), from the thigh held vertical.
    """

    tag = "walking-leg-sim"

    def __init__(self, thigh: ThighTemplate, thigh_bandwidth_hz: float = 6.0,
                 extension_stop_rad: float = 0.0, stop_stiffness_nm_per_rad: float = 5000.0,
                 stop_damping_nms_per_rad: float = 50.0,
                 model: AKPModel | None = None,
                 actuator: KneeActuator | None = None, engage_s: float = 1.0) -> None:
        self.model = model or AKPModel()
        self.thigh = thigh
        self.w = 2.0 * math.pi * thigh_bandwidth_hz
        self.actuator = actuator or KneeActuator(
            extension_stop_rad=extension_stop_rad,
            stop_stiffness_nm_per_rad=stop_stiffness_nm_per_rad,
            stop_damping_nms_per_rad=stop_damping_nms_per_rad)
        self.x = (0.0, 0.0, 0.0, 0.0)
        self.engage_s = engage_s
        self._engage = 0.0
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
    def thigh_rate_rad_s(self) -> float:
        return self.x[3]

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
        # the template engages over `engage_s` when walking starts (and disengages when it
        # stops): a thigh does not jump from standing into the template's mid-stride motion
        e = self._engage + (1.0 if self._walking else -1.0) / (
            self.engage_s * self._steps_per_frame * self._fs)
        self._engage = e = 0.0 if e < 0.0 else 1.0 if e > 1.0 else e
        if e > 0.0:
            c = min(self._frac + (self._j + 1) / (self._steps_per_frame * self._fs
                                                  * self._period), 1.0 - 1e-9)
            ref, dref, ddref = self.thigh.evaluate(c, self._period)
            ref, dref, ddref = e * ref, e * dref, e * ddref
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
        tau = self.actuator.torque(torque_flexion_nm, pt - ps, dpt - dps)
        m = self.model
        dds = (self._f1 - tau - m.a2 * math.cos(pt - ps) * self._ddt) / m.a1
        vt = dpt + dt_s * self._ddt
        vs = self.actuator.brake_shank_velocity(dps + dt_s * dds, vt, m.a1, dt_s)
        pt = pt + dt_s * vt
        ps, vs = self.actuator.flexion_stop(ps + dt_s * vs, vs, pt, vt)
        self.x = (ps, vs, pt, vt)
        self._j += 1
        _check_state(self.tag, self.x)


class WorldGait:
    """Where the simulated person's own gait cycle is, from the prosthetic foot's recorded force
    alone - never from the controller's perception of it.

    The walking leg's thigh replays its template locked to this cycle. A recorded force onset
    after at least ``min_swing_s`` unloaded is the person's heel strike; between two strikes
    ``stride_range_s`` apart the person walks, and the cycle fraction runs linearly from one
    to the next. The world is known in advance (it is the recording), so the fraction uses the
    next strike too and is continuous across strikes; the controller, which must be causal,
    never sees it. A controller that misreads the gait (a strike in mid-stance, standing taken
    for walking) meets a person who goes on as the recording did.

    Parameters
    ----------
    force_n : ndarray, shape (n,)
        The prosthetic foot's recorded vertical force per frame (N).
    frame_rate_hz : float
    on_n, off_n : float
        Contact hysteresis (N).
    min_swing_s : float
    stride_range_s : (float, float)
    """

    def __init__(self, force_n: np.ndarray, frame_rate_hz: float, on_n: float = 50.0,
                 off_n: float = 20.0, min_swing_s: float = 0.15,
                 stride_range_s: tuple[float, float] = (0.6, 2.5)) -> None:
        f = np.nan_to_num(np.asarray(force_n, dtype=np.float64), nan=0.0)
        n = f.size
        strikes = []
        contact = False
        off_since = -(10 ** 9)
        for k in range(n):
            if contact:
                if f[k] < off_n:
                    contact = False
                    off_since = k
            elif f[k] > on_n:
                contact = True
                if k - off_since >= min_swing_s * frame_rate_hz:
                    strikes.append(k)
        self.walking = np.zeros(n, dtype=bool)
        self.frac = np.zeros(n)
        self.stride_s = np.ones(n)
        lo, hi = stride_range_s
        for a, b in zip(strikes[:-1], strikes[1:], strict=True):
            d = (b - a) / frame_rate_hz
            if lo <= d <= hi:
                self.walking[a:b] = True
                self.frac[a:b] = np.arange(b - a) / (b - a)
                self.stride_s[a:b] = d
        self._k = -1

    def step(self) -> tuple[bool, float, float]:
        """The next frame -> (walking, cycle fraction, stride time in s)."""
        self._k += 1
        k = self._k
        return bool(self.walking[k]), float(self.frac[k]), float(self.stride_s[k])
