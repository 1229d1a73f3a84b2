"""The Open-Source Leg without hardware, with a plant behind it (``kneectl run --device osl
--osl-offline``).

opensourceleg's own offline mode (``offline=True``) replaces every hardware call with a stub: the
actuator reads 0 rad, 0 rad/s and 0 N·m whatever it is told. That checks that an adapter calls
the library's API, but a controller behind it cannot control anything: its torque is never
measured (the supervisor's ``actuator_disagreement`` latches within a second) and the knee
never moves. So the offline run here is kneectl's own stand-ins for the two opensourceleg
classes the OSL knee uses, with their readings taken from a simulated plant driven by the torque
the adapter commands:

* :class:`OfflineActuator` mirrors what :class:`~kneectl.devices.osl.OSLKnee` uses of
  opensourceleg's ``DephyActuator`` (``start`` / ``stop`` / ``update``,
  ``set_control_mode``, ``set_current_gains``, ``set_output_torque``; ``motor_position`` and
  ``output_position`` in rad, ``motor_velocity`` / ``output_velocity`` in rad/s,
  ``motor_current`` in mA, ``motor_torque`` in N·m at the motor, ``gear_ratio``, ``tag``,
  ``is_offline``) with the same conventions: ``set_output_torque(tau)`` becomes a motor
  current of ``int(tau / gear_ratio / NM_PER_MILLIAMP)`` mA (as ``DephyActuator`` truncates
  it; the ActPack's 0.1133 N·m/A), which is what reaches the plant, and what the actuator
  reports back as its current and torque; the motor position is the plant's true knee angle
  times the gear ratio, quantized to the motor encoder's 16384 counts per turn. A torque is
  delivered only in current mode, as on the ActPack.
* :class:`OfflineJointEncoder` mirrors opensourceleg's ``AS5048B`` (``position`` in rad): the
  plant's simulated 14-bit joint encoder.
* :class:`OfflineOSL` holds the plant and steps it: each ``actuator.update()`` (once per control
  period, from :meth:`~kneectl.devices.osl.OSLKnee.read`) first integrates one control period
  under the current commanded at the previous period, then samples the plant's sensors; its
  :meth:`~OfflineOSL.clock` is the plant's time, so the run is reproducible and may run
  faster than real time (``--fast``).

The plant is either the simulated walking leg of ``--device sim``
(:class:`~kneectl.devices.sim.SimulatedLeg`: the thigh replaying the template locked to the
recording's own gait cycle, the recorded foot force, the same sensor noise; its insoles are then
the recording's pressures at the plant's time, :attr:`OfflineOSL.insoles`) or, with live insoles
(``--lsl-stream``), the unloaded knee test rig (:class:`~kneectl.devices.sim.SimulatedKnee`).
The Open-Source Leg has no stance brake: its plant has none either (``brake_capacity_nm = 0``);
``Command.brake`` has no effect here, as on the real leg.

Nothing here talks to hardware or needs opensourceleg; ``make osl-test`` checks that every
member used here exists on opensourceleg's ``DephyActuator`` and ``AS5048B`` too
(``tests/test_hardware.py``).
"""

from __future__ import annotations

import math

from kneectl.devices.device import NAN, Command, GaitState, InsoleSource, SensorFrame
from kneectl.devices.sim import SimulatedKnee, SimulatedLeg

# the Dephy ActPack's constants as opensourceleg has them (DEPHY_ACTUATOR_CONSTANTS)
NM_PER_AMP = 0.1133
NM_PER_MILLIAMP = NM_PER_AMP / 1000.0
MOTOR_COUNT_PER_REV = 16384
RAD_PER_COUNT = 2.0 * math.pi / MOTOR_COUNT_PER_REV
# opensourceleg's DEFAULT_CURRENT_GAINS (kp, ki, kd, ff)
DEFAULT_CURRENT_GAINS = (40.0, 400.0, 0.0, 128.0)
CURRENT_MODE = "current"


