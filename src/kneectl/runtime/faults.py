"""Fault injection: ``kneectl run --inject KIND@T[+DURATION][:CHANNEL]``.

Each kind corrupts one thing between the device and the controller - a sensor frame, the
encoder's reading, the actuator, the foot's load, the step's timing - from ``T`` (s from the
start of the run) for ``DURATION`` s (the kind's default when omitted), and names the hazard
the supervisor must raise for it (:data:`FAULT_KINDS`). The injector is device independent: the
loop passes every frame, reading and actuation through it (:class:`FaultInjector`), so the same
injections work on the simulated leg, a replay, or a real device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from kneectl.errors import InputError

PRESSURE_CHANNELS = ("fr1", "fr2", "fr3", "fr4")


@dataclass(frozen=True)
class FaultKind:
    """An injectable fault: what it does, its default duration (s), the hazard it must raise,
    and which channels it may name (empty: none)."""

    name: str
    description: str
    duration_s: float
    hazard: str
    channels: tuple[str, ...] = ()
    default_channel: str = ""


FAULT_KINDS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("nan", "a pressure channel reads NaN", 0.05, "sensor_nonfinite",
              PRESSURE_CHANNELS, "fr3"),
    FaultKind("inf", "a pressure channel reads +inf", 0.05, "sensor_nonfinite",
              PRESSURE_CHANNELS, "fr3"),
    FaultKind("out_of_range", "a pressure channel reads 10 body weights (a short)", 0.05,
              "sensor_out_of_range", PRESSURE_CHANNELS, "fr3"),
    FaultKind("spike", "one pressure sample jumps by 2 body weights", 0.01, "sensor_spike",
              PRESSURE_CHANNELS, "fr3"),
    FaultKind("stuck", "a pressure channel freezes at its value (held above 0.3 body weights)",
              1.0, "sensor_stuck", PRESSURE_CHANNELS, "fr4"),
    FaultKind("dropout", "sensor frames stop arriving (the last one stays)", 0.2, "frame_stale"),
    FaultKind("time_back", "the sensor clock steps back by 1 s", 0.01, "timestamp_invalid"),
    FaultKind("time_jump", "the sensor clock jumps ahead by 1 s", 0.01, "timestamp_invalid"),
    FaultKind("overrun", "control steps take 5 ms of compute", 0.05, "loop_overrun"),
    FaultKind("encoder_nan", "the knee encoder reads NaN", 0.05, "sensor_nonfinite",
              ("knee_angle",), "knee_angle"),
    FaultKind("encoder_jump", "the knee encoder reading jumps by 0.5 rad", 0.2, "encoder_jump",
              ("knee_angle",), "knee_angle"),
    FaultKind("encoder_frozen", "the knee encoder stops updating", 0.3, "encoder_frozen",
              ("knee_angle",), "knee_angle"),
    FaultKind("velocity_spike", "the knee velocity sensor reads 40 rad/s", 0.01,
              "velocity_limit", ("knee_velocity",), "knee_velocity"),
    FaultKind("motor_dead", "the motor delivers no torque", 1.0, "actuator_disagreement",
              ("motor",), "motor"),
    FaultKind("motor_reversed", "the motor delivers the opposite torque", 1.0,
              "actuator_disagreement", ("motor",), "motor"),
    FaultKind("motor_weak", "the motor delivers 20 % of the command", 1.0,
              "actuator_disagreement", ("motor",), "motor"),
    FaultKind("command_nan", "the regulator outputs NaN (a NaN load cell in the "
              "measured-moment REG)", 0.05, "command_invalid", ("command",), "command"),
    FaultKind("overload", "the prosthetic foot's force and pressures x3", 1.0,
              "sensor_out_of_range"),
)}


@dataclass(frozen=True)
class Injection:
    """One ``--inject``: kind, start (s), duration (s), channel."""

    kind: str
    t_s: float
    duration_s: float
    channel: str

    @property
    def end_s(self) -> float:
        return self.t_s + self.duration_s


def parse_injection(text: str) -> Injection:
    """``KIND@T[+DURATION][:CHANNEL]`` -> :class:`Injection`; a one-line error otherwise."""
    head, _, channel = text.partition(":")
    kind, at, when = head.partition("@")
    if not at:
        raise InputError(f"--inject '{text}': expected KIND@T[+DURATION][:CHANNEL]")
    if kind not in FAULT_KINDS:
        raise InputError(f"--inject '{text}': unknown kind '{kind}' (kneectl run "
                         "--list-faults lists them)")
    fk = FAULT_KINDS[kind]
    t_txt, plus, d_txt = when.partition("+")
    try:
        t = float(t_txt)
        d = float(d_txt) if plus else fk.duration_s
    except ValueError:
        raise InputError(f"--inject '{text}': time and duration must be numbers (s)") from None
    if not (math.isfinite(t) and t >= 0 and math.isfinite(d) and d > 0):
        raise InputError(f"--inject '{text}': need a finite time >= 0 and duration > 0 s")
    ch = channel or fk.default_channel
    if fk.channels and ch not in fk.channels:
        raise InputError(f"--inject '{text}': channel '{ch}' is not one of "
                         f"{', '.join(fk.channels)}")
    if not fk.channels and channel:
        raise InputError(f"--inject '{text}': kind '{kind}' takes no channel")
    return Injection(kind, t, d, ch)


def check_injections(injections: list[Injection], duration_s: float) -> None:
    """Refuse an injection that starts outside the run (one line)."""
    for inj in injections:
        if not 0.0 <= inj.t_s < duration_s:
            raise InputError(f"--inject {inj.kind}@{inj.t_s:g}: the run lasts "
                             f"{duration_s:.3f} s; the time is outside it")


def list_faults() -> list[str]:
    """One line per kind: name, hazard, default duration, channels, what it does."""
    out = []
    for k in FAULT_KINDS.values():
        ch = f" channels {'|'.join(k.channels)}" if k.channels else ""
        out.append(f"{k.name}\t-> {k.hazard}\t{k.duration_s:g} s{ch}\t{k.description}")
    return out


class FaultInjector:
    """Applies injections to frames, readings, the actuator, the load and the step timing.

    ``weight`` and ``zero``: the calibration (sensor units), so that pressure faults have a
    size in body weights whatever the sensors' unit.
    """

    def __init__(self, injections: list[Injection], weight: float = 1.0,
                 zero: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> None:
        self.injections = list(injections)
        self.weight = weight
        self.zero = zero
        self._held: dict[int, float] = {}
        self._frame: tuple[float, tuple[float, float, float, float]] | None = None
        self._theta_frozen: float | None = None
        self._any = bool(injections)
        self._memo_t = math.nan
        self._memo: list[Injection] = []

    def _active(self, t: float) -> list[Injection]:
        # every hook of one control step asks at the same time: filter once per time
        if t != self._memo_t:
            self._memo_t = t
            self._memo = [i for i in self.injections if i.t_s <= t < i.end_s]
        return self._memo

    def frame(self, t: float, frame_t: float, raw: tuple[float, float, float, float]
              ) -> tuple[bool, float, tuple[float, float, float, float]]:
        """A frame about to reach the controller -> (arrives, timestamp, pressures)."""
        if not self._any:
            return True, frame_t, raw
        x = list(raw)
        arrives = True
        for inj in self._active(t):
            k = inj.kind
            j = PRESSURE_CHANNELS.index(inj.channel) if inj.channel in PRESSURE_CHANNELS else -1
            if k == "nan":
                x[j] = math.nan
            elif k == "inf":
                x[j] = math.inf
            elif k == "out_of_range":
                x[j] = self.zero[j] + 10.0 * self.weight
            elif k == "spike":
                x[j] = x[j] + 2.0 * self.weight
            elif k == "stuck":
                if j not in self._held:
                    self._held[j] = max(x[j], self.zero[j] + 0.3 * self.weight)
                x[j] = self._held[j]
            elif k == "dropout":
                arrives = False
            elif k == "time_back":
                frame_t -= 1.0
            elif k == "time_jump":
                frame_t += 1.0
            elif k == "overload":
                x = [self.zero[i] + 3.0 * (x[i] - self.zero[i]) for i in range(4)]
        for j in list(self._held):
            if not any(i.kind == "stuck" and PRESSURE_CHANNELS.index(i.channel) == j
                       for i in self._active(t)):
                del self._held[j]
        return arrives, frame_t, (x[0], x[1], x[2], x[3])

    def reading(self, t: float, angle: float, velocity: float) -> tuple[float, float]:
        """The encoder and velocity readings about to reach the controller."""
        if not self._any:
            return angle, velocity
        frozen = False
        for inj in self._active(t):
            k = inj.kind
            if k == "encoder_nan":
                angle = math.nan
            elif k == "encoder_jump":
                angle += 0.5
            elif k == "encoder_frozen":
                frozen = True
                if self._theta_frozen is None:
                    self._theta_frozen = angle
                angle = self._theta_frozen
            elif k == "velocity_spike":
                velocity = 40.0
        if not frozen:
            self._theta_frozen = None
        return angle, velocity

    def actuator(self, t: float) -> float:
        """The actuator's health now: delivered / commanded torque."""
        g = 1.0
        for inj in self._active(t) if self._any else ():
            if inj.kind == "motor_dead":
                g = 0.0
            elif inj.kind == "motor_reversed":
                g = -1.0
            elif inj.kind == "motor_weak":
                g = 0.2
        return g

    def command(self, t: float, command_nm: float) -> float:
        if self._any and any(i.kind == "command_nan" for i in self._active(t)):
            return math.nan
        return command_nm

    def load_factor(self, t: float) -> float:
        """The foot's applied force multiplier (overload)."""
        if self._any and any(i.kind == "overload" for i in self._active(t)):
            return 3.0
        return 1.0

    def extra_compute_s(self, t: float) -> float:
        """Compute time added to a step (overrun)."""
        if self._any and any(i.kind == "overrun" for i in self._active(t)):
            return 0.005
        return 0.0
