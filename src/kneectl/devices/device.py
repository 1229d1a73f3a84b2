"""What the controller talks to: a :class:`Device` read once and written once per control period.

In the spirit of opensourceleg's actuator and sensor bases: typed abstract properties, a
``start()`` / ``stop()`` pair, a context manager (``with device: ...`` starts and stops it) and a
``tag``. Per control period the runtime calls :meth:`Device.read` (a :class:`SensorFrame`), gives
the frame to the controller and :meth:`Device.write` s the :class:`Command` it returns - nothing
else. A simulated leg, a replayed recording, the Open-Source Leg and an LSL stream are devices
(:mod:`kneectl.devices.sim`, :mod:`kneectl.devices.osl`, :mod:`kneectl.devices.lsl`).

:class:`DeviceWrapper` is the hook for fault injection and sensor models: a device decorator that
transforms each frame read and each command written (``DeviceWrapper(dev, on_read=f,
on_write=g)``); the wrapped device is started and stopped with the wrapper.

Units: angles in rad, angular rates in rad/s, torques and moments in N·m with knee flexion
positive, forces in N, time in s from the device's start.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import NamedTuple

from kneectl.recognition.portion import Portion

NAN = math.nan


class SensorFrame(NamedTuple):
    """One control period's sensors (NaN for a channel the device does not have).

    Attributes
    ----------
    t : float
        Time of the reading (s since the device started).
    pressures : tuple of 4 float
        The latest plantar-pressure sample f_r1..f_r4 (left heel, left MP, right heel, right
        MP; the insole's raw units; NaN for a sensor the layout lacks). Insoles run at their
        own rate (e.g. 100 Hz): between two samples the frame repeats the last one.
    pressure_seq : int
        Sequence number of that sample; it changes exactly when a new sample arrived.
    knee_angle_rad, knee_velocity_rad_s : float
        Knee flexion and its rate (joint encoder).
    knee_moment_nm : float
        External moment on the shank about the knee, as the flexion torque that cancels it (an
        ideal pylon load cell: what the measured-moment regulator uses).
    motor_torque_nm, motor_current_a : float
        The actuator's own measurement, where it has one.
    grf_vertical_n : float
        Vertical (axial) force on the prosthetic foot (pylon load cell; N, upwards positive).
    thigh_angle_rad : float
        Thigh angle from the downward vertical, knee forward positive (thigh IMU).
    gyro_thigh_rad_s, gyro_shank_sound_rad_s : float
        Sagittal angular rates of the prosthetic thigh and of the sound shank.
    pressure_t : float
        The pressure sample's own timestamp (s, the insole's clock; checked by the
        supervisor's timestamp rule).
    """

    t: float
    pressures: tuple[float, float, float, float]
    pressure_seq: int
    knee_angle_rad: float
    knee_velocity_rad_s: float
    knee_moment_nm: float = NAN
    motor_torque_nm: float = NAN
    motor_current_a: float = NAN
    grf_vertical_n: float = NAN
    thigh_angle_rad: float = NAN
    gyro_thigh_rad_s: float = NAN
    gyro_shank_sound_rad_s: float = NAN
    pressure_t: float = NAN


class GaitState(NamedTuple):
    """The controller's view of the gait at the last pressure sample (logged, streamed, and
    used by the simulated leg to move its virtual amputee's thigh).

    ``portion`` the PRM's portion of locomotion; ``phase`` the PRM's 40-bit phase word;
    ``tg_phase`` / ``cycle_fraction`` where the TG is in its gait cycle; ``stride_s`` the stride
    time it uses; ``walking`` a level-walking portion with a gait event seen; ``contact`` the
    prosthetic foot's contact; ``cadence_steps_per_min`` the TG's cadence (NaN before one);
    ``seq`` the pressure sample these belong to (-1: none yet); ``engaged`` False until the
    controller drives the knee (start-up calibration and hand-over).
    """

    portion: Portion = Portion.STA
    phase: int = 0
    tg_phase: int = 0
    cycle_fraction: float = 0.0
    stride_s: float = 1.0
    walking: bool = False
    contact: bool = False
    contact_other: bool = False
    cadence_steps_per_min: float = NAN
    seq: int = -1
    engaged: bool = False


class Command(NamedTuple):
    """What the controller asks of the knee for one control period.

    ``torque_nm`` the knee torque to apply (N·m, flexion positive; already the safe state's
    brake torque while ``safe_state``); ``setpoint_rad`` the knee set point the regulator
    tracked; ``tg_angle_rad`` the TG's angle before the rate limit; ``feedforward_nm`` the TG
    moment used; ``safe_state`` True while a fault holds the knee; ``gait`` the controller's
    gait state (see :class:`GaitState`).
    """

    t: float
    torque_nm: float
    setpoint_rad: float
    tg_angle_rad: float
    feedforward_nm: float
    safe_state: bool
    gait: GaitState
    brake: bool = False
    safe_mode: int = 0


class Device(ABC):
    """A knee and its sensors, read and written once per control period.

    Subclasses implement :meth:`read`, :meth:`write` and the properties; :meth:`start` /
    :meth:`stop` open and close the hardware (a simulation has nothing to open).
    """

    tag: str = "device"

    def __init__(self) -> None:
        self._started = False

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Open the device (connect, home, enable). Idempotent."""
        self._started = True

    def stop(self) -> None:
        """Leave the knee passive and close the device. Idempotent, safe after a failure."""
        self._started = False

    @property
    def is_started(self) -> bool:
        return self._started

    def __enter__(self) -> Device:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- what the controller needs to know once ---------------------------------------------
    @property
    @abstractmethod
    def pressure_rate_hz(self) -> float:
        """Rate of the plantar-pressure samples (Hz)."""

    @property
    @abstractmethod
    def available(self) -> tuple[bool, bool, bool, bool]:
        """Which of the four localized pressures exist."""

    @property
    def aux_channels(self) -> frozenset[str]:
        """The PRM's auxiliary channels the frames carry for the whole run
        (``gyro_shank_sound``: the sound shank's sagittal rate, rad/s, for the BTW_SWING event
        of STA -> BTW; ``thigh_angle``: the frame's ``thigh_angle_rad``, for the stairs-up
        events); none by default."""
        return frozenset()

    @property
    def frames_total(self) -> int | None:
        """Control periods the device can serve (a finite replay), None if unbounded."""
        return None

    @property
    def source(self) -> str:
        """Where the data come from (file, hardware port, stream name) for the logs."""
        return self.tag

    @property
    def true_knee_angle_rad(self) -> float:
        """A simulation's knee angle as it is (rad), whatever its sensors read; NaN for a
        real device (logged for analysis, never given to the controller)."""
        return NAN

    # -- per control period -----------------------------------------------------------------
    @abstractmethod
    def read(self) -> SensorFrame:
        """This period's sensors."""

    @abstractmethod
    def write(self, command: Command) -> None:
        """Apply this period's command."""


class DeviceWrapper(Device):
    """A device decorator: ``on_read`` transforms each frame read, ``on_write`` each command
    written (both default to the identity). Everything else is the wrapped device's.

    This is where fault injection and sensor models hook in, e.g. a NaN pressure at t = 12 s::

        def nan_at_12(f):
            if f.pressure_seq == 1200:
                return f._replace(pressures=(math.nan,) + f.pressures[1:])
            return f
        dev = DeviceWrapper(SimulatedLeg(...), on_read=nan_at_12)
    """

    def __init__(self, inner: Device, on_read: Callable[[SensorFrame], SensorFrame] | None = None,
                 on_write: Callable[[Command], Command] | None = None) -> None:
        super().__init__()
        self.inner = inner
        self.on_read = on_read
        self.on_write = on_write
        self.tag = inner.tag

    def start(self) -> None:
        self.inner.start()
        super().start()

    def stop(self) -> None:
        try:
            self.inner.stop()
        finally:
            super().stop()

    @property
    def pressure_rate_hz(self) -> float:
        return self.inner.pressure_rate_hz

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self.inner.available

    @property
    def aux_channels(self) -> frozenset[str]:
        return self.inner.aux_channels

    @property
    def frames_total(self) -> int | None:
        return self.inner.frames_total

    @property
    def source(self) -> str:
        return self.inner.source

    @property
    def true_knee_angle_rad(self) -> float:
        return self.inner.true_knee_angle_rad

    def read(self) -> SensorFrame:
        f = self.inner.read()
        return f if self.on_read is None else self.on_read(f)

    def write(self, command: Command) -> None:
        self.inner.write(command if self.on_write is None else self.on_write(command))


def nan_pressure_at(seq: int, sensor: int = 0) -> Callable[[SensorFrame], SensorFrame]:
    """``on_read`` for :class:`DeviceWrapper`: pressure ``sensor`` (0-3) of sample ``seq`` reads
    NaN (``kneectl run --inject-nan-at T``: a broken insole sample)."""

    def inject(f: SensorFrame) -> SensorFrame:
        if f.pressure_seq != seq:
            return f
        p = list(f.pressures)
        p[sensor] = NAN
        return f._replace(pressures=(p[0], p[1], p[2], p[3]))

    return inject


class InsoleSource(ABC):
    """Where a hardware device's plantar pressures come from (insoles are not part of the
    knee): :meth:`poll` gives the latest sample and its sequence number at time ``t``."""

    @property
    @abstractmethod
    def rate_hz(self) -> float:
        """Nominal sample rate (Hz)."""

    @property
    @abstractmethod
    def available(self) -> tuple[bool, bool, bool, bool]:
        """Which localized pressures the insoles have."""

    def start(self) -> None:  # noqa: B027 (optional: a recording has nothing to open)
        """Open the source."""

    def stop(self) -> None:  # noqa: B027
        """Close the source."""

    @abstractmethod
    def poll(self, t: float) -> tuple[tuple[float, float, float, float], int]:
        """(pressures, sequence number) current at ``t`` (s since the start); the sequence
        number grows by one per sample, so that none is skipped."""


class RecordedInsoles(InsoleSource):
    """A recording's pressures played on the clock: sample ``floor(t * rate)`` at ``t``
    (the last one after the end)."""

    def __init__(self, raw: object, available: tuple[bool, bool, bool, bool],
                 rate_hz: float) -> None:
        import numpy as np

        arr = np.asarray(raw, dtype=np.float64)
        self._rows = [(float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in arr]
        self._available = available
        self._rate = float(rate_hz)

    @property
    def rate_hz(self) -> float:
        return self._rate

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self._available

    def poll(self, t: float) -> tuple[tuple[float, float, float, float], int]:
        k = min(int(t * self._rate), len(self._rows) - 1)
        return self._rows[k], k
