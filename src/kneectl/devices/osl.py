"""The Open-Source Leg's knee through opensourceleg (``pip install kneectl[osl]``).

:class:`OSLKnee` is a :class:`~kneectl.devices.device.Device` around opensourceleg's own classes:
a knee actuator (any ``opensourceleg.actuators.base.ActuatorBase``; the OSL's is a
``DephyActuator``), optionally its joint encoder (``EncoderBase``, e.g. ``AS5048B``), its load cell
(``LoadcellBase``) and a thigh IMU, plus an :class:`~kneectl.devices.device.InsoleSource` (the
OSL has no insoles: a recording played on the clock, or an LSL stream). Per control period
:meth:`read` updates them and gives a frame (knee angle from the joint encoder if there is one,
else the actuator's output position; velocity, motor current and torque from the actuator;
vertical force ``-fz`` and the sagittal moment from the load cell); :meth:`write` sends the
command's torque with :meth:`set_output_torque` in current mode. :meth:`stop` commands zero
torque and stops everything (the knee is left passive), even after a failure.

opensourceleg pins numpy < 2 (3.5.0, the newest release): install it in its own environment
(``make osl-test``). Every opensourceleg class has an offline mode (``offline=True``: the
hardware calls are stubs reading 0), which checks this adapter's calls against the library on a
machine without a leg (:func:`offline_osl`; ``make osl-test``) but measures nothing, so that a
controller behind it cannot control. ``kneectl run --device osl --osl-offline`` therefore runs
the adapter on kneectl's stand-ins of those classes with a simulated plant behind them
(:mod:`kneectl.devices.osl_offline`: the walking leg of ``--device sim``, the torque measured
from what the plant received, the frame's time the plant's), which needs no opensourceleg.

Sign: kneectl's torques and angles are knee flexion positive; ``flexion_sign`` (+1 or -1)
maps them to the actuator's output convention.
"""

from __future__ import annotations

import math
import time
from typing import Any

from kneectl.devices.device import NAN, Command, Device, InsoleSource, SensorFrame
from kneectl.devices.osl_offline import CURRENT_MODE, DEFAULT_CURRENT_GAINS, OfflineOSL
from kneectl.errors import InputError

# The OSL v2 knee's transmission (opensourceleg's examples: 9 * 83 / 18)
OSL_KNEE_GEAR_RATIO = 9.0 * 83.0 / 18.0


def _osl() -> Any:
    try:
        import opensourceleg
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("--device osl needs opensourceleg (pip install 'kneectl[osl]', "
                         f"in an environment with numpy < 2): {exc}") from None
    return opensourceleg


