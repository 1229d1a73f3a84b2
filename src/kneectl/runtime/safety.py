"""Safety supervisor: checks every control step and drives the knee to a defined safe state.

Faults (each with a code, logged once when it starts):

* ``sensor_nonfinite``  a pressure, knee-angle or velocity sample is NaN or infinite;
* ``angle_out_of_range``  knee flexion outside [min_angle_rad, max_angle_rad];
* ``tracking_error``  |desired - measured| knee angle above ``max_tracking_error_rad`` for longer
  than ``tracking_error_s``;
* ``torque_saturated``  the regulator's command at its limit for longer than ``saturation_s``;
* ``overrun``  a control step took longer than ``max_step_s`` (checked by the loop).

Safe state (latched until :meth:`SafetySupervisor.reset`): the knee is braked at the angle it
had when the fault was detected - a stiff, damped hold
``k (theta_hold - theta) - b dtheta/dt`` within the torque limit, the software image of the
stance lock / high-damping mode of powered and microprocessor knees. (A damping-only mode is
not safe under load: with body weight on the foot the knee buckles; the loop's tests show it.)
Faults are recorded as :class:`FaultRecord` in ``log`` (no global logger); the caller decides
where they go.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from kneectl._config import StrictModel, load_model, package_data_path


class SafetyConfig(StrictModel):
    """Thresholds of the supervisor (``data/safety.toml``)."""

    min_angle_rad: float = -0.15
    max_angle_rad: float = 2.1
    max_tracking_error_rad: float = 0.35
    tracking_error_s: float = 0.2
    saturation_s: float = 0.5
    max_step_s: float = 0.002
    brake_stiffness_nm_per_rad: float = 600.0
    brake_damping_nms_per_rad: float = 20.0


def load_safety_config(path: str | Path | None = None) -> SafetyConfig:
    """``kneectl/data/safety.toml`` (or another file), validated."""
    p = Path(path) if path is not None else package_data_path("safety.toml")
    return load_model(SafetyConfig, p)


@dataclass(frozen=True, slots=True)
class FaultRecord:
    t: float
    code: str
    detail: str


@dataclass
class SafetySupervisor:
    """Per-step checks; :meth:`check` returns the torque to apply (N·m, flexion positive)."""

    config: SafetyConfig
    period_s: float
    log: list[FaultRecord] = field(default_factory=list)
    safe: bool = False
    hold_rad: float = 0.0
    _err_time: float = 0.0
    _sat_time: float = 0.0
    _last_angle: float = 0.0

    def reset(self) -> None:
        self.safe = False
        self._err_time = 0.0
        self._sat_time = 0.0

    def trip(self, t: float, code: str, detail: str) -> None:
        if not self.safe:
            self.log.append(FaultRecord(t, code, detail))
            self.hold_rad = self._last_angle
        self.safe = True

    def check(self, t: float, desired_rad: float, angle_rad: float, velocity_rad_s: float,
              command_nm: float, limit_nm: float, inputs_finite: bool) -> float:
        c = self.config
        if math.isfinite(angle_rad) and not self.safe:
            # the last valid angle inside the range is where the brake holds
            self._last_angle = min(max(angle_rad, c.min_angle_rad), c.max_angle_rad)
        if not inputs_finite or not (math.isfinite(angle_rad) and math.isfinite(velocity_rad_s)
                                     and math.isfinite(desired_rad)):
            self.trip(t, "sensor_nonfinite", "a sensor sample is NaN or infinite")
        elif not c.min_angle_rad <= angle_rad <= c.max_angle_rad:
            self.trip(t, "angle_out_of_range", f"knee at {math.degrees(angle_rad):.1f} deg")
        else:
            self._err_time = (self._err_time + self.period_s
                              if abs(desired_rad - angle_rad) > c.max_tracking_error_rad else 0.0)
            if self._err_time > c.tracking_error_s:
                self.trip(t, "tracking_error",
                          f"error {math.degrees(abs(desired_rad - angle_rad)):.1f} deg for "
                          f"{self._err_time:.2f} s")
            self._sat_time = (self._sat_time + self.period_s
                              if abs(command_nm) >= limit_nm * (1 - 1e-9) else 0.0)
            if self._sat_time > c.saturation_s:
                self.trip(t, "torque_saturated", f"at the {limit_nm:g} N·m limit for "
                                                 f"{self._sat_time:.2f} s")
        if self.safe:
            v = velocity_rad_s if math.isfinite(velocity_rad_s) else 0.0
            th = angle_rad if math.isfinite(angle_rad) else self.hold_rad
            tau = (c.brake_stiffness_nm_per_rad * (self.hold_rad - th)
                   - c.brake_damping_nms_per_rad * v)
            return max(-limit_nm, min(limit_nm, tau))
        return command_nm
