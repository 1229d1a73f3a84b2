"""Safety supervisor: detects hazards, drives the knee to a safe state that holds, recovers.

Every hazard of ``data/safety.toml`` has a cause, a detection rule (thresholds in the same
file), a safe behaviour, a recovery rule and a test; ``docs/safety.md`` is generated from the
file (:mod:`kneectl.runtime.safety_doc`), so the table and the supervisor cannot disagree.

The supervisor is called twice per cycle of the controller, both O(1) with fixed-size state:

* :meth:`SafetySupervisor.frame` when a sensor frame arrives (the PRM's rate, e.g. 100 Hz):
  the raw plantar pressures and the frame's timestamp are checked (non-finite, out of range,
  spike, stuck, timestamp backwards or jumping) and the prosthetic foot's load is updated;
* :meth:`SafetySupervisor.check` once per control period (e.g. 1 kHz) with the set point, the
  knee's encoder and velocity readings, the regulator's command, the actuator's measured
  torque and the previous step's compute time; it returns the torque that leaves the
  supervisor - always finite and within the limit.

Detection latency is at most one control period after the condition a hazard's rule states
(its threshold and, for the timed rules, its duration) becomes true.

**Safe behaviours** (``action``), chosen per phase because what is safe under body weight
differs from what is safe in the air:

* ``lock``: with the prosthetic foot loaded (stance), the knee is **held** where it is by a
  stiff, damped hold, ``k (target - theta) - b dtheta``, whose target may follow the knee
  towards extension but never into flexion (a stance lock that lets the knee straighten); in
  the air (swing) the target first moves to ``extension_target_rad`` at ``extend_rate_rad_s``
  and then holds there (**extend, then lock**), so that the foot lands on a straight knee, the
  posture in which the ground reaction passes in front of the knee and the extension stop, not
  the motor, carries the body. With the pressures invalid, the last valid load is used for
  ``load_memory_s``; after that the knee extends, which is safe in both phases. With the encoder
  invalid (non-finite, jumping or frozen) the knee angle is dead-reckoned from the velocity
  sensor from its last valid value.
* ``torque_off``: the motor cannot be trusted (dead, reversed, weak): any feedback through it
  may push the knee the wrong way, so its active torque ramps to zero within
  ``torque_off_ramp_s`` and the device's passive damping is requested (``brake``). A knee with
  no passive brake is then free under load: that residual risk is stated in docs/safety.md.
* ``reject``: the offending event (a heel strike the load contradicts, a set point flexing a
  loaded knee) is dropped upstream; control continues and the record is kept.

**Recovery**: a hazard ends after its rule has been false for ``recovery_s`` (a time of healthy
signals; ``latched`` ones only end with :meth:`SafetySupervisor.reset`). Normal control resumes
when no lock/torque-off hazard is active *and* the TG's set point is within
``resume_band_rad`` of the knee (a bumpless transfer in a phase where the two agree, e.g.
stance near extension); :attr:`SafetySupervisor.resumed` tells the caller to re-initialise the
regulator there.

Records (:class:`FaultRecord`: time, code, detail, channel, start/end) go to ``log``; the caller
decides where they go (no global logger).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Literal

from pydantic import model_validator

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.sensing.side import Side
from kneectl.sensing.thigh import ThighGyroConfig

Action = Literal["lock", "torque_off", "reject", "stop"]


class SafeMode(IntEnum):
    """The supervisor's mode: its code is ``Command.safe_mode`` and the log's ``safe_mode``
    (0 outside the safe state), its :attr:`label` the log's ``safe_state`` text."""

    OK = 0
    LOCK = 1
    TORQUE_OFF = 2
    RECOVERING = 3

    @property
    def label(self) -> str:
        """``"ok"``, ``"lock"``, ``"torque_off"`` or ``"recovering"``."""
        return self.name.lower()


SAFE_MODE_LABELS: tuple[str, ...] = tuple(m.label for m in SafeMode)
"""The labels by code (the log's and the dashboard's text for a ``safe_mode`` code)."""


class SafetyLimits(StrictModel):
    """Joint range, load thresholds and the stance envelope (section ``[limits]``)."""

    min_angle_rad: float = -0.15
    max_angle_rad: float = 2.1
    loaded_fraction: float = 0.25
    unloaded_fraction: float = 0.10
    stance_max_flexion_rad: float = 0.26
    envelope_full_load: float = 0.3
    envelope_free_load: float = 0.05
    envelope_preswing_load: float = 0.1
    preswing_max_flexion_rad: float = 0.61
    flexion_reflex_margin_rad: float = 0.15

    @model_validator(mode="after")
    def _ordered(self) -> SafetyLimits:
        if not self.min_angle_rad < self.max_angle_rad:
            raise ValueError("min_angle_rad must be below max_angle_rad")
        if not 0 <= self.unloaded_fraction < self.loaded_fraction:
            raise ValueError("need 0 <= unloaded_fraction < loaded_fraction")
        if not 0 <= self.envelope_free_load < self.envelope_preswing_load \
                < self.envelope_full_load:
            raise ValueError("need 0 <= envelope_free_load < envelope_preswing_load < "
                             "envelope_full_load")
        if not self.stance_max_flexion_rad <= self.preswing_max_flexion_rad \
                <= self.max_angle_rad:
            raise ValueError("need stance_max_flexion_rad <= preswing_max_flexion_rad <= "
                             "max_angle_rad")
        return self


class SafeStateConfig(StrictModel):
    """The safe state's hold and its transitions (section ``[safe_state]``)."""

    hold_stiffness_nm_per_rad: float = 600.0
    hold_damping_nms_per_rad: float = 20.0
    extension_target_rad: float = 0.05
    extend_rate_rad_s: float = 4.0
    torque_off_ramp_s: float = 0.02
    torque_off_brake_below_rad: float = 0.15
    resume_band_rad: float = 0.1
    load_memory_s: float = 0.3