class OSLKnee(Device):
    """The OSL knee (see the module docstring).

    Parameters
    ----------
    actuator : opensourceleg ActuatorBase
    insoles : InsoleSource
    joint_encoder : opensourceleg EncoderBase, optional
    loadcell : opensourceleg LoadcellBase, optional
    imu : opensourceleg IMUBase, optional
        On the socket: its ``gyro_y`` x ``thigh_gyro_sign`` is the thigh's sagittal rate
        (rad/s, forward positive), which the TG's swing rule reads (``tg.toml``
        ``toe_off_thigh_rate_rad_s``; without an IMU the rule is off).
    flexion_sign : {1, -1}
    current_gains : (kp, ki, kd, ff), optional
        The actuator's current loop (default: opensourceleg's ``DEFAULT_CURRENT_GAINS``).
    offline : OfflineOSL, optional
        The simulated plant behind kneectl's offline stand-ins (``actuator`` and
        ``joint_encoder`` are then :mod:`kneectl.devices.osl_offline`'s): the frames' time is
        the plant's, and the plant's true knee angle is logged beside the readings.
    """

    tag = "osl"

    def __init__(self, actuator: Any, insoles: InsoleSource, joint_encoder: Any = None,
                 loadcell: Any = None, imu: Any = None, flexion_sign: int = 1,
                 current_gains: tuple[float, float, float, float] | None = None,
                 thigh_gyro_sign: int = 1, offline: OfflineOSL | None = None) -> None:
        super().__init__()
        if flexion_sign not in (1, -1):
            raise ValueError("flexion_sign must be 1 or -1")
        if thigh_gyro_sign not in (1, -1):
            # an IMU mounted for the other side reads the thigh's swing backwards: the swing
            # rule would then hold every real swing and start one on a shuffle's landing
            raise ValueError("thigh_gyro_sign must be 1 or -1")
        self.gyro_sign = float(thigh_gyro_sign)
        self.actuator = actuator
        self.insoles = insoles
        self.joint_encoder = joint_encoder
        self.loadcell = loadcell
        self.imu = imu
        self.sign = float(flexion_sign)
        self.current_gains = current_gains
        self.offline = offline
        self._t0 = 0.0
        self.writes = 0

    def start(self) -> None:
        if self.is_started:
            return
        standin = getattr(self.actuator, "kneectl_standin", False)
        mode: Any = CURRENT_MODE
        default_gains = DEFAULT_CURRENT_GAINS
        if not standin:
            _osl()
            from opensourceleg.actuators.base import CONTROL_MODES
            from opensourceleg.actuators.dephy import DEFAULT_CURRENT_GAINS as g

            mode = CONTROL_MODES.CURRENT
            default_gains = (g.kp, g.ki, g.kd, g.ff)

        self.insoles.start()
        self.actuator.start()
        for s in (self.joint_encoder, self.loadcell, self.imu):
            if s is not None:
                s.start()
        self.actuator.set_control_mode(mode)
        gains = default_gains if self.current_gains is None else self.current_gains
        self.actuator.set_current_gains(*gains)
        self.actuator.set_output_torque(0.0)
        self._t0 = time.perf_counter()
        super().start()

    def stop(self) -> None:
        try:
            if self.is_started:
                try:
                    self.actuator.set_output_torque(0.0)
                finally:
                    self.actuator.stop()
        finally:
            for s in (self.joint_encoder, self.loadcell, self.imu):
                if s is not None:
                    s.stop()
            self.insoles.stop()
            super().stop()

    @property
    def pressure_rate_hz(self) -> float:
        return self.insoles.rate_hz

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self.insoles.available

    @property
    def source(self) -> str:
        a = self.actuator
        off = (" (offline, simulated plant)" if self.offline is not None
               else " (offline)" if getattr(a, "is_offline", False) else "")
        return f"osl:{getattr(a, 'tag', 'knee')}{off}"

    @property
    def true_knee_angle_rad(self) -> float:
        return NAN if self.offline is None else self.offline.true_angle_rad

    def _now(self) -> float:
        if self.offline is not None:
            return self.offline.clock()
        return time.perf_counter() - self._t0

    def read(self) -> SensorFrame:
        a = self.actuator
        a.update()
        t = self._now()
        sg = self.sign
        enc = self.joint_encoder
        if enc is not None:
            enc.update()
            theta = sg * float(enc.position)
        else:
            theta = sg * float(a.output_position)
        dtheta = sg * float(a.output_velocity)
        grf = moment = NAN
        lc = self.loadcell
        if lc is not None:
            lc.update()
            grf = -float(lc.fz)
            moment = sg * float(lc.my)
        gyro = NAN
        if self.imu is not None:
            self.imu.update()
            gyro = self.gyro_sign * float(self.imu.gyro_y)
        p, seq = self.insoles.poll(t)
        torque = sg * float(a.motor_torque) * float(getattr(a, "gear_ratio", 1.0))
        return SensorFrame(t, p, seq, theta, dtheta, moment, torque,
                           float(a.motor_current) / 1000.0, grf, NAN, gyro)

    def write(self, command: Command) -> None:
        tau = command.torque_nm
        if not math.isfinite(tau):
            tau = 0.0
        self.actuator.set_output_torque(self.sign * tau)
        self.writes += 1


def offline_osl(insoles: InsoleSource, frequency_hz: int = 500) -> OSLKnee:
    """The OSL knee (DephyActuator + AS5048B joint encoder) in opensourceleg's offline mode."""
    _osl()
    from opensourceleg.actuators.dephy import DephyActuator

    act = DephyActuator(tag="knee", gear_ratio=OSL_KNEE_GEAR_RATIO, frequency=frequency_hz,
                        offline=True)
    try:
        from opensourceleg.sensors.encoder import AS5048B

        enc: Any = AS5048B(tag="knee_joint_encoder", offline=True)
    except ImportError:  # smbus2 (opensourceleg[communication]) absent: actuator only
        enc = None
    return OSLKnee(act, insoles, joint_encoder=enc)
