"""The patent's Regulator (Equations 20-27) and per-phase impedance control.

All controllers are streaming objects with ``step(...)`` and ``reset()``; outputs are joint
torques (N·m) saturated to ``[output_min, output_max]`` with anti-windup.

PID as a recurrence (Eq. 22-23)::

    mu(k) = mu(k-1) + b0 e(k-2) + b1 e(k-1) + b2 e(k)
    b2 = kp + ki + kd,   b1 = -(kp + 2 kd),   b0 = kd

with per-sample gains (the OCR'd Eq. 22 prints b1 = -(k_0 + k_0); the velocity form of a PID
gives -(kp + 2 kd)). From continuous gains Kp (N·m/rad), Ki (N·m/(rad s)), Kd (N·m s/rad) at
period T: kp = Kp, ki = Ki T, kd = Kd / T (:func:`pid_coefficients`).

Anti-windup (conditional integration): the recurrence runs on the unsaturated output; while the
output is at a limit and the error pushes further into it, that sample's integral increment
``(b0 + b1 + b2) e(k)`` (= ki e(k)) is taken back, so the integral stops growing but the
proportional and derivative actions are kept. (Storing the *clipped* output as mu(k-1) - the
textbook velocity-form fix - discards the proportional action after a saturation and leaves a
lag that only the integral can remove; kneectl's closed-loop runs showed it.)

Adaptive PID (Eq. 24): the same recurrence with b0, b1, b2 looked up from the state of the whole
system chi(k) (portion, phase) in a gain table.

PID with measured moment (Eq. 25-27): torque set point = measured joint moment + K x PID of the
position error.

Impedance control (not in the patent; the usual controller of open-source powered legs):
``tau = k (theta_eq - theta) - b dtheta/dt`` with stiffness, damping and equilibrium angle per
portion/phase.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import NamedTuple

from pydantic import Field, field_validator, model_validator

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.recognition.portion import Portion


class PIDGains(StrictModel):
    """Continuous-time PID gains on an angle error (rad) giving a torque (N·m)."""

    kp_nm_per_rad: float = Field(ge=0)
    ki_nm_per_rad_s: float = Field(default=0.0, ge=0)
    kd_nms_per_rad: float = Field(default=0.0, ge=0)


class PIDCoefficients(NamedTuple):
    """b0, b1, b2 of Eq. 23 (N·m per rad of error)."""

    b0: float
    b1: float
    b2: float


def pid_coefficients(gains: PIDGains, period_s: float) -> PIDCoefficients:
    """Eq. 22's b0, b1, b2 from continuous gains at sampling period ``period_s``."""
    kp = gains.kp_nm_per_rad
    ki = gains.ki_nm_per_rad_s * period_s
    kd = gains.kd_nms_per_rad / period_s
    return PIDCoefficients(kd, -(kp + 2.0 * kd), kp + ki + kd)


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class PIDRegulator:
    """Eq. 23 PID with output saturation and anti-windup.

    Parameters
    ----------
    coefficients : PIDCoefficients
    output_min_nm, output_max_nm : float
        Saturation of the torque output.
    """

    __slots__ = ("b0", "b1", "b2", "lo", "hi", "mu", "e1", "e2")

    def __init__(self, coefficients: PIDCoefficients, output_min_nm: float = -float("inf"),
                 output_max_nm: float = float("inf")) -> None:
        self.b0, self.b1, self.b2 = coefficients
        self.lo, self.hi = output_min_nm, output_max_nm
        self.reset()

    def _unwind(self, mu: float, out: float, total: float, e: float) -> float:
        if (out >= self.hi and total > self.hi and e > 0) or (
                out <= self.lo and total < self.lo and e < 0):
            return mu - (self.b0 + self.b1 + self.b2) * e
        return mu

    def reset(self) -> None:
        self.mu = 0.0
        self.e1 = 0.0
        self.e2 = 0.0

    def step(self, setpoint: float, measured: float, feedforward: float = 0.0) -> float:
        """Torque (N·m) for this sample; ``feedforward`` (e.g. the TG's moment) is added."""
        e = setpoint - measured
        e1 = self.e1
        mu = self.mu + self.b0 * self.e2 + self.b1 * e1 + self.b2 * e
        total = mu + feedforward
        # _clip and _unwind written out (the per-period call: two frames less)
        lo = self.lo
        hi = self.hi
        if total < lo:
            out = lo
            if e < 0:
                mu = mu - (self.b0 + self.b1 + self.b2) * e
        elif total > hi:
            out = hi
            if e > 0:
                mu = mu - (self.b0 + self.b1 + self.b2) * e
        else:
            out = total
        self.mu = mu
        self.e2 = e1
        self.e1 = e
        return out