class SafetyThresholds(StrictModel):
    """Detection thresholds (section ``[thresholds]``; units in ``data/safety.toml``)."""

    pressure_min: float = -0.5
    pressure_max: float = 3.0
    overload_body_weights: float = 2.5
    load_fault_recovery_s: float = 0.2
    insole_excess: float = 1.0
    insole_excess_s: float = 0.2
    spike_per_frame: float = 1.5
    stuck_s: float = 0.5
    stuck_min_load: float = 0.05
    stuck_partner_change: float = 0.1
    stuck_confirm_s: float = 0.1
    stuck_confirm_min_load: float = 0.2
    stuck_confirm_partner_change: float = 0.5
    stuck_confirm_cell_change: float = 0.5
    stuck_cell_unloaded: float = 0.05
    max_frame_age_s: float = 0.05
    timestamp_jump_s: float = 0.25
    max_step_s: float = 0.002
    overrun_budget: int = 5
    overrun_window_s: float = 1.0
    tracking_error_rad: float = 0.52
    tracking_error_s: float = 0.03
    tracking_closing_rate_rad_s: float = 1.0
    saturation_s: float = 0.3
    disagreement_nm: float = 15.0
    disagreement_fraction: float = 0.3
    disagreement_s: float = 0.004
    disagreement_low_nm: float = 5.0
    disagreement_low_fraction: float = 0.6
    disagreement_low_s: float = 0.01
    encoder_step_rate_rad_s: float = 50.0
    encoder_reacquire_rad: float = 0.05
    encoder_loss_max_s: float = 0.25
    encoder_frozen_s: float = 0.01
    encoder_frozen_velocity_rad_s: float = 1.0
    encoder_frozen_drift_rad: float = 0.02
    encoder_frozen_window_s: float = 0.5
    velocity_limit_rad_s: float = 25.0
    buckle_excess_rad: float = 0.26
    buckle_rate_rad_s: float = 0.5
    collapse_excess_rad: float = 0.15
    collapse_rate_rad_s: float = 4.0
    buckle_s: float = 0.01
    continuous_torque_nm: float = 40.0
    thermal_budget_nm2_s: float = 48000.0
    thermal_recover_fraction: float = 0.3
    startup_min_s: float = 0.5

    @model_validator(mode="after")
    def _tiers(self) -> SafetyThresholds:
        # a confirming witness may only shorten a rule, never make it laxer
        if not 0 < self.stuck_confirm_s <= self.stuck_s:
            raise ValueError("need 0 < stuck_confirm_s <= stuck_s")
        if not self.stuck_confirm_min_load >= self.stuck_min_load:
            raise ValueError("need stuck_confirm_min_load >= stuck_min_load")
        if not (self.stuck_confirm_partner_change > 0 and self.stuck_confirm_cell_change > 0
                and self.stuck_cell_unloaded >= 0):
            raise ValueError("stuck_confirm_*_change must be > 0, stuck_cell_unloaded >= 0")
        if not 0 < self.disagreement_low_nm <= self.disagreement_nm:
            raise ValueError("need 0 < disagreement_low_nm <= disagreement_nm")
        if not self.disagreement_fraction <= self.disagreement_low_fraction <= 1.0:
            raise ValueError("need disagreement_fraction <= disagreement_low_fraction <= 1")
        if not self.disagreement_low_s > 0:
            raise ValueError("disagreement_low_s must be > 0")
        if not (self.encoder_frozen_drift_rad > 0 and self.encoder_frozen_window_s > 0):
            raise ValueError("encoder_frozen_drift_rad and encoder_frozen_window_s must be > 0")
        return self


class HazardSpec(StrictModel):
    """One hazard (a ``[hazards.CODE]`` table)."""

    cause: str
    detection: str
    channel_kind: Literal["sensor", "link", "compute", "control", "actuator", "recognition"]
    action: Action
    recovery_s: float = 0.5
    latched: bool = False


HAZARDS = ("sensor_nonfinite", "sensor_out_of_range", "sensor_spike", "sensor_stuck",
           "frame_stale", "timestamp_invalid", "loop_overrun", "tracking_error",
           "torque_saturated", "actuator_disagreement", "encoder_jump", "encoder_frozen",
           "velocity_limit", "flexion_under_load", "implausible_event", "motor_thermal",
           "command_invalid")
"""Every hazard code the supervisor raises, in the order of ``data/safety.toml``."""

(NONFINITE, RANGE, SPIKE, STUCK, STALE, TIMESTAMP, OVERRUN, TRACKING, SATURATED, DISAGREE,
 ENC_JUMP, ENC_FROZEN, VELOCITY, BUCKLE, IMPLAUSIBLE, THERMAL, COMMAND) = range(len(HAZARDS))


class SafetyConfig(StrictModel):
    """The whole ``data/safety.toml``."""

    limits: SafetyLimits = SafetyLimits()
    safe_state: SafeStateConfig = SafeStateConfig()
    thresholds: SafetyThresholds = SafetyThresholds()
    thigh_gyro: ThighGyroConfig = ThighGyroConfig()
    hazards: dict[str, HazardSpec]

    @model_validator(mode="after")
    def _all_hazards(self) -> SafetyConfig:
        missing = [h for h in HAZARDS if h not in self.hazards]
        unknown = [h for h in self.hazards if h not in HAZARDS]
        if missing or unknown:
            raise ValueError(f"hazards must be exactly the supervisor's: missing {missing}, "
                             f"unknown {unknown}")
        for code, spec in self.hazards.items():
            try:
                spec.detection.format(**self.limits.model_dump(), **self.thresholds.model_dump())
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(f"hazards.{code}.detection: unknown placeholder {exc}") from None
        return self

    def detection_text(self, code: str) -> str:
        """The hazard's detection rule with its thresholds filled in."""
        return self.hazards[code].detection.format(**self.limits.model_dump(),
                                                   **self.thresholds.model_dump())


def load_safety_config(path: str | Path | None = None) -> SafetyConfig:
    """``kneectl/data/safety.toml`` (or another file), validated."""
    p = Path(path) if path is not None else package_data_path("safety.toml")
    return load_model(SafetyConfig, p)


@dataclass(frozen=True, slots=True)
class FaultRecord:
    """One hazard's start or end: time (s), code, detail, channel, ``"start"`` / ``"end"``."""

    t: float
    code: str
    detail: str
    channel: str = ""
    event: str = "start"

    def as_dict(self) -> dict[str, object]:
        return {"t": round(self.t, 6), "code": self.code, "detail": self.detail,
                "channel": self.channel, "event": self.event}


