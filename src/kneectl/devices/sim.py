"""Devices without hardware: the simulated leg and the open-loop replay of a recording.

:class:`SimulatedLeg` (``kneectl run --device sim``, the default) puts one of the simulated legs
of :mod:`kneectl.plant.leg` (walking leg or knee test rig) behind the
:class:`~kneectl.devices.device.Device` interface:

* the **insoles** are a real recording's localized pressures, replayed at the recording's rate
  (a new ``pressure_seq`` per sample; with ``repeat`` the recording starts over at its end);
* the **prosthetic side's sensors** are simulated from the leg's state with the noise and
  quantization of :class:`~kneectl.runtime.config.SimSensorConfig` (``data/runtime.toml``
  ``[sim]``): the knee angle quantized like a 14-bit absolute joint encoder (2 pi / 2^14 =
  0.38 mrad), its rate with white noise (0.01 rad/s), the pylon load cell's moment and axial
  force with white noise (0.2 N·m, 2 N), on the walking leg the thigh IMU's angle exact and
  its rate (gyro) with white noise (0.01 rad/s, from its own generator, so that the other
  sensors' noise does not depend on it; the knee rig's clamped thigh has no IMU: NaN); noise
  from ``random.Random(seed)`` (reproducible);
* the **knee** applies the command's torque for one control period (ideal motor; the
  regulator's output limit is the motor's).

The walking leg's world is the recording's alone: its thigh replays the template locked to the
person's own gait cycle (:class:`~kneectl.plant.leg.WorldGait`, from the recorded foot force),
and the recorded force acts whenever it exceeds 20 N - a controller that misreads the gait
meets a world that goes on as the recording did. (The knee rig's optional load follows the
controller's contact.) The knee's actuator (:class:`~kneectl.plant.leg.KneeActuator`: motor limit,
stops, passive stance brake) follows ``Command.brake``; its delivered torque is read back as
``motor_torque_nm``.

:class:`SimulatedKnee` is the knee rig on its own, stepped by the commanded torque and read
through the same sensor models, for a device whose insoles come from elsewhere and which has no
knee of its own (an LSL stream of insoles alone, the OSL offline on live insoles).

:class:`RecordingReplay` (``--device replay``) feeds any recording kneectl reads to the
controller open loop: the pressures as recorded, and an ideal position-controlled knee (the knee
angle it reports is the last command's set point, its rate the set point's difference), so the
controller's decisions on a recording can be logged and replayed without a plant.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import numpy as np

from kneectl.devices.device import NAN, Command, Device, SensorFrame
from kneectl.plant.leg import KneeTestRig, WalkingLegSim, WorldGait
from kneectl.trajectory.foot_model import HEEL_SITE, MP_SITE


class _RecordingClock:
    """Which pressure sample is current at control period i (integer arithmetic where the
    rates are whole numbers, so that e.g. 1000 Hz / 100 Hz puts a sample every 10 periods)."""

    def __init__(self, rate_hz: float, pressure_rate_hz: float) -> None:
        self.rate = float(rate_hz)
        self.fs = float(pressure_rate_hz)
        self._ints = self.rate.is_integer() and self.fs.is_integer()
        self._r = int(self.rate)
        self._f = int(self.fs)

    def sample(self, i: int) -> int:
        if self._ints:
            return (i * self._f) // self._r
        return int(math.floor(i * self.fs / self.rate + 1e-9))


def knee_sensors(theta: float, dtheta: float, moment: float, quantum_rad: float,
                 rate_noise_rad_s: float, moment_noise_nm: float, rng: random.Random
                 ) -> tuple[float, float, float]:
    """The knee's sensors on the simulated state: the joint encoder's angle quantized to
    ``quantum_rad`` (0: exact), white noise on the rate and on the load cell's moment (in that
    order from ``rng``; 0: none)."""
    if quantum_rad:
        theta = quantum_rad * round(theta / quantum_rad)
    if rate_noise_rad_s:
        dtheta += rng.gauss(0.0, rate_noise_rad_s)
    if moment_noise_nm:
        moment += rng.gauss(0.0, moment_noise_nm)
    return theta, dtheta, moment


class SimulatedLeg(Device):
    """A simulated leg driven by a recording's insoles (see the module docstring).

    Parameters
    ----------
    raw : ndarray, shape (n, 4)
        The recording's localized pressures f_r1..f_r4 (sensor units; NaN for a missing one).
    available : tuple of 4 bool
    pressure_rate_hz : float
        The recording's rate.
    control_rate_hz : float
        The controller's rate (one :meth:`read` / :meth:`write` per period).
    leg : KneeTestRig or WalkingLegSim
        A fresh simulated leg (it keeps its state).
    foot_force_n : ndarray, shape (n,), optional
        The prosthetic foot's vertical force per sample (N), applied during the controller's
        contacts (walking leg: above 20 N; rig: the load at the shank end, when given).
    prosthetic_side : {"left", "right"}
    foot_length_m, ankle_fraction : float
        The walking leg's foot: the centre of pressure moves between the Table 1 heel and MP
        sites (0.14 and 0.76 of the foot's length from the heel) with the foot's own heel/MP
        pressures; the shank meets the foot at ``ankle_fraction`` of it.
    encoder_bits : int
        Knee angle quantization (0: none).
    velocity_noise_rad_s, moment_noise_nm, force_noise_n : float
        Standard deviations of the white noise on the knee rate and the load cell.
    seed : int
    repeat : bool
        Start the recording over at its end (for runs longer than it).
    source : str
    """

    def __init__(self, raw: np.ndarray, available: tuple[bool, bool, bool, bool],
                 pressure_rate_hz: float, control_rate_hz: float,
                 leg: KneeTestRig | WalkingLegSim, foot_force_n: np.ndarray | None = None,
                 prosthetic_side: str = "right", foot_length_m: float = 0.26,
                 ankle_fraction: float = 0.25, encoder_bits: int = 14,
                 velocity_noise_rad_s: float = 0.01, moment_noise_nm: float = 0.2,
                 force_noise_n: float = 2.0, seed: int = 0, repeat: bool = False,
                 source: str = "recording", gyro_noise_rad_s: float = 0.01) -> None:
        super().__init__()
        self.raw = np.asarray(raw, dtype=np.float64)
        self._rows = [(float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in self.raw]
        self._force = (None if foot_force_n is None
                       else [float(v) for v in np.asarray(foot_force_n, dtype=np.float64)])
        self._available = available
        self._clock = _RecordingClock(control_rate_hz, pressure_rate_hz)
        self.fs = float(pressure_rate_hz)
        self.rate = float(control_rate_hz)
        self.dt = 1.0 / self.rate
        self.leg = leg
        self.tag = f"sim-{leg.tag}"
        self._walking = isinstance(leg, WalkingLegSim)
        self._cols = (2, 3) if prosthetic_side == "right" else (0, 1)
        self.foot_length_m = foot_length_m
        self.ankle_fraction = ankle_fraction
        self._q = 2.0 * math.pi / (1 << encoder_bits) if encoder_bits > 0 else 0.0
        self._sv, self._sm, self._sf = velocity_noise_rad_s, moment_noise_nm, force_noise_n
        self._sg = gyro_noise_rad_s
        self._seed = seed
        self.repeat = repeat
        self._source = source
        self._n = len(self._rows)
        self._steps = max(1, int(round(self.rate / self.fs)))
        # plant faults for injection (runtime.faults): the foot's force multiplier and the
        # actuator's health (delivered / commanded torque) at time t
        self.load_factor: Callable[[float], float] | None = None
        self.actuator_gain: Callable[[float], float] | None = None
        self._reset()

    def _reset(self) -> None:
        self._i = 0
        self._gseq = -1
        self._k = -1
        self._fz = 0.0
        self._rng = random.Random(self._seed)
        self._rng_gyro = random.Random(self._seed + 1)
        self._world = WorldGait(np.asarray(self._force if self._force is not None else
                                           np.zeros(self._n)), self.fs)

    def start(self) -> None:
        if not self.is_started:
            self._reset()
        super().start()

    @property
    def pressure_rate_hz(self) -> float:
        return self.fs

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self._available

    @property
    def frames_total(self) -> int | None:
        if self.repeat:
            return None
        return int(math.ceil(self._n * self.rate / self.fs - 1e-9))

    @property
    def source(self) -> str:
        return self._source

    def read(self) -> SensorFrame:
        k = self._clock.sample(self._i)
        if k >= self._n and not self.repeat:
            raise EOFError("the recording is over")
        p = self._rows[k % self._n]
        if k != self._k:
            self._k = k
            if self._walking:
                self._world_sample(k % self._n)
        theta, dtheta, moment = knee_sensors(*self.leg.sense(), self._q, self._sv, self._sm,
                                             self._rng)
        g = self._rng.gauss
        fz = self._fz
        if self._sf and fz > 0.0:
            fz += g(0.0, self._sf)
        # the walking leg's thigh IMU; the knee rig's thigh is clamped to the bench and has
        # none (NaN angle and rate: the TG's swing does not wait for a thigh that cannot swing)
        gyro = thigh = NAN
        if self._walking:
            thigh = self.leg.thigh_angle_rad
            gyro = self.leg.thigh_rate_rad_s
            if self._sg:
                gyro += self._rng_gyro.gauss(0.0, self._sg)
        return SensorFrame(self._i / self.rate, p, k, theta, dtheta, moment,
                           self.leg.measured_torque_nm, NAN, fz, thigh, gyro, NAN,
                           k / self.fs)

    @property
    def true_knee_angle_rad(self) -> float:
        return self.leg.knee_angle_rad

    def _world_sample(self, k: int) -> None:
        """The walking leg's world at sample k: the recorded force and the person's own gait
        cycle (:class:`~kneectl.plant.leg.WorldGait`), never the controller's."""
        leg = self.leg
        if not isinstance(leg, WalkingLegSim):
            raise TypeError("the recorded world drives only the walking leg")
        t = self._i / self.rate
        f = self._force[k] if self._force is not None else 0.0
        lf = self.load_factor(t) if self.load_factor is not None else 1.0
        self._fz = fz = (f if f > 20.0 else 0.0) * lf
        row = self._rows[k]
        heel, mp = row[self._cols[0]], row[self._cols[1]]
        tot = heel + mp
        share_mp = mp / tot if tot > 0 else 0.5
        foot = HEEL_SITE + (MP_SITE - HEEL_SITE) * share_mp - self.ankle_fraction
        w = self._world  # the person's cycle, from the recorded strides (indexed, not stepped)
        walking, frac, stride = bool(w.walking[k]), float(w.frac[k]), float(w.stride_s[k])
        leg.set_gait(walking, frac, stride, fz, foot * self.foot_length_m, self._steps, self.fs)

    def write(self, command: Command) -> None:
        g = command.gait
        leg = self.leg
        t = self._i / self.rate
        if isinstance(leg, KneeTestRig) and g.seq != self._gseq and g.seq >= 0:
            # the rig's optional load follows the controller's contact
            self._gseq = g.seq
            k = g.seq % self._n
            f = self._force[k] if self._force is not None else 0.0
            lf = self.load_factor(t) if self.load_factor is not None else 1.0
            self._fz = (f if self._force is not None and g.contact else 0.0) * lf
            leg.load(self._fz)
        leg.set_brake(command.brake)
        if self.actuator_gain is not None:
            leg.actuator.gain = self.actuator_gain(t)
        leg.sense()  # this period's external forces, with the gait just set
        leg.actuate(command.torque_nm, self.dt)  # PlantDivergedError if it diverges
        self._i += 1


class SimulatedKnee:
    """A simulated knee without a recording behind it: the knee test rig
    (:class:`~kneectl.plant.leg.KneeTestRig`: thigh clamped, the Table 1 shank under gravity,
    unloaded) stepped once per control period by the commanded torque, read through the same
    sensor models as :class:`SimulatedLeg` (joint encoder quantized to ``encoder_bits``, white
    noise on the rate and the load cell's moment, from ``random.Random(seed)``).

    This is what a device whose own sensors lack a knee (an LSL stream of insoles alone, the
    OSL offline on live insoles) puts behind the controller so that it has a plant to control
    instead of an invented encoder: its readings are a simulation's, and the devices that use
    it say so (:attr:`text`).

    Parameters
    ----------
    control_rate_hz : float
        One :meth:`write` integrates one period of this length.
    motor_limit_nm : float
        The rig's motor (the regulator's output limit).
    brake_capacity_nm : float
        The rig's passive stance brake (:class:`~kneectl.plant.leg.KneeActuator`; 0: none).
    encoder_bits : int
    velocity_noise_rad_s, moment_noise_nm : float
    seed : int
    """

    text = ("simulated: knee test rig (thigh clamped, Popović's Table 1 shank under gravity, "
            "unloaded) driven by the commanded torque; the knee readings are the simulation's")

    def __init__(self, control_rate_hz: float, motor_limit_nm: float = 80.0,
                 brake_capacity_nm: float = 150.0, encoder_bits: int = 14,
                 velocity_noise_rad_s: float = 0.01, moment_noise_nm: float = 0.2,
                 seed: int = 0) -> None:
        if not control_rate_hz > 0:
            raise ValueError("control_rate_hz must be > 0")
        self.dt = 1.0 / float(control_rate_hz)
        self.rig = KneeTestRig()
        self.rig.actuator.motor_limit_nm = motor_limit_nm
        self.rig.actuator.brake_capacity_nm = brake_capacity_nm
        self._q = 2.0 * math.pi / (1 << encoder_bits) if encoder_bits > 0 else 0.0
        self._sv, self._sm = velocity_noise_rad_s, moment_noise_nm
        self._rng = random.Random(seed)
        self.steps = 0

    @property
    def time_s(self) -> float:
        """The simulation's time (s): one control period per :meth:`write`."""
        return self.steps * self.dt

    @property
    def true_knee_angle_rad(self) -> float:
        return self.rig.knee_angle_rad

    def read(self) -> tuple[float, float, float, float]:
        """(knee angle, knee rate, load-cell moment, delivered motor torque) as the sensors
        read them now (rad, rad/s, N·m, N·m)."""
        theta, dtheta, moment = knee_sensors(*self.rig.sense(), self._q, self._sv, self._sm,
                                             self._rng)
        return theta, dtheta, moment, self.rig.measured_torque_nm

    def write(self, torque_nm: float, brake: bool = False) -> None:
        """Apply ``torque_nm`` (flexion positive) for one control period."""
        self.rig.set_brake(brake)
        self.rig.sense()
        self.rig.actuate(torque_nm if math.isfinite(torque_nm) else 0.0, self.dt)
        self.steps += 1


class RecordingReplay(Device):
    """A recording's insoles, open loop, with an ideal position-controlled knee.

    Parameters
    ----------
    raw : ndarray, shape (n, 4)
    available : tuple of 4 bool
    pressure_rate_hz, control_rate_hz : float
    source : str
    """

    tag = "replay"

    def __init__(self, raw: np.ndarray, available: tuple[bool, bool, bool, bool],
                 pressure_rate_hz: float, control_rate_hz: float,
                 source: str = "recording") -> None:
        super().__init__()
        self._rows = [(float(r[0]), float(r[1]), float(r[2]), float(r[3]))
                      for r in np.asarray(raw, dtype=np.float64)]
        self._available = available
        self._clock = _RecordingClock(control_rate_hz, pressure_rate_hz)
        self.fs = float(pressure_rate_hz)
        self.rate = float(control_rate_hz)
        self._source = source
        self._n = len(self._rows)
        self._i = 0
        self._theta = 0.0
        self._dtheta = 0.0

    @property
    def pressure_rate_hz(self) -> float:
        return self.fs

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self._available

    @property
    def frames_total(self) -> int | None:
        return int(math.ceil(self._n * self.rate / self.fs - 1e-9))

    @property
    def source(self) -> str:
        return self._source

    def read(self) -> SensorFrame:
        k = self._clock.sample(self._i)
        if k >= self._n:
            raise EOFError("the recording is over")
        return SensorFrame(self._i / self.rate, self._rows[k], k, self._theta, self._dtheta,
                           pressure_t=k / self.fs)

    def write(self, command: Command) -> None:
        sp = command.setpoint_rad
        self._dtheta = (sp - self._theta) * self.rate
        self._theta = sp
        self._i += 1