class AdaptivePIDRegulator:
    """Eq. 24: PID whose coefficients depend on the state of the whole system chi(k).

    Parameters
    ----------
    table : mapping of chi -> PIDCoefficients
        Gains per state (e.g. ``("CTW", "BTW_5")`` or ``"CTW"``).
    default : PIDCoefficients
        Used for states not in the table.
    """

    __slots__ = ("table", "default", "_pid")

    def __init__(self, table: Mapping[Hashable, PIDCoefficients], default: PIDCoefficients,
                 output_min_nm: float = -float("inf"),
                 output_max_nm: float = float("inf")) -> None:
        self.table = dict(table)
        self.default = default
        self._pid = PIDRegulator(default, output_min_nm, output_max_nm)

    def reset(self) -> None:
        self._pid.reset()

    def step(self, setpoint: float, measured: float, chi: Hashable,
             feedforward: float = 0.0) -> float:
        c = self.table.get(chi, self.default)
        p = self._pid
        p.b0, p.b1, p.b2 = c
        return p.step(setpoint, measured, feedforward)


class MeasuredMomentPID:
    """Eq. 25-27: f_mu(k) = f_m(k) + fbar(k), fbar(k) = fbar(k-1) + K (b0 e(k-2) + b1 e(k-1)
    + b2 e(k)).

    ``K`` (the device gain between position and force set point) multiplies the PID increment.
    """

    __slots__ = ("k", "b0", "b1", "b2", "lo", "hi", "fbar", "e1", "e2")

    def __init__(self, coefficients: PIDCoefficients, device_gain: float = 1.0,
                 output_min_nm: float = -float("inf"),
                 output_max_nm: float = float("inf")) -> None:
        self.k = device_gain
        self.b0, self.b1, self.b2 = coefficients
        self.lo, self.hi = output_min_nm, output_max_nm
        self.reset()

    def reset(self) -> None:
        self.fbar = 0.0
        self.e1 = 0.0
        self.e2 = 0.0

    def step(self, setpoint: float, measured: float, measured_moment_nm: float) -> float:
        e = setpoint - measured
        fbar = self.fbar + self.k * (self.b0 * self.e2 + self.b1 * self.e1 + self.b2 * e)
        total = measured_moment_nm + fbar
        out = _clip(total, self.lo, self.hi)
        if (out >= self.hi and total > self.hi and e > 0) or (
                out <= self.lo and total < self.lo and e < 0):
            fbar -= self.k * (self.b0 + self.b1 + self.b2) * e  # conditional integration
        self.fbar = fbar
        self.e2, self.e1 = self.e1, e
        return out


class ImpedanceParams(StrictModel):
    stiffness_nm_per_rad: float = Field(ge=0)
    damping_nms_per_rad: float = Field(ge=0)
    equilibrium_rad: float


class ImpedanceController:
    """Per-phase impedance: tau = k (theta_eq - theta) - b dtheta (N·m), saturated.

    Parameters
    ----------
    table : mapping of chi -> ImpedanceParams
    default : ImpedanceParams
    """

    __slots__ = ("table", "default", "lo", "hi")

    def __init__(self, table: Mapping[Hashable, ImpedanceParams], default: ImpedanceParams,
                 output_min_nm: float = -float("inf"),
                 output_max_nm: float = float("inf")) -> None:
        self.table = dict(table)
        self.default = default
        self.lo, self.hi = output_min_nm, output_max_nm

    def reset(self) -> None:
        """Stateless; present for the common interface."""

    def step(self, angle_rad: float, velocity_rad_s: float, chi: Hashable,
             feedforward: float = 0.0, equilibrium_rad: float | None = None) -> float:
        """Torque (N·m) for the current phase ``chi``; ``feedforward`` (the TG's moment) is
        added before saturation; ``equilibrium_rad``, when given, replaces the entry's
        equilibrium (e.g. the TG's angle: impedance about the trajectory)."""
        p = self.table.get(chi, self.default)
        eq = p.equilibrium_rad if equilibrium_rad is None else equilibrium_rad
        tau = (p.stiffness_nm_per_rad * (eq - angle_rad)
               - p.damping_nms_per_rad * velocity_rad_s + feedforward)
        return _clip(tau, self.lo, self.hi)


