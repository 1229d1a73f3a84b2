"""The controller: PRM -> TG -> REG -> safety supervisor, one call per control period.

:meth:`Controller.step` takes a :class:`~kneectl.devices.device.SensorFrame` and returns a
:class:`~kneectl.devices.device.Command`; it knows nothing of where the frame came from (no
whole-recording arrays, no look-ahead, no device type). Per period:

* when the frame carries a new plantar-pressure sample (its ``pressure_seq`` changed), the
  streaming PRM recognizes it and the streaming TG gives the knee angle and moment; the angle,
  clipped to [0, max_angle_rad - 0.1] rad, moved no faster than ``setpoint_rate_rad_s``, is the
  next set point target, and the TG moment x body mass the feed-forward - by default in three
  slices, one per control period (``[control] split_sample_work``, ``sample_slices``; a cyclic
  executive's minor frames): the supervisor's frame checks, the load cell and
  :meth:`~kneectl.recognition.prm.streaming.PhaseRecognizer.begin` when it arrives,
  :meth:`~kneectl.recognition.prm.streaming.PhaseRecognizer.finish` in the next period, the TG
  and the set point in the one after (two periods of set-point latency; the start-up catch-up
  runs one slice per period too);
* every period the regulator (one :class:`~kneectl.regulation.protocol.Regulator`, chosen at
  construction) follows a linear ramp from the previous target to this one over the control
  periods of one pressure sample (a step would kick the derivative term into saturation), and
  :meth:`Controller._supervise` - the one place the supervisor is called - checks the step and
  returns the torque to apply (the safe state's brake once a fault latched).

**Calibration** (patent FIG. 16/17) is online: without a given
:class:`~kneectl.sensing.calibration.Calibration`, the first ``calibration_s`` of pressure
samples are buffered while the knee is held at its start angle (a stiff, damped hold, the
supervisor checking it), then :func:`~kneectl.sensing.calibration.calibrate` runs on them (the
method of ``prm.toml``: a quiet-standing span if there is one, else the walking mean). The PRM
and the TG then **catch up**: the buffered samples (and those arriving meanwhile) go through
them, one more per control period than arrive, with the knee still held - so that when the
controller takes over the knee, the PRM and the TG are where they would be had they run from
the first sample (starting them cold in the middle of a stride commands the wrong angle under
body weight). The controller then takes over at the first sample whose TG angle is within
``handover_max_error_rad`` of the knee's (a bumpless hand-over: the set point starts at the
knee's angle, the regulator afresh). If calibration
fails (e.g. nobody stands on the leg) the knee stays held and the next window is tried. A
saved calibration (``kneectl calibrate``, ``--calibration``) skips the start-up phase.

Angles are radians inside; the portion is a :class:`~kneectl.recognition.portion.Portion`
throughout.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from kneectl.devices.device import Command, GaitState, SensorFrame
from kneectl.errors import CalibrationError
from kneectl.recognition.config import PRMConfig
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import PhaseRecognizer, Recognition
from kneectl.regulation.pid import RegulatorConfig
from kneectl.regulation.protocol import Regulator, build_regulator
from kneectl.runtime.config import ControlConfig, StartupConfig
from kneectl.runtime.safety import (
    SAFE_MODE_LABELS,
    FaultRecord,
    SafetyConfig,
    SafetySupervisor,
)
from kneectl.sensing.calibration import Calibration, calibrate
from kneectl.sensing.side import Side
from kneectl.sensing.thigh import ThighRateMonitor
from kneectl.trajectory.config import TGConfig
from kneectl.trajectory.generator import TGOutput, TrajectoryGenerator
from kneectl.trajectory.table import (
    CADENCE_LIMITED,
    NO_GAIT_EVENT,
    STRIKE_REJECTED,
    CompiledTable,
    flag_names,
)

_PORTIONS = tuple(sorted(Portion, key=int))
# ``Command(...)`` / ``GaitState(...)`` without the NamedTuple's Python-level ``__new__`` (one
# frame less per control period; every field is given)
_new_tuple = tuple.__new__
_EVENT_FLAGS = STRIKE_REJECTED | CADENCE_LIMITED  # the TG's rejections, logged as events
MODES = SAFE_MODE_LABELS
"""The supervisor's modes (``Command.safe_mode`` code = index; the log's ``safe_state``)."""
# portions of level walking (the simulated leg's thigh walks only in these)
_WALKING = frozenset(int(p) for p in (Portion.BTW, Portion.CTW, Portion.ETW, Portion.ECW))
# start-up: collecting the calibration window, PRM/TG catching up, waiting for a bumpless
# hand-over, driving the knee
_STANDBY, _CATCHUP, _ARMED, _LIVE = 0, 1, 2, 3
_PLACEHOLDER = Calibration((0.0, 0.0, 0.0, 0.0), 1.0, "given", (0.0, 0.0))
# a sample's work after the supervisor's checks of its arrival, in pieces: the PRM's first half
# (PhaseRecognizer.begin: normalization, filters, derivatives), its second half (.finish:
# state machines, events, portion, cadence), the TG, the set point (the TG's output applied,
# the rate limit, the stance envelope)
_BEGIN, _FINISH, _TG, _SET = 1, 2, 3, 4
SLICE_PLANS: dict[int, tuple[tuple[int, ...], tuple[tuple[int, ...], ...]]] = {
    2: ((_BEGIN, _FINISH), ((_TG, _SET),)),
    3: ((_BEGIN,), ((_FINISH,), (_TG, _SET))),
    4: ((_BEGIN,), ((_FINISH,), (_TG,), (_SET,))),
    5: ((), ((_BEGIN,), (_FINISH,), (_TG,), (_SET,))),
}
"""``[control] sample_slices`` -> (the pieces done in the period a sample arrives, after the
supervisor's checks of it and the load cell; the pieces of each later period, one group per
period)."""


PRM_AUX_CHANNELS = frozenset({"gyro_shank_sound", "thigh_angle"})
"""The auxiliary channels a device may declare that the controller feeds its PRM from the
sensor frame: the sound shank's rate, the prosthetic thigh's angle (``thigh_angle_rad``, a thigh
IMU's pitch; the stairs-up rules). The knee angle, which every frame carries, is fed when
prm.toml's ``knee_angle_input`` says so."""


class Controller:
    """PRM -> TG -> REG -> safety supervisor.

    Parameters
    ----------
    prm_config : PRMConfig
        The PRM's configuration (its ``[calibration]`` section drives online calibration).
    table : CompiledTable
        The TG's table.
    regulator_config : RegulatorConfig
        Gains, output limit, set-point rate (``regulator.toml``).
    safety : SafetyConfig
        The supervisor's thresholds (``safety.toml``).
    control_rate_hz : float
        Control periods per second (the regulator's coefficients and the supervisor's timers
        are at this period).
    pressure_rate_hz : float
        Rate of the plantar-pressure samples (the PRM's and the TG's rate).
    available : tuple of 4 bool
        Which localized pressures exist.
    regulator : str
        One of :data:`~kneectl.regulation.protocol.REGULATORS`.
    tg_mode : {"time", "static", "linear"}
    tg_config : TGConfig, optional
        The TG's contact gate (default: the packaged ``tg.toml``).
    mass_kg : float
        Body mass: the TG's moment (N·m/kg) times this is the feed-forward.
    feedforward : bool
        Apply the TG moment as feed-forward (a loaded leg; off for an unloaded test rig).
    calibration : Calibration, optional
        Given calibration values; ``None``: calibrate online at start-up.
    startup : StartupConfig
        Online calibration's duration and the hold's stiffness and damping.
    channels : tuple of 4 str
        The pressure channels' names (for the fault records).
    control : ControlConfig, optional
        ``split_sample_work`` and ``sample_slices``: a new sample's work in that many control
        periods (see :class:`~kneectl.runtime.config.ControlConfig`).

    Attributes
    ----------
    calibration_ : Calibration or None
        The calibration in use (None while calibrating).
    calibration_error_ : str
        Why the last online calibration window failed ("" if none did).
    supervisor : SafetySupervisor
    regulator : Regulator
    """

    def __init__(self, prm_config: PRMConfig, table: CompiledTable,
                 regulator_config: RegulatorConfig, safety: SafetyConfig,
                 control_rate_hz: float, pressure_rate_hz: float,
                 available: tuple[bool, bool, bool, bool], regulator: str = "pid",
                 tg_mode: str = "time", tg_config: TGConfig | None = None,
                 mass_kg: float = 70.0, feedforward: bool = True,
                 calibration: Calibration | None = None,
                 startup: StartupConfig | None = None,
                 channels: tuple[str, str, str, str] = ("fr1", "fr2", "fr3", "fr4"),
                 control: ControlConfig | None = None,
                 aux_channels: frozenset[str] = frozenset()) -> None:
        if not control_rate_hz > 0 or not pressure_rate_hz > 0:
            raise ValueError("rates must be positive")
        self.prm_config = prm_config
        self.table = table
        self.tg_config = tg_config
        self.tg_mode = tg_mode
        self.available = available
        # the PRM's auxiliary channels the device's frames carry (the sound shank's rate for
        # the BTW_SWING event of STA -> BTW); others are absent for the whole run
        unknown = set(aux_channels) - PRM_AUX_CHANNELS
        if unknown:
            raise ValueError(f"aux channels the controller does not feed: {sorted(unknown)}")
        self.aux_channels = frozenset(aux_channels)
        self._use_shank = "gyro_shank_sound" in self.aux_channels
        self._shank = math.nan  # the present sample's sound-shank rate (rad/s), NaN if none
        self._use_thigh_angle = "thigh_angle" in self.aux_channels
        self._thigh_angle = math.nan  # ... and prosthetic thigh angle (rad), NaN if none
        # the knee encoder as the PRM's knee_angle (prm.toml knee_angle_input): the channels
        # the PRM is built with
        self._use_knee = prm_config.knee_angle_input
        self._prm_aux = self.aux_channels | (
            frozenset({"knee_angle"}) if self._use_knee else frozenset())
        self._knee = math.nan  # the present sample's knee angle for the PRM (rad), NaN if none
        self.control_rate_hz = float(control_rate_hz)
        self.pressure_rate_hz = fs = float(pressure_rate_hz)
        self.period_s = 1.0 / self.control_rate_hz
        self.mass_kg = float(mass_kg)
        self.channels = channels
        self.startup = startup or StartupConfig()
        self.regulator: Regulator = build_regulator(regulator, regulator_config, self.period_s)
        self._limit = regulator_config.output_limit_nm
        cal0 = calibration or _PLACEHOLDER
        self.supervisor = SafetySupervisor(safety, self.period_s, self._limit, cal0.zero,
                                           cal0.weight, available,
                                           prm_config.prosthetic_side, channels, 1.0 / fs)
        self.stance_envelope = True  # the supervisor's cap on the set point under load
        self._max_sp = safety.limits.max_angle_rad - 0.1
        self._bw = self.mass_kg * 9.81
        # hooks (fault injection, the loop's timing): the regulator's command before the
        # supervisor sees it, and compute time to add to the loop's
        self.command_hook: Callable[[float, float], float] | None = None
        self.extra_compute: Callable[[float], float] | None = None
        self.compute_s = 0.0  # the previous period's compute time (s), set by the loop
        self._step_max = regulator_config.setpoint_rate_rad_s / fs  # rad per pressure sample
        self._n_ramp = max(1, int(round(self.control_rate_hz / fs)))
        self._use_ff = feedforward and self.regulator.uses_feedforward
        self._use_p = tg_mode != "time"
        self.control = control or ControlConfig()
        # a sample's work in this many slices, one per control period (all of them before
        # the next sample is due)
        self._slices = (min(self.control.sample_slices, self._n_ramp)
                        if self.control.split_sample_work and self._n_ramp >= 2 else 1)
        self._split = self._slices >= 2
        self._now, self._later = SLICE_PLANS.get(self._slices, ((), ()))
        self.side = Side.parse(prm_config.prosthetic_side)
        # plain ints on the control path (an enum's property costs a call per period)
        self._side = self.side.pair_index
        self._hc, self._mc = self.side.sensors
        # the first PhaseRecognizer pays one-off costs (imports, caches): pay them here
        PhaseRecognizer(prm_config, _PLACEHOLDER, fs, available, self._prm_aux)
        self._tg = TrajectoryGenerator.from_config(table, fs, prm_config.prosthetic_side,
                                                   tg_mode, tg_config)
        # the thigh rate the TG's swing rule may use (the gyro while plausible)
        self.thigh = ThighRateMonitor(safety.thigh_gyro)
        self._cal_n = max(2, int(round(self.startup.calibration_s * fs)))
        # the window, and the samples arriving while the PRM catches up (at most as many)
        self._cal_buf = np.empty((2 * self._cal_n + 2, 4))
        # slices (whole samples when unsplit) per period: the catch-up must drain the buffer
        # faster than samples arrive
        self._catchup_per_period = self._slices // self._n_ramp + 1
        self.calibration_error_ = ""
        self._given = calibration
        self.reset()

    # -- state ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start: calibration (unless given), PRM, TG, regulator, supervisor."""
        self.regulator.reset()
        self.supervisor.reset()
        self.supervisor.log.clear()
        cal0 = self._given or _PLACEHOLDER
        self.supervisor.zero = cal0.zero
        self.supervisor.inv_weight = 1.0 / cal0.weight
        self._last_theta = 0.0
        self._tg_d = 0.0
        self._tg.reset()
        self.calibration_: Calibration | None = self._given
        self._prm: PhaseRecognizer | None = (
            None if self._given is None else
            PhaseRecognizer(self.prm_config, self._given, self.pressure_rate_hz, self.available,
                            self._prm_aux))
        self._cal_m = 0
        self._cal_t0 = math.nan
        self._mode = _LIVE if self._prm is not None else _STANDBY
        self.engaged_at_s = 0.0 if self._prm is not None else math.nan
        self._gait_t = 0.0
        self._caught = 0  # buffered samples the PRM has caught up with
        self._seq = -1
        self._has_target = False
        self._target = 0.0
        self._prev = 0.0
        self._tg_angle = 0.0
        self._ff = 0.0
        self._j = 0
        self._hold: float | None = None
        self._pending: Recognition | None = None  # a sample recognized, its TG slice to come
        self._tg_fresh = False  # the TG gave a new angle in this period
        self._pending_t = 0.0
        # the thigh gyro (rad/s) at the pending sample (NaN: none; the TG's swing rule is off,
        # also for the buffered samples of the calibration's catch-up)
        self._pending_thigh = math.nan
        self.thigh.reset()
        self._gyro_seen = False  # the gyro was plausible once (its loss is then an event)
        self._gyro_reason = ""  # the monitor's reason behind _gyro_detail (formatted once)
        self._gyro_detail = ""
        # the slice of the last sample's work due in the next period: 0 none, k the k-th
        # group of SLICE_PLANS's later pieces
        self._stage = 0
        self._raw: tuple[float, float, float, float] | None = None  # a valid sample, not begun
        self._begun = False  # the pending sample went through PhaseRecognizer.begin
        self._tg_out: TGOutput | None = None  # its TG output, not applied yet
        self._cu_stage = 0  # the catch-up's slice of its current buffered sample
        self._cu_rec: Recognition | None = None
        self._gait = GaitState(engaged=self._prm is not None)
        self.calibrated_at_s = 0.0 if self._prm is not None else math.nan

    @property
    def calibrates_online(self) -> bool:
        """True when the calibration is found at start-up (none was given)."""
        return self._given is None

    @property
    def prosthetic_side(self) -> Side:
        """The side the knee is on (equal to ``"left"`` or ``"right"``)."""
        return self.side

    @property
    def faults(self) -> list[FaultRecord]:
        return self.supervisor.log

    @property
    def safe_state(self) -> bool:
        return self.supervisor.safe

    @property
    def gait(self) -> GaitState:
        return self._gait

    # -- per control period -----------------------------------------------------------------
    def step(self, frame: SensorFrame) -> Command:
        """One control period: the torque for ``frame`` (see the module docstring)."""
        new = frame.pressure_seq != self._seq
        self._tg_fresh = False
        stage = self._stage
        if stage:
            # the next slice of the last sample's work (split_sample_work); before a new
            # sample's first slice, so that the order of the work never changes (a sample
            # that comes early gets the remaining slices now)
            self._slice(stage)
            while new and self._stage:
                self._slice(self._stage)
        if new:
            self._seq = frame.pressure_seq
            self._gait_t = frame.t
            if self._mode >= _ARMED:
                self._new_sample(frame)
            else:
                self._standby_sample(frame)
        theta = frame.knee_angle_rad
        dtheta = frame.knee_velocity_rad_s
        if self._mode != _LIVE:
            if self._mode == _CATCHUP:
                self._catch_up()
            elif (self._mode == _ARMED and self._tg_fresh and not self.supervisor.safe
                  and abs(self._tg_angle - theta) <= self.startup.handover_max_error_rad):
                self._engage(theta)
            if self._mode != _LIVE:
                hold = self._hold_angle(theta)
                s = self.startup
                cmd = (s.hold_stiffness_nm_per_rad * (hold - theta)
                       - s.hold_damping_nms_per_rad * dtheta)
                lim = self._limit
                cmd = -lim if cmd < -lim else lim if cmd > lim else cmd
                tau = self._supervise(frame.t, hold, theta, dtheta, cmd,
                                      frame.motor_torque_nm)
                sup = self.supervisor
                return Command(frame.t, tau, hold, self._tg_angle, 0.0, sup.safe, self._gait,
                               sup.brake, sup.mode if sup.safe else 0)
        j = self._j
        n = self._n_ramp
        self._j = j + 1
        if j >= n:
            j = n - 1  # the next sample is late: stay at the target
        t = frame.t
        # a broken reading is the supervisor's to judge; the regulator gets the last valid one
        th = theta if theta == theta and abs(theta) < math.inf else self._last_theta
        dth = dtheta if dtheta == dtheta and abs(dtheta) < math.inf else 0.0
        self._last_theta = th
        prev = self._prev
        sp = prev + (self._target - prev) * (j + 1) / n
        cmd = self.regulator.step(sp, th, dth, frame.knee_moment_nm, self._gait.portion,
                                  self._ff)
        tau = self._supervise(t, sp, theta, dtheta, cmd, frame.motor_torque_nm)
        if self.supervisor.resumed:
            # normal control again: the regulator afresh, the set point from the knee
            self.regulator.reset()
            sp = min(max(th, 0.0), self._max_sp)
            if self.stance_envelope:
                sp = self.supervisor.limit_setpoint(t, sp)
            self._target = self._prev = sp
            self._j = n
        sup = self.supervisor
        safe = sup.safe
        return _new_tuple(Command, (t, tau, sp, self._tg_angle, self._ff, safe, self._gait,
                                    sup.brake, sup.mode if safe else 0))

    def trip(self, t: float, code: str, detail: str) -> None:
        """Raise a hazard from outside the step (e.g. ``loop_overrun``)."""
        self.supervisor.trip(t, code, detail)

    def _supervise(self, t: float, setpoint: float, theta: float, dtheta: float,
                   command: float, measured_torque: float) -> float:
        """The supervisor's check of this period (the one call); the torque to apply."""
        if self.command_hook is not None:
            command = self.command_hook(t, command)
        c = self.compute_s
        if self.extra_compute is not None:
            c += self.extra_compute(t)
        return self.supervisor.check(t, setpoint, theta, dtheta, command, measured_torque, c)

    # -- per pressure sample ----------------------------------------------------------------
    def _hold_angle(self, theta: float) -> float:
        if self._hold is None:
            v = theta if math.isfinite(theta) else 0.0
            self._hold = min(max(v, 0.0), self._max_sp)
        return self._hold

    def _standby_sample(self, frame: SensorFrame) -> None:
        raw = frame.pressures
        self._gait = self._gait._replace(seq=frame.pressure_seq, contact=False,
                                         contact_other=False)
        if self._prm is not None:
            # calibrated, catching up: the supervisor checks the samples as live ones
            ok = self.supervisor.frame(frame.t, frame.pressure_t, raw)
        else:
            # before the calibration: timestamps, the link and finiteness from the first
            # frame, ranges/spikes/stuck sensors on a provisional scale (the supervisor's
            # frame_startup)
            ok = self.supervisor.frame_startup(frame.t, frame.pressure_t, raw)
        g_n = frame.grf_vertical_n
        if g_n == g_n:
            # the load cell's axial force (its overload rule needs only the body mass)
            self.supervisor.axial_load(frame.t, g_n / self._bw)
        if not ok:
            return  # not calibrated on, not recognized
        if self._prm is None and self.supervisor.pressures_suspect:
            # a pressure hazard active (an overload seen by the load cell, a spike's recovery
            # time): these frames would bias the body weight; the window waits for clean ones
            return
        m = self._cal_m
        if m == 0:
            self._cal_t0 = frame.t
        buf = self._cal_buf
        if m == buf.shape[0]:
            return  # cannot happen (the catch-up drains faster than samples arrive)
        buf[m, 0], buf[m, 1], buf[m, 2], buf[m, 3] = raw
        self._cal_m = m = m + 1
        if self._prm is not None or m < self._cal_n:
            return
        try:
            cal = calibrate(buf[:m], self.available, self.pressure_rate_hz, self._cal_t0,
                            self.prm_config.calibration, source="start-up calibration")
        except CalibrationError as exc:
            self.calibration_error_ = str(exc)
            self._cal_m = 0
            return
        self.calibration_ = cal
        self.calibrated_at_s = frame.t
        self.supervisor.calibrated(cal.zero, cal.weight)
        self._prm = PhaseRecognizer(self.prm_config, cal, self.pressure_rate_hz, self.available,
                                    self._prm_aux)
        self._caught = 0
        self._mode = _CATCHUP

    def _catch_up(self) -> None:
        """The PRM and the TG go through buffered samples (the knee is held meanwhile), in the
        slices of a live sample, ``_catchup_per_period`` per period (whole samples when the
        work is not split)."""
        buf = self._cal_buf
        prm = self._prm
        if prm is None:
            raise RuntimeError("the PRM runs only once calibrated")
        slices = self._slices
        for _ in range(self._catchup_per_period):
            c = self._caught
            if c == self._cal_m:
                break
            st = self._cu_stage
            if st == 0:
                r = buf[c]
                raw = (float(r[0]), float(r[1]), float(r[2]), float(r[3]))
                if slices == 1:
                    self._recognize(raw)
                    self._caught = c + 1
                elif slices == 2:
                    self._cu_rec = prm.step(raw)
                    self._cu_stage = 2
                else:  # 3 or more: the PRM's halves and the TG, one per period
                    prm.begin(raw)
                    self._cu_stage = 1
            elif st == 1:
                self._cu_rec = prm.finish()
                self._cu_stage = 2
            else:
                rec = self._cu_rec
                if rec is None:
                    raise RuntimeError("catch-up: no recognized sample")
                self._tg_step(rec)
                self._cu_rec = None
                self._cu_stage = 0
                self._caught = c + 1
        if self._caught == self._cal_m:
            self._mode = _ARMED  # in step with the insoles; the next samples are live

    def _engage(self, theta: float) -> None:
        """Take over the knee (bumpless): the set point starts at the knee's angle and moves
        from there at the rate limit; the regulator starts afresh."""
        self._mode = _LIVE
        self.regulator.reset()
        self._target = self._prev = min(max(theta, 0.0), self._max_sp)
        self._has_target = True
        self._j = self._n_ramp
        self._gait = self._gait._replace(engaged=True)
        self.engaged_at_s = self._gait_t

    def _recognize(self, raw: tuple[float, float, float, float]) -> tuple[Recognition, TGOutput]:
        prm = self._prm
        if prm is None:
            raise RuntimeError("the PRM runs only once calibrated")
        rec = prm.step(raw)  # a buffered sample of the catch-up: no aux kept for it
        return rec, self._tg_step(rec)

    def _tg_step(self, rec: Recognition, thigh_rate_rad_s: float = math.nan) -> TGOutput:
        """The TG on a recognized sample (the recognition unpacked once, on the control path);
        ``thigh_rate_rad_s``: for the TG's swing rule (NaN, the rule off: the calibration's
        catch-up on buffered samples)."""
        f, _, _, rec_portion, strikes, _, contacts, rec_cad, _ = rec
        side = self._side
        return self._tg.step(rec_portion, strikes[side], rec_cad, f if self._use_p else None,
                             (contacts[side], contacts[1 - side]), f[self._hc] + f[self._mc],
                             thigh_rate_rad_s)

    def _new_sample(self, frame: SensorFrame) -> None:
        """A new pressure sample while armed or live: the supervisor's checks, the PRM, the
        load cell, then (now, or ``sample_slices - 1`` periods later with
        ``split_sample_work``) the TG and the set point."""
        raw = frame.pressures
        t = frame.t
        if self._use_shank:
            self._shank = frame.gyro_shank_sound_rad_s
        if self._use_knee:
            self._knee = frame.knee_angle_rad
        if self._use_thigh_angle:
            self._thigh_angle = frame.thigh_angle_rad
        sup = self.supervisor
        mon = self.thigh
        self._pending_thigh = mon.step(t, frame.gyro_thigh_rad_s, frame.thigh_angle_rad)
        if mon.plausible:
            self._gyro_seen = True
        elif self._gyro_seen and mon.reason:
            # a gyro that worked and no longer does (lost, stuck, disagreeing with the angle):
            # an event while it lasts; a device without one says so in its summary only
            if mon.reason is not self._gyro_reason:
                self._gyro_reason = mon.reason
                self._gyro_detail = f"thigh gyro not used: {mon.reason}"
            sup.event(t, self._gyro_detail, "gyro_thigh")
        valid = sup.frame(t, frame.pressure_t, raw)
        g_n = frame.grf_vertical_n
        if valid:
            prm = self._prm
            if prm is None:
                raise RuntimeError("the PRM runs only once calibrated")
            if self._split:
                self._raw = raw
                self._pending_t = t
                for piece in self._now:
                    self._piece(piece)
                if g_n == g_n:
                    sup.axial_load(t, g_n / self._bw)  # the pylon load cell's axial force
                self._stage = 1
                return
            rec = prm.step(raw, self._shank, math.nan, self._knee)
            self._sample_tg(t, rec)
            if g_n == g_n:
                sup.axial_load(t, g_n / self._bw)
            self._update_target(t)
            return
        # a broken sample: the last valid one's decisions stay; the supervisor judged it
        self._ff = 0.0
        self._gait = self._gait._replace(seq=self._seq)
        if g_n == g_n:
            sup.axial_load(t, g_n / self._bw)
        if self._split:
            # its set point in the same later period too, so that every sample's takes effect
            # at the same point of its periods
            self._raw = None
            self._pending = None
            self._begun = False
            self._tg_out = None
            self._pending_t = t
            for piece in self._now:
                self._piece(piece)
            self._stage = 1
            return
        self._update_target(t)

    def _slice(self, k: int) -> None:
        """The ``k``-th later slice of the pending sample's work (``SLICE_PLANS``)."""
        later = self._later
        self._stage = k + 1 if k < len(later) else 0
        for piece in later[k - 1]:
            self._piece(piece)

    def _piece(self, piece: int) -> None:
        """One piece of the pending sample's work; a piece with nothing to work on (a sample
        the supervisor rejected) does nothing, except the set point's, which always runs."""
        if piece == _BEGIN:
            raw = self._raw
            prm = self._prm
            if raw is not None and prm is not None:
                prm.begin(raw)
                self._begun = True
            self._raw = None
        elif piece == _FINISH:
            prm = self._prm
            if self._begun and prm is not None:
                self._pending = prm.finish(self._shank, math.nan, self._knee, math.nan,
                                           self._thigh_angle)
            self._begun = False
        elif piece == _TG:
            rec = self._pending
            if rec is not None:
                self._tg_out = self._tg_step(rec, self._pending_thigh)
        else:
            rec = self._pending
            out = self._tg_out
            if rec is not None and out is not None:
                self._apply_tg(self._pending_t, rec, out)
            self._tg_out = None
            self._update_target(self._pending_t)

    def _sample_tg(self, t: float, rec: Recognition) -> None:
        """The TG and its output applied, for a recognized sample received at ``t`` (s)."""
        self._apply_tg(t, rec, self._tg_step(rec, self._pending_thigh))

    def _apply_tg(self, t: float, rec: Recognition, out: TGOutput) -> None:
        """The TG's output ``out`` for the recognized sample ``rec`` received at ``t`` (s):
        the TG angle and the feed-forward, the gait state, the TG's rejected events logged."""
        self._pending = None
        self._tg_fresh = True  # the hand-over compares the knee with this TG angle
        _, _, rec_phase, rec_portion, _, _, contacts, _, _ = rec
        side = self._side
        contact = contacts[side]
        other = contacts[1 - side]
        angle_deg, moment, tg_phase, frac, flags, cad = out
        if flags & _EVENT_FLAGS:
            self.supervisor.event(t, flag_names(flags & _EVENT_FLAGS), "tg")
        portion = _PORTIONS[rec_portion]
        self._tg_d = self._tg_angle = min(max(math.radians(angle_deg), 0.0), self._max_sp)
        # the TG moment is a walking leg's (flexion sign: the knee torque that produces it)
        self._ff = -moment * self.mass_kg if self._use_ff else 0.0
        # cad: the TG's cadence (implausible estimates rejected)
        stride = 120.0 / cad if cad == cad and cad > 0 else self._gait.stride_s
        walking = portion in _WALKING and not flags & NO_GAIT_EVENT
        self._gait = _new_tuple(GaitState, (portion, rec_phase, tg_phase, frac, stride, walking,
                                            contact, other, cad, self._seq,
                                            self._mode == _LIVE))

    def _update_target(self, t: float) -> None:
        sup = self.supervisor
        prev = self._target if self._has_target else self._tg_d
        # the set point moves no faster than a knee can (the contact gate and the table's
        # phase boundaries make steps, which the PID would meet saturated), and not beyond
        # the stance envelope under load
        step = self._step_max
        theta_d = min(max(self._tg_d, prev - step), prev + step)
        if self.stance_envelope:
            theta_d = sup.limit_setpoint(t, theta_d)
        self._prev = prev
        self._target = theta_d
        self._has_target = True
        self._j = 0