class OfflineOSL:
    """The simulated plant behind the stand-ins (see the module docstring).

    Parameters
    ----------
    plant : SimulatedLeg or SimulatedKnee
        A fresh plant; a :class:`SimulatedLeg` also gives the insoles.
    gear_ratio : float
    flexion_sign : {1, -1}
        The actuator's convention, as ``runtime.toml`` ``[osl]`` says it: +1 when its
        positive output is knee flexion.
    """

    def __init__(self, plant: SimulatedLeg | SimulatedKnee, gear_ratio: float,
                 flexion_sign: int = 1) -> None:
        if flexion_sign not in (1, -1):
            raise ValueError("flexion_sign must be 1 or -1")
        self.plant = plant
        self.gear_ratio = float(gear_ratio)
        self.sign = float(flexion_sign)
        self.current_ma = 0          # the current commanded (mA; applied at the next update)
        self.current_mode = False
        self.frame: SensorFrame = SensorFrame(0.0, (NAN, NAN, NAN, NAN), -1, 0.0, 0.0)
        self.true_angle_rad = 0.0
        self.delivered_nm = 0.0      # flexion torque the plant received in the last period
        self._sampled = False
        self._started = 0
        self.insoles = _PlantInsoles(self)

    @property
    def text(self) -> str:
        if isinstance(self.plant, SimulatedLeg):
            what = ("the simulated walking leg of --device sim (Popović's thigh/shank, thigh "
                    "replaying the template locked to the recording's gait, the recorded foot "
                    "force)")
        else:
            what = SimulatedKnee.text
        return ("OSL offline: kneectl's stand-ins of opensourceleg's DephyActuator and "
                f"AS5048B read from {what}, driven by the commanded motor current; no stance "
                "brake (the OSL has none)")

    def clock(self) -> float:
        """The plant's time (s) at the last sample (0 before the first)."""
        return self.frame.t

    def open(self) -> None:
        if self._started == 0 and isinstance(self.plant, SimulatedLeg):
            self.plant.start()
        self._started += 1

    def close(self) -> None:
        self._started = max(0, self._started - 1)
        if self._started == 0 and isinstance(self.plant, SimulatedLeg):
            self.plant.stop()

    def command(self, output_torque: float) -> None:
        """``set_output_torque`` in the actuator's convention (N·m at the output)."""
        if not math.isfinite(output_torque):
            output_torque = 0.0
        self.current_ma = int(output_torque / self.gear_ratio / NM_PER_MILLIAMP)

    def update(self) -> None:
        """One control period: the plant integrates the last command, then is sampled."""
        p = self.plant
        if self._sampled:
            amps = self.current_ma if self.current_mode else 0
            tau = self.sign * amps * NM_PER_MILLIAMP * self.gear_ratio
            if isinstance(p, SimulatedLeg):
                p.write(Command(self.frame.t, tau, NAN, NAN, 0.0, False, GaitState()))
            else:
                p.write(tau)
        if isinstance(p, SimulatedLeg):
            self.frame = p.read()
            self.true_angle_rad = p.true_knee_angle_rad
        else:
            th, dth, moment, measured = p.read()
            self.frame = SensorFrame(p.time_s, (NAN, NAN, NAN, NAN), -1, th, dth, moment,
                                     measured)
            self.true_angle_rad = p.true_knee_angle_rad
        self.delivered_nm = self.frame.motor_torque_nm
        self._sampled = True


class OfflineActuator:
    """Stand-in for opensourceleg's ``DephyActuator`` in offline mode, read from the plant of
    an :class:`OfflineOSL` (see the module docstring)."""

    is_offline = True
    kneectl_standin = True

    def __init__(self, hardware: OfflineOSL, tag: str = "knee", frequency: int = 500) -> None:
        self.hw = hardware
        self.tag = tag
        self.gear_ratio = hardware.gear_ratio
        self.frequency = frequency
        self.current_gains: tuple[float, float, float, float] | None = None
        self.mode = "idle"

    def start(self) -> None:
        self.hw.open()

    def stop(self) -> None:
        self.hw.command(0.0)
        self.set_control_mode("idle")
        self.hw.close()

    def update(self) -> None:
        self.hw.update()

    def set_control_mode(self, mode: object) -> None:
        self.mode = str(getattr(mode, "name", mode)).lower()
        self.hw.current_mode = self.mode == CURRENT_MODE

    def set_current_gains(self, kp: float, ki: float, kd: float, ff: float) -> None:
        self.current_gains = (kp, ki, kd, ff)

    def set_output_torque(self, value: float) -> None:
        self.hw.command(value)

    @property
    def motor_current(self) -> float:
        """mA (whole, as the ActPack streams it): the current the plant received."""
        return float(round(self.hw.sign * self.hw.delivered_nm / self.gear_ratio
                           / NM_PER_MILLIAMP))

    @property
    def motor_torque(self) -> float:
        """N·m at the motor."""
        return self.motor_current * NM_PER_MILLIAMP

    @property
    def motor_position(self) -> float:
        """rad at the motor (the motor encoder's counts)."""
        m = self.hw.sign * self.hw.true_angle_rad * self.gear_ratio
        return RAD_PER_COUNT * round(m / RAD_PER_COUNT)

    @property
    def motor_velocity(self) -> float:
        return self.hw.sign * self.hw.frame.knee_velocity_rad_s * self.gear_ratio

    @property
    def output_position(self) -> float:
        return self.motor_position / self.gear_ratio

    @property
    def output_velocity(self) -> float:
        return self.motor_velocity / self.gear_ratio


class OfflineJointEncoder:
    """Stand-in for opensourceleg's ``AS5048B`` joint encoder in offline mode: the plant's
    simulated 14-bit joint encoder (rad, in the actuator's convention)."""

    is_offline = True
    kneectl_standin = True

    def __init__(self, hardware: OfflineOSL, tag: str = "knee_joint_encoder") -> None:
        self.hw = hardware
        self.tag = tag

    def start(self) -> None:
        return None

    def stop(self) -> None:
        return None

    def update(self) -> None:
        return None

    @property
    def position(self) -> float:
        return self.hw.sign * self.hw.frame.knee_angle_rad

    @property
    def velocity(self) -> float:
        return self.hw.sign * self.hw.frame.knee_velocity_rad_s


class _PlantInsoles(InsoleSource):
    """The walking leg's recording as the OSL's insoles: the pressures the plant was sampled
    with this period (so that the insoles and the plant's world are the same instant)."""

    def __init__(self, hw: OfflineOSL) -> None:
        self.hw = hw

    @property
    def rate_hz(self) -> float:
        p = self.hw.plant
        if not isinstance(p, SimulatedLeg):
            raise TypeError("the knee rig has no insoles: give the OSL live insoles")
        return p.pressure_rate_hz

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        p = self.hw.plant
        if not isinstance(p, SimulatedLeg):
            raise TypeError("the knee rig has no insoles: give the OSL live insoles")
        return p.available

    def start(self) -> None:
        return None

    def stop(self) -> None:
        return None

    def poll(self, t: float) -> tuple[tuple[float, float, float, float], int]:
        f = self.hw.frame
        return f.pressures, f.pressure_seq