def stance_envelope_rad(load: float, limits: SafetyLimits, max_angle_rad: float) -> float:
    """The largest set point (rad) the stance envelope allows at this prosthetic-foot load
    (standing totals): ``stance_max_flexion_rad`` at or above ``envelope_full_load``,
    ``preswing_max_flexion_rad`` at ``envelope_preswing_load``, no cap (``max_angle_rad``) at
    or below ``envelope_free_load``, linear in between.

    The middle knot keeps a swing from starting on a foot that still carries a tenth of the
    body (a human knee is at 35-40 deg at toe-off, with the foot all but unloaded): the cap
    had risen linearly from the stance's to none, 99 deg at 0.1 (issue 21 item 4)."""
    full, mid, free = (limits.envelope_full_load, limits.envelope_preswing_load,
                       limits.envelope_free_load)
    if load >= full:
        return limits.stance_max_flexion_rad
    if load <= free:
        return max_angle_rad
    lo = limits.preswing_max_flexion_rad
    if load >= mid:
        u = (full - load) / (full - mid)
        return limits.stance_max_flexion_rad + u * (lo - limits.stance_max_flexion_rad)
    u = (mid - load) / (mid - free)
    return lo + u * (max_angle_rad - lo)


class SafetySupervisor:
    """Hazard detection, the safe state and recovery (see the module docstring).

    Parameters
    ----------
    config : SafetyConfig
    period_s : float
        Control period (s).
    limit_nm : float
        The actuator's torque limit (N·m); every returned torque is within +-limit_nm.
    zero, weight : tuple of 4 float, float
        The calibration values (sensor units): pressures are checked as standing totals,
        ``(raw - zero) / weight``.
    available : tuple of 4 bool
        Which pressure sensors exist.
    prosthetic_side : {"left", "right"}
        Whose heel + MP load is the prosthetic foot's.
    channels : tuple of 4 str
        Names of the four pressure channels in the records.
    frame_period_s : float
        The sensor frames' nominal period (s): a frame is stale after the larger of
        ``max_frame_age_s`` and three of them.

    Attributes
    ----------
    log : list of FaultRecord
        Every hazard's start and end.
    safe : bool
        The safe state is active (a lock/torque-off hazard, or waiting for the resume band).
    mode : SafeMode
        OK, LOCK, TORQUE_OFF or RECOVERING.
    brake : bool
        The device's passive damping is requested (torque-off).
    resumed : bool
        Normal control resumed at this step (re-initialise the regulator).
    loaded : bool
        The prosthetic foot bears weight (with hysteresis; unknown counts as loaded).
    load : float
        The prosthetic foot's last valid load (standing totals).
    """

    def __init__(self, config: SafetyConfig, period_s: float, limit_nm: float = 80.0,
                 zero: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
                 weight: float = 1.0,
                 available: tuple[bool, bool, bool, bool] = (True, True, True, True),
                 prosthetic_side: str = "right",
                 channels: tuple[str, str, str, str] = ("fr1", "fr2", "fr3", "fr4"),
                 frame_period_s: float = 0.01) -> None:
        if not (period_s > 0 and limit_nm > 0 and weight > 0 and frame_period_s > 0):
            raise ValueError("period_s, limit_nm, weight and frame_period_s must be > 0")
        self.config = config
        self.dt = float(period_s)
        self.limit = float(limit_nm)
        self.zero = zero
        self.inv_weight = 1.0 / weight
        self.available = available
        self.own = Side.parse(prosthetic_side).sensors
        self.channels = channels
        self._lim = config.limits
        self._ss = config.safe_state
        self._th = config.thresholds
        # rules written per second, whatever the rates: a frame is stale after the larger of
        # the configured age and three frame periods; an encoder step is a rate x the period
        self._max_age = max(self._th.max_frame_age_s, 3.0 * frame_period_s)
        self._enc_step = self._th.encoder_step_rate_rad_s * self.dt
        self._startup_frames = max(2, int(round(self._th.startup_min_s / frame_period_s)))
        specs = [config.hazards[h] for h in HAZARDS]
        self._action = [s.action for s in specs]
        self._recovery = [math.inf if s.latched else s.recovery_s for s in specs]
        self.log: list[FaultRecord] = []
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Clear every hazard (latched ones too) and return to normal control."""
        n = len(HAZARDS)
        self._active = [False] * n
        self._last_bad = [-math.inf] * n
        self._channel = [""] * n
        self._channels: list[tuple[str, ...]] = [()] * n
        self._any = 0  # hazards active (any action)
        self._n_active = 0  # lock / torque-off hazards active
        self._n_off = 0  # torque-off hazards active
        self.safe = False
        self.mode = SafeMode.OK
        self.brake = False
        self.resumed = False
        self._target = 0.0
        self._theta_est = 0.0
        self._enc_bad = False
        self._off_from = 0.0
        self._off_t = 0.0
        self._prev_theta = math.nan
        self._gap_s = 0.0  # the knee angle non-finite since (s) ...
        self._gap_reckoned = True  # ... with the velocity sensor valid all that time
        self._frozen_s = 0.0
        self._still_s = 0.0  # the knee angle unchanged since (s) ...
        self._still_drift = 0.0  # ... while the velocity sensor says it moved by (rad)
        self._err_s = 0.0
        self._buckle_s = 0.0
        self._sat_s = 0.0
        self._dis_s = 0.0
        self._dis_low_s = 0.0
        self._thermal = 0.0
        self._last_out = 0.0
        self._misses: list[float] = [-math.inf] * (self._th.overrun_budget + 1)
        self._miss_i = 0
        self.loaded = False
        self.load = 0.0
        self._load_t = -math.inf
        self._axial = 0.0
        self._axial_t = -math.inf
        self._insole = 0.0
        self._insole_t = -math.inf
        self._bias_s = 0.0
        self._load_fault = False  # the active sensor_out_of_range is a load fault ...
        self._load_ok_s = 0.0  # ... and the foot has carried a plausible load since (s)
        self._frame_t = math.nan  # the last frame's own timestamp
        self._frame_arrival = math.nan  # control time it arrived at
        self._prev_norm = [math.nan] * 4
        self._stuck_s = [0.0] * 4
        self._stuck_ref = [0.0] * 4
        self._stuck_moved = [0.0] * 4
        self._stuck_cell_ref = [math.nan] * 4  # the load cell when a sensor froze (body
        self._stuck_cell_moved = [0.0] * 4  # weights), its largest move since and its lowest
        self._stuck_cell_min = [math.nan] * 4  # reading since (NaN: no load cell)
        self._ins_frozen_s = 0.0  # the whole insole frozen (s) ...
        self._ins_frozen_ref = 0.0  # ... the load cell when it froze (body weights)
        self._ins_frozen_moved = 0.0  # ... and its largest move since
        self._frame_dt = 0.01
        self._pv_n = 0  # start-up frames accepted, their per-sensor minimum and mean total
        self._pv_z = [math.inf] * 4
        self._pv_zsum = 0.0
        self._pv_mean = 0.0
        self._pmin = self._th.pressure_min

    @property
    def active_codes(self) -> list[str]:
        """Codes of the hazards active now."""
        return [HAZARDS[i] for i, a in enumerate(self._active) if a]

    @property
    def pressures_suspect(self) -> bool:
        """A pressure-sensor hazard (non-finite, out of range incl. the load cell's overload,
        spike, stuck) is active: frames now must not enter a calibration."""
        a = self._active
        return a[NONFINITE] or a[RANGE] or a[SPIKE] or a[STUCK]

    def _raise(self, i: int, t: float, detail: str, channel: str = "") -> None:
        self._last_bad[i] = t
        if self._active[i]:
            if channel and channel not in self._channels[i]:
                # the same hazard on another channel: its own record (event "channel"), so a
                # second broken sensor is not hidden behind the first
                self._channels[i] = self._channels[i] + (channel,)
                self._channel[i] = ",".join(self._channels[i])
                self.log.append(FaultRecord(t, HAZARDS[i], detail, channel, "channel"))
            return
        self._active[i] = True
        self._any += 1
        self._channel[i] = channel
        self._channels[i] = (channel,) if channel else ()
        self.log.append(FaultRecord(t, HAZARDS[i], detail, channel, "start"))
        act = self._action[i]
        if act in ("lock", "torque_off"):
            self._n_active += 1
            if act == "torque_off":
                self._n_off += 1
                self._off_from = self._last_out
                self._off_t = t
            if not self.safe:
                self._enter(t)

    def _again(self, i: int, t: float, channel: str) -> bool:
        """An active hazard seen again on a channel it already has: its time only, True (the
        caller formats no detail; a persisting fault had formatted one per period, thrown
        away). False: :meth:`_raise` it."""
        if self._active[i] and channel in self._channels[i]:
            self._last_bad[i] = t
            return True
        return False

    def _enter(self, t: float) -> None:
        self.safe = True
        th = self._prev_theta if math.isfinite(self._prev_theta) else self._theta_est
        lim = self._lim
        self._target = min(max(th, lim.min_angle_rad), lim.max_angle_rad)
        self._theta_est = self._target

    def _end(self, i: int, t: float) -> None:
        self._active[i] = False
        self._any -= 1
        if i == RANGE:
            self._load_fault = False
        self.log.append(FaultRecord(t, HAZARDS[i], "healthy for "
                                    f"{self._recovery[i]:g} s", self._channel[i], "end"))
        if self._action[i] in ("lock", "torque_off"):
            self._n_active -= 1
            if self._action[i] == "torque_off":
                self._n_off -= 1

    def close(self, t: float) -> None:
        """End of the run: a record (event ``open_at_end``) for every hazard still active."""
        for i, a in enumerate(self._active):
            if a:
                self.log.append(FaultRecord(t, HAZARDS[i], "still active when the run ended",
                                            self._channel[i], "open_at_end"))

    def trip(self, t: float, code: str, detail: str, channel: str = "") -> None:
        """Raise a hazard from outside (e.g. the loop's deadline monitor)."""
        self._raise(HAZARDS.index(code), t, detail, channel)

    def event(self, t: float, detail: str, channel: str = "") -> None:
        """An implausible event that was rejected upstream (logged, control continues)."""
        self._raise(IMPLAUSIBLE, t, detail, channel)

    # ------------------------------------------------------------------ frames
    def frame_startup(self, t: float, frame_t: float,
                      raw: tuple[float, float, float, float]) -> bool:
        """A sensor frame before the calibration exists (the controller's start-up window);
        returns whether it may enter the calibration.

        The timestamp and link rules are those of :meth:`frame` from the first frame. The
        pressure rules (range, spike, stuck) need standing totals, which the calibration gives;
        until then a **provisional scale** stands in: each sensor's zero is its lowest accepted
        sample so far, the weight the running mean of the accepted frames' raw total less those
        zeros (both feet together carry about one body weight, standing or walking), but at
        least half that mean (a user who stood still since the start has "zeros" at their
        standing values; the floor errs towards a larger weight, i.e. towards fewer
        detections, never towards false ones). The high-range, spike and stuck rules start once
        ``startup_min_s`` of frames were accepted; the low-range rule waits for the calibration
        (the provisional zero is no floor); before that only finiteness is judged. A rejected
        frame does not enter the calibration (one spike must not set the body weight). Call
        :meth:`calibrated` when the calibration is known."""
        n = self._pv_n
        av = self.available
        m = self._pv_mean
        w = max(m - self._pv_zsum, 0.5 * m)
        if n >= self._startup_frames and w > 0:
            self.zero = (self._pv_z[0], self._pv_z[1], self._pv_z[2], self._pv_z[3])
            self.inv_weight = 1.0 / w
            self._pmin = -math.inf  # the provisional zero is no floor to judge against
            ok = self.frame(t, frame_t, raw)
        else:
            ok = self._frame_time(t, frame_t)
            for j in range(4):
                v = raw[j]
                if av[j] and not math.isfinite(v):
                    ch = self.channels[j]
                    self._raise(NONFINITE, t, f"{ch} = {v} during the start-up calibration",
                                ch)
                    ok = False
        if ok:
            z = self._pv_z
            tot = 0.0
            zs = 0.0
            for j in range(4):
                if av[j]:
                    v = raw[j]
                    if v < z[j]:
                        z[j] = v
                    tot += v
                    zs += z[j]
            self._pv_zsum = zs
            # a running mean, exponential after 1000 frames (bounded state)
            n = min(n + 1, 1000)
            self._pv_n = n
            self._pv_mean = m + (tot - m) / n
        return ok

    def calibrated(self, zero: tuple[float, float, float, float], weight: float) -> None:
        """The calibration is known: pressures are judged in its standing totals from now on
        (the provisional scale of :meth:`frame_startup` is dropped with its frame history)."""
        if not weight > 0:
            raise ValueError("weight must be > 0")
        self.zero = zero
        self.inv_weight = 1.0 / weight
        self._pmin = self._th.pressure_min
        self._prev_norm = [math.nan] * 4
        self._stuck_s = [0.0] * 4
        self._ins_frozen_s = 0.0

    def _frame_time(self, t: float, frame_t: float) -> bool:
        """The timestamp rules of a frame arriving at control time ``t`` (s) stamped
        ``frame_t`` (s); False when it is not after the previous one."""
        ok = True
        if self._frame_t == self._frame_t:
            gap = frame_t - self._frame_t
            if not gap > 0:
                self._raise(TIMESTAMP, t, f"frame time {frame_t:.4f} s not after "
                            f"{self._frame_t:.4f} s", "t")
                ok = False
            elif gap > self._th.timestamp_jump_s:
                self._raise(TIMESTAMP, t, f"frame time jumped by {gap:.3f} s", "t")
            else:
                self._frame_dt = gap
        if frame_t == frame_t:
            self._frame_t = frame_t
        self._frame_arrival = t
        return ok

    def frame(self, t: float, frame_t: float,
              raw: tuple[float, float, float, float]) -> bool:
        """A sensor frame arrived at control time ``t`` (s) with its own timestamp
        ``frame_t`` (s) and raw pressures; returns whether its pressures are valid (else the
        caller holds the last valid frame)."""
        th = self._th
        ok = self._frame_time(t, frame_t)
        z = self.zero
        w = self.inv_weight
        norm = [0.0, 0.0, 0.0, 0.0]
        # per-sample path: the thresholds and state lists bound once (no rule below rebinds
        # them; a channel's name is looked up only for a record)
        av = self.available
        prev_norm = self._prev_norm
        stuck_s = self._stuck_s
        pmin = self._pmin
        pmax = th.pressure_max
        spike = th.spike_per_frame
        stuck_min = th.stuck_min_load
        isfinite = math.isfinite
        same = True  # every available channel equal to its previous value
        for j in range(4):
            if not av[j]:
                continue
            v = raw[j]
            if not isfinite(v):
                same = False
                ch = self.channels[j]
                self._raise(NONFINITE, t, f"{ch} = {v}", ch)
                ok = False
                prev_norm[j] = math.nan
                continue
            x = (v - z[j]) * w
            norm[j] = x
            if not pmin <= x <= pmax:
                ch = self.channels[j]
                self._raise(RANGE, t, f"{ch} at {x:.3g} standing totals", ch)
                ok = False
                if x > pmax and j in self.own:
                    # an overload (or a short) on the prosthetic foot: count it as loaded, the
                    # conservative reading for the stance brake
                    self.loaded = True
                    self._load_t = t
                    self._load_fault_at()
            p = prev_norm[j]
            if x != p:
                same = False
            if p == p:
                if abs(x - p) > spike:
                    ch = self.channels[j]
                    self._raise(SPIKE, t, f"{ch} changed by {x - p:.3g} in one frame", ch)
                    ok = False
                if x == p and x > stuck_min:
                    if stuck_s[j] == 0.0:
                        self._stuck_ref[j] = prev_norm[j ^ 1]
                        self._stuck_moved[j] = 0.0
                        self._stuck_cell_ref[j] = self._stuck_cell_min[j] = math.nan
                        self._stuck_cell_moved[j] = 0.0
                    stuck_s[j] += self._frame_dt
                    # stuck only while the same foot's other sensor moves: quantized sensors of
                    # a foot standing still read constant values, all of them (the largest
                    # move since the value froze counts: a gait brings the partner back)
                    q = prev_norm[j ^ 1]
                    if q == q:
                        self._stuck_moved[j] = max(self._stuck_moved[j],
                                                   abs(q - self._stuck_ref[j]))
                    if j in self.own and t - self._axial_t <= self._max_age:
                        # the pylon load cell since the sensor froze (the previous frame's:
                        # axial_load follows frame)
                        a = self._axial
                        r = self._stuck_cell_ref[j]
                        if r != r:
                            self._stuck_cell_ref[j] = self._stuck_cell_min[j] = r = a
                        d = abs(a - r)
                        if d > self._stuck_cell_moved[j]:
                            self._stuck_cell_moved[j] = d
                        if a < self._stuck_cell_min[j]:
                            self._stuck_cell_min[j] = a
                    why = (self._stuck_witness(j) if stuck_s[j] >= th.stuck_confirm_s
                           and x >= th.stuck_confirm_min_load else "")
                    if (not why and stuck_s[j] >= th.stuck_s
                            and self._stuck_moved[j] > th.stuck_partner_change):
                        why = f"the other sensor moved by {self._stuck_moved[j]:.2f}"
                    if why:
                        ch = self.channels[j]
                        self._raise(STUCK, t, f"{ch} at {x:.4g} for {stuck_s[j]:.2f} s; {why}",
                                    ch)
                        ok = False
                else:
                    stuck_s[j] = 0.0
            prev_norm[j] = x
        # the whole insole frozen (a hung insole task that keeps sending its last frame):
        # every channel repeats its value while the pylon load cell, an independent witness,
        # moves - quiet standing keeps both still (without a load cell _axial stays 0: never)
        if same:
            if self._ins_frozen_s == 0.0:
                self._ins_frozen_ref = self._axial
                self._ins_frozen_moved = 0.0
            self._ins_frozen_s += self._frame_dt
            d = abs(self._axial - self._ins_frozen_ref)
            if d > self._ins_frozen_moved:
                self._ins_frozen_moved = d
            if (self._ins_frozen_s >= th.stuck_s
                    and self._ins_frozen_moved > th.stuck_partner_change):
                self._raise(STUCK, t, "every insole channel unchanged for "
                            f"{self._ins_frozen_s:.2f} s while the load cell moved by "
                            f"{self._ins_frozen_moved:.2f} body weights", "insole")
                ok = False
        else:
            self._ins_frozen_s = 0.0
        if ok:
            load = norm[self.own[0]] + norm[self.own[1]]
            self._insole = load
            self._insole_t = t
            if self._axial_t == t:
                load = max(load, self._axial)
            self._set_load(t, load)
        return ok

    def _stuck_witness(self, j: int) -> str:
        """Why sensor ``j``, loaded and unchanged for ``stuck_confirm_s``, is stuck ("" when
        nothing contradicts it yet): its partner under the same foot moved by more than
        ``stuck_confirm_partner_change`` since it froze, or (the prosthetic foot's sensors,
        with a pylon load cell) the load cell moved by more than ``stuck_confirm_cell_change``
        body weights since then or read the leg unloaded. The slower rule (``stuck_s``, a small
        partner move) stays for the sensors no witness covers."""
        th = self._th
        if self._stuck_moved[j] > th.stuck_confirm_partner_change:
            return f"the other sensor moved by {self._stuck_moved[j]:.2f}"
        if self._stuck_cell_moved[j] > th.stuck_confirm_cell_change:
            return f"the load cell moved by {self._stuck_cell_moved[j]:.2f} body weights"
        if self._stuck_cell_min[j] < th.stuck_cell_unloaded:  # (NaN: no load cell)
            return f"the load cell read {self._stuck_cell_min[j]:.2f} body weights"
        return ""

    def axial_load(self, t: float, load_body_weights: float) -> None:
        """The pylon load cell's axial force as a fraction of the body weight (the
        Open-Source Leg has one; the simulated legs give the applied force). With it, the
        foot's load is the larger of the insole's heel + MP and the load cell's: an insole
        sees only its sensors' sites (toe and mid-foot load reads as an unloading foot), a
        load cell sees the whole leg's. Non-finite readings are ignored (the insole decides)."""
        if not math.isfinite(load_body_weights):
            return
        if load_body_weights > self._th.overload_body_weights:
            self._raise(RANGE, t, f"pylon load {load_body_weights:.2f} body weights", "load_cell")
            self._load_fault_at()
        if self._insole_t == t:
            # an insole reading far more than the leg carries (a bias, a stuck-high sensor,
            # a constant offset after a spike) is not trusted
            excess = self._insole - load_body_weights
            if excess > self._th.insole_excess:
                self._bias_s += self._frame_dt
                if self._bias_s >= self._th.insole_excess_s:
                    # (not a load fault: the load cell, which reads the leg's true load, says
                    # the body is not overloaded; a biased insole re-raises it every stance,
                    # so recovery under load would hold the safe state for the whole walk)
                    self._raise(RANGE, t, f"insole {self._insole:.2f} standing totals, load "
                                f"cell {load_body_weights:.2f} body weights", "insole")
            else:
                self._bias_s = 0.0
        load = max(self.load, load_body_weights) if self._load_t == t else load_body_weights
        self._axial = load_body_weights
        self._axial_t = t
        self._set_load(t, load)

    def _load_fault_at(self) -> None:
        """The sensor_out_of_range just raised is a load fault (the prosthetic foot's load
        above its range): its recovery must be earned under load (see :meth:`check`)."""
        self._load_fault = True
        self._load_ok_s = 0.0

    def _set_load(self, t: float, load: float) -> None:
        self.load = load
        self._load_t = t
        lim = self._lim
        if load >= lim.loaded_fraction:
            self.loaded = True
        elif load <= lim.unloaded_fraction:
            self.loaded = False

    def limit_setpoint(self, t: float, setpoint_rad: float) -> float:
        """The stance envelope: a set point that would flex the loaded knee beyond the stance
        range is cut to it (logged as an implausible event when the cut exceeds 0.1 rad)."""
        lim = self._lim
        cap = stance_envelope_rad(self.load if t - self._load_t <= self._ss.load_memory_s
                                  else 1.0, lim, lim.max_angle_rad)
        if setpoint_rad > cap:
            if setpoint_rad - cap > 0.1:
                self.event(t, f"set point {math.degrees(setpoint_rad):.1f} deg under load "
                           f"{self.load:.2f}; cut to {math.degrees(cap):.1f} deg", "setpoint")
            return cap
        return setpoint_rad

    # ------------------------------------------------------------------ control steps
    def check(self, t: float, setpoint_rad: float, angle_rad: float, velocity_rad_s: float,
              command_nm: float, measured_torque_nm: float = math.nan,
              compute_s: float = 0.0) -> float:
        """One control step; returns the torque to apply (N·m, flexion positive), finite and
        within +-limit_nm. ``measured_torque_nm``: what the actuator delivered in the previous
        step (NaN when the device cannot measure it); ``compute_s``: the previous step's
        compute time (s)."""
        th = self._th
        lim = self._lim
        dt = self.dt
        self.resumed = False
        limit = self.limit
        # -- the command
        if not math.isfinite(command_nm):
            if not self._again(COMMAND, t, "command"):
                self._raise(COMMAND, t, f"command {command_nm}", "command")
            command_nm = 0.0
        # -- encoder and velocity sensor
        ang_ok = math.isfinite(angle_rad)
        vel_ok = math.isfinite(velocity_rad_s)
        enc_bad = False
        if not ang_ok:
            if not self._again(NONFINITE, t, "knee_angle"):
                self._raise(NONFINITE, t, f"knee angle {angle_rad}", "knee_angle")
            enc_bad = True
            # a lost reading: how long (the gap), and whether the velocity sensor carried the
            # dead reckoning through all of it; lost for longer than encoder_loss_max_s, the
            # encoder is broken, not interrupted (latched)
            self._gap_s += dt
            if not vel_ok:
                self._gap_reckoned = False
            if self._gap_s > th.encoder_loss_max_s and not self._active[ENC_JUMP]:
                self._raise(ENC_JUMP, t, f"knee angle lost for {self._gap_s:.3f} s",
                            "knee_angle")
        if not vel_ok and not self._again(NONFINITE, t, "knee_velocity"):
            self._raise(NONFINITE, t, f"knee velocity {velocity_rad_s}", "knee_velocity")
        if ang_ok:
            if not (lim.min_angle_rad <= angle_rad <= lim.max_angle_rad
                    or self._again(RANGE, t, "knee_angle")):
                self._raise(RANGE, t, f"knee at {math.degrees(angle_rad):.1f} deg", "knee_angle")
            p = self._prev_theta
            if p == p:
                gap = self._gap_s
                if gap > 0.0:
                    # the first reading after a gap: re-acquired when it agrees with the knee
                    # dead-reckoned from the velocity sensor through the gap, or (without one)
                    # when the knee could have got there at the velocity limit in the time
                    if self._gap_reckoned and vel_ok:
                        ref = self._theta_est + velocity_rad_s * dt
                        bound = th.encoder_reacquire_rad
                    else:
                        ref = p
                        bound = th.velocity_limit_rad_s * (gap + dt)
                    if abs(angle_rad - ref) > bound:
                        self._raise(ENC_JUMP, t, f"knee angle back after {gap:.3f} s "
                                    f"{angle_rad - ref:+.3f} rad from the expected "
                                    f"{ref:.3f} rad", "knee_angle")
                        enc_bad = True
                elif abs(angle_rad - p) > self._enc_step:
                    self._raise(ENC_JUMP, t, f"knee angle stepped {angle_rad - p:+.3f} rad",
                                "knee_angle")
                    enc_bad = True
                if angle_rad == p and vel_ok and th.encoder_frozen_velocity_rad_s < \
                        abs(velocity_rad_s) <= th.velocity_limit_rad_s:
                    self._frozen_s += dt
                    if self._frozen_s >= th.encoder_frozen_s:
                        if not self._again(ENC_FROZEN, t, "knee_angle"):
                            self._raise(ENC_FROZEN, t, f"angle frozen for {self._frozen_s:.3f} "
                                        f"s at {velocity_rad_s:.2f} rad/s", "knee_angle")
                        enc_bad = True
                else:
                    self._frozen_s = 0.0
                # a slow knee (mid-stance) never reaches the rate above: the angle unchanged
                # for encoder_frozen_s while the velocity sensor integrates to a move no
                # quantum explains (a rate beyond the velocity limit is that sensor's own
                # fault, velocity_limit: it restarts the integral rather than blame the encoder)
                if (angle_rad == p and vel_ok
                        and abs(velocity_rad_s) <= th.velocity_limit_rad_s):
                    self._still_s += dt
                    self._still_drift += velocity_rad_s * dt
                    if (th.encoder_frozen_s <= self._still_s <= th.encoder_frozen_window_s
                            and abs(self._still_drift) > th.encoder_frozen_drift_rad):
                        if not self._again(ENC_FROZEN, t, "knee_angle"):
                            self._raise(ENC_FROZEN, t, f"angle unchanged for {self._still_s:.3f} s "
                                        f"while the knee moved {self._still_drift:+.3f} rad",
                                        "knee_angle")
                        enc_bad = True
                else:
                    self._still_s = 0.0
                    self._still_drift = 0.0
            self._prev_theta = angle_rad
            self._gap_s = 0.0
            self._gap_reckoned = True
        if vel_ok and abs(velocity_rad_s) > th.velocity_limit_rad_s \
                and not self._again(VELOCITY, t, "knee_velocity"):
            self._raise(VELOCITY, t, f"knee rate {velocity_rad_s:.1f} rad/s", "knee_velocity")
        # -- tracking, saturation, buckling (meaningful only with valid readings)
        if ang_ok and not enc_bad and math.isfinite(setpoint_rad):
            err = setpoint_rad - angle_rad
            # a knee moving toward its set point fast is being driven there (a landing cuts
            # the swing set point to stance in a few frames): only a knee that does not
            # close the gap counts
            closing = vel_ok and err * velocity_rad_s > 0.0 and \
                abs(velocity_rad_s) >= th.tracking_closing_rate_rad_s
            self._err_s = (self._err_s + dt if abs(err) > th.tracking_error_rad and not closing
                           else 0.0)
            # in the safe state (entered for another hazard) a new tracking fault is not
            # raised, but one already active stays active while the error lasts: its end
            # record says "healthy" only when it is
            if self._err_s >= th.tracking_error_s and (not self.safe or self._active[TRACKING]) \
                    and not self._again(TRACKING, t, "knee_angle"):
                self._raise(TRACKING, t, f"error {math.degrees(err):.1f} deg for "
                            f"{self._err_s:.3f} s", "knee_angle")
            if self.loaded and vel_ok and (
                    (-err > th.buckle_excess_rad and velocity_rad_s > th.buckle_rate_rad_s)
                    or (-err > th.collapse_excess_rad
                        and velocity_rad_s > th.collapse_rate_rad_s)):
                self._buckle_s += dt
            else:
                self._buckle_s = 0.0
            if self._buckle_s >= th.buckle_s and not self._again(BUCKLE, t, "knee_angle"):
                self._raise(BUCKLE, t, f"knee {math.degrees(-err):.1f} deg beyond the set "
                            f"point under load {self.load:.2f}, flexing at "
                            f"{velocity_rad_s:.2f} rad/s", "knee_angle")
        self._sat_s = self._sat_s + dt if abs(command_nm) >= limit * (1 - 1e-9) else 0.0
        if self._sat_s >= th.saturation_s and (not self.safe or self._active[SATURATED]) \
                and not self._again(SATURATED, t, "command"):
            self._raise(SATURATED, t, f"at the {limit:g} N·m limit for {self._sat_s:.2f} s",
                        "command")
        # -- actuator: commanded (last step's output) against measured
        if math.isfinite(measured_torque_nm):
            c = self._last_out
            d = abs(c - measured_torque_nm)
            if d > th.disagreement_nm and d > th.disagreement_fraction * abs(c):
                self._dis_s += dt
            else:
                self._dis_s = 0.0
            # a clear disagreement at a small command (the motor delivers less than 40 % of
            # it, or the opposite sign): the large tier would wait for the command to grow
            if d > th.disagreement_low_nm and d > th.disagreement_low_fraction * abs(c):
                self._dis_low_s += dt
            else:
                self._dis_low_s = 0.0
            if (self._dis_s >= th.disagreement_s or self._dis_low_s >= th.disagreement_low_s) \
                    and not self._again(DISAGREE, t, "motor"):
                self._raise(DISAGREE, t, f"commanded {c:.1f} N·m, measured "
                            f"{measured_torque_nm:.1f}", "motor")
        tc2 = th.continuous_torque_nm ** 2
        self._thermal = max(0.0, self._thermal + (self._last_out ** 2 - tc2) * dt)
        if self._thermal > th.thermal_budget_nm2_s:
            if not self._again(THERMAL, t, "motor"):
                self._raise(THERMAL, t, f"I²t {self._thermal:.0f} N²·m²·s", "motor")
        elif (self._active[THERMAL]
              and self._thermal > th.thermal_recover_fraction * th.thermal_budget_nm2_s):
            self._last_bad[THERMAL] = t  # hysteresis: stays until it has cooled
        # -- link and compute
        if self._frame_arrival == self._frame_arrival and \
                t - self._frame_arrival > self._max_age and not self._again(STALE, t, "link"):
            self._raise(STALE, t, f"no sensor frame for {t - self._frame_arrival:.3f} s", "link")
        if compute_s > th.max_step_s:
            self._misses[self._miss_i] = t
            self._miss_i = (self._miss_i + 1) % len(self._misses)
            oldest = self._misses[self._miss_i]
            if t - oldest <= th.overrun_window_s and not self._again(OVERRUN, t, "loop"):
                self._raise(OVERRUN, t, f"{len(self._misses)} steps above {th.max_step_s:g} s "
                            f"within {t - oldest:.3f} s", "loop")
        # -- recovery (only while something is active: the common step does not loop)
        if self._load_fault:
            # a load fault (an overload, a short on the prosthetic insole) is not over because the
            # foot left the ground and its signals look healthy: it ends only once the foot
            # has then carried a plausible load - loaded, fresh, every reading in range - for
            # load_fault_recovery_s in a row (a stance under the fault raises it again)
            if (t > self._last_bad[RANGE] and t - self._load_t <= self._max_age
                    and self.load >= lim.loaded_fraction):
                self._load_ok_s += dt
            else:
                self._load_ok_s = 0.0
        for i in (range(len(HAZARDS)) if self._any else ()):
            if (self._active[i] and t > self._last_bad[i]
                    and t - self._last_bad[i] >= self._recovery[i]
                    and (i != RANGE or not self._load_fault
                         or self._load_ok_s >= th.load_fault_recovery_s)):
                self._end(i, t)
        # -- the torque that leaves
        if enc_bad or self._enc_bad:
            # dead reckoning from the velocity sensor while the encoder is invalid
            self._theta_est += (velocity_rad_s if vel_ok else 0.0) * dt
        elif ang_ok:
            self._theta_est = angle_rad
        self._enc_bad = enc_bad or (self._enc_bad and (self._active[ENC_JUMP]
                                                       or self._active[ENC_FROZEN]
                                                       or not ang_ok))
        if self.safe:
            out = self._safe_torque(t, setpoint_rad, velocity_rad_s if vel_ok else math.nan)
        else:
            out = command_nm
            # the flexion reflex: a knee flexing further than the set point allows by more
            # than the margin (a swing thrown beyond its peak, a stance giving way) meets the
            # device's one-way brake at once, before any hazard's timer; extension stays free
            self.brake = (ang_ok and vel_ok and not enc_bad and velocity_rad_s > 0.0
                          and angle_rad - setpoint_rad > lim.flexion_reflex_margin_rad)
        out = out if out == out else 0.0
        out = limit if out > limit else -limit if out < -limit else out
        self._last_out = out
        return out

    def _safe_torque(self, t: float, setpoint_rad: float, velocity: float) -> float:
        ss = self._ss
        theta = self._theta_est
        if self._n_active == 0:
            # every hazard ended: resume where set point and knee agree
            if (math.isfinite(setpoint_rad) and not self._enc_bad
                    and abs(setpoint_rad - theta) < ss.resume_band_rad):
                self.safe = False
                self.mode = SafeMode.OK
                self.brake = False
                self.resumed = True
                self._err_s = self._sat_s = 0.0
                return self._last_out
            self.mode = SafeMode.RECOVERING
        known = t - self._load_t <= ss.load_memory_s
        # the device's stance brake (if it has one; it resists flexion only) carries the load
        # with the motor in stance (or with the load unknown); in the air it stays off so a
        # swing can extend the knee - with the motor off it engages once the swing has
        # brought the knee near extension, so that the foot lands on a straight knee
        self.brake = self.loaded or not known
        if self._n_off > 0:
            if theta < ss.torque_off_brake_below_rad:
                self.brake = True
            self.mode = SafeMode.TORQUE_OFF
            u = 1.0 - (t - self._off_t) / ss.torque_off_ramp_s
            return self._off_from * u if u > 0 else 0.0
        if self._n_active:
            self.mode = SafeMode.LOCK
        if not math.isfinite(velocity):
            # no velocity: no damped hold is possible; hold by stiffness on the estimate only
            velocity = 0.0
        if known and self.loaded:
            # stance lock: the target follows the knee towards extension, never into flexion
            lo = ss.extension_target_rad
            if theta < self._target:
                self._target = max(theta, lo)
            cap = self._lim.stance_max_flexion_rad
            if self._target > cap:
                # held flexed beyond the stance range (a landing on a flexed knee): the motor
                # works it back to the range at once, with all it has, while the one-way
                # brake keeps it from flexing further; the damping then resists flexion
                # only, so that it does not brake the knee's own extension
                self._target = cap
            if velocity < 0.0 and theta > cap:
                velocity = 0.0
        else:
            # in the air (or unknown load): extend, then lock in extension
            rate = ss.extend_rate_rad_s * (1.0 if known else 0.5)
            self._target = max(ss.extension_target_rad, self._target - rate * self.dt)
        return (ss.hold_stiffness_nm_per_rad * (self._target - theta)
                - ss.hold_damping_nms_per_rad * velocity)