def _portion_name(v: str) -> str:
    if v not in Portion.__members__:
        raise ValueError(f"unknown portion {v!r} (one of {', '.join(Portion.__members__)})")
    return v


def _whole_portion(v: str) -> str:
    # the controller's regulator is given the portion only (chi = portion): an entry for one
    # phase of it would load and never be applied
    if v != "*":
        raise ValueError(f"phase {v!r}: per-phase entries are not applied (the regulator is "
                         "keyed by the portion only); use phase = '*' or leave it out")
    return v


class GainEntry(StrictModel):
    portion: str
    phase: str = "*"
    kp_nm_per_rad: float = Field(ge=0)
    ki_nm_per_rad_s: float = Field(default=0.0, ge=0)
    kd_nms_per_rad: float = Field(default=0.0, ge=0)

    _portion = field_validator("portion")(_portion_name)
    _phase = field_validator("phase")(_whole_portion)


class ImpedanceEntry(StrictModel):
    portion: str
    phase: str = "*"
    stiffness_nm_per_rad: float = Field(ge=0)
    damping_nms_per_rad: float = Field(ge=0)
    equilibrium_rad: float

    _portion = field_validator("portion")(_portion_name)
    _phase = field_validator("phase")(_whole_portion)


class RegulatorConfig(StrictModel):
    """``kneectl/data/regulator.toml``: saturation, default PID, tables per portion/phase."""

    output_limit_nm: float = Field(gt=0)
    sampling_period_s: float = Field(gt=0)
    setpoint_rate_rad_s: float = Field(default=10.0, gt=0)
    pid: PIDGains
    device_gain: float = 1.0
    adaptive: list[GainEntry] = Field(default_factory=list)
    impedance_default: ImpedanceParams
    impedance: list[ImpedanceEntry] = Field(default_factory=list)

    @model_validator(mode="after")
    def _one_entry_per_portion(self) -> RegulatorConfig:
        for name, entries in (("adaptive", self.adaptive), ("impedance", self.impedance)):
            seen: set[str] = set()
            for e in entries:
                if e.portion in seen:  # the later one would silently replace the earlier
                    raise ValueError(f"{name}: portion {e.portion} has two entries")
                seen.add(e.portion)
        return self


def load_regulator_config(path: str | Path | None = None) -> RegulatorConfig:
    p = Path(path) if path is not None else package_data_path("regulator.toml")
    return load_model(RegulatorConfig, p)


def adaptive_table(cfg: RegulatorConfig,
                   period_s: float | None = None) -> dict[Hashable, PIDCoefficients]:
    """chi -> coefficients at ``period_s`` (default: the config's sampling period); chi is
    ``(portion, phase)`` or ``portion`` for phase ``*``."""
    out: dict[Hashable, PIDCoefficients] = {}
    for e in cfg.adaptive:
        key: Hashable = e.portion if e.phase == "*" else (e.portion, e.phase)
        out[key] = pid_coefficients(PIDGains(kp_nm_per_rad=e.kp_nm_per_rad,
                                             ki_nm_per_rad_s=e.ki_nm_per_rad_s,
                                             kd_nms_per_rad=e.kd_nms_per_rad),
                                    cfg.sampling_period_s if period_s is None else period_s)
    return out


def impedance_table(cfg: RegulatorConfig) -> dict[Hashable, ImpedanceParams]:
    out: dict[Hashable, ImpedanceParams] = {}
    for e in cfg.impedance:
        key: Hashable = e.portion if e.phase == "*" else (e.portion, e.phase)
        out[key] = ImpedanceParams(stiffness_nm_per_rad=e.stiffness_nm_per_rad,
                                   damping_nms_per_rad=e.damping_nms_per_rad,
                                   equilibrium_rad=e.equilibrium_rad)
    return out
