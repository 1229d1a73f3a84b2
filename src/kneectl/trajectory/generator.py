"""The Trajectory Generator at run time (patent FIG. 18, blocks 400-408).

Streaming, O(1) per frame: from the PRM's portion, the prosthetic side's heel strikes and the
cadence (Eq. 5, steps/min), it locates the frame in the prosthetic leg's gait cycle - the time
since its last heel strike over the stride time expected at that cadence (120 / cadence s) -
hence the phase (1 of ``n_phases``) and the time within it, and evaluates the lookup table for
the knee angle (deg) and moment (N·m/kg; N·m given the body mass).

With the feet's contacts (``contact``: prosthetic, contralateral - the PRM's), the phase is
**gated by contact**, as the patent's phases follow the sensors' states rather than the clock.
The clock still moves the cycle fraction, but

* in single support (prosthetic foot loaded, the other foot in the air) it stops at terminal
  stance (``terminal_stance_fraction``, flag ``stance_held``): the knee waits near extension,
  under body weight, however long the step takes;
* once the other foot is down (double support) pre-swing follows the prosthetic foot's
  unloading rather than the clock (``load``: with u = 1 - load / the stance's largest load,
  between 0 and 1, the fraction is terminal + u (stance - terminal)), so that a foot that
  takes the weight back (a stop, a turn, a shuffle) brings the knee back to extension; it
  stops at the end of stance (``stance_fraction``, flag ``stance_held``) until the
  prosthetic foot leaves (without ``load``, the clock runs pre-swing);
* at toe-off (the contact ends after it began) it starts the swing there, jumping ahead if
  the foot leaves early (flag ``swing_early``);
* before any heel strike (standing), a first step taken with the prosthesis: a foot that
  carried weight, unloads to ``toe_off_load`` and leaves (the PRM's contact ends; or, as after
  a long stance that may come 50-100 ms after the load, the insole reads at most
  ``first_step_off_load``) with a thigh gyro saying the thigh swings forward within
  ``toe_off_thigh_window_s`` of leaving (the toe-off rule below) starts the swing there (flag
  ``swing_from_standing``), evaluated as the walk's beginning (BTW) while the PRM still says
  STA, on the clock of the table's middle cadence until one is measured; without a gyro, or
  with the thigh still (a weight shift), the knee waits for a heel strike;
* a foot that lands in terminal swing (from ``landing_fraction`` on, 0.9: the knee is back
  near extension) without a detected heel strike (flat-foot or toe landings, frequent in
  Parkinsonian gait) starts the cycle at the contact's onset (flag ``strike_from_contact``).

Stance is sacred (docs/safety.md): with contacts, three rules keep the cycle from restarting
or running on while the prosthetic foot carries the body:

* a heel strike while the foot has been loaded since the last strike, with no toe-off in
  between (a heel that loads late in a long stance), is **rejected** (flag
  ``strike_rejected``): restarting the cycle there would send the thigh and the knee into the
  next stride's motion under body weight;
* in swing, a foot that takes at least ``landing_load`` (with ``load_prosthetic``) has
  **landed**, whatever the clock says (flag ``strike_from_load``): after one slow step the
  clock is late and would keep the knee in swing flexion on a loaded foot;
* the clock's cadence changes by at most ``max_cadence_change_per_step`` per accepted strike
  (flag ``cadence_limited``): one slow or hurried step does not move the whole next cycle;
* the swing starts only once the foot has unloaded to ``toe_off_load``: a contact that
  flickers under a loaded foot (sensor noise in quiet standing) is not a toe-off; and only
  after the foot took ``landing_load`` for ``landing_hold_s`` since the strike: a strike
  found in the noise of a foot in the air (where single noisy samples reach the landing load)
  starts no second swing before the real landing; and no sooner than
  ``min_stance_s`` after the strike (a stance lasts 0.4 s or more up to 180 steps/min: a
  shorter one was found in noise, and a second swing started on it lands the foot on a
  flexed knee); and, with a thigh rate (``thigh_rate_rad_s``: the gyro, judged by
  :class:`kneectl.sensing.thigh.ThighRateMonitor`), only while the thigh swings forward at
  ``toe_off_thigh_rate_rad_s`` or faster in this sample and the one before (one noisy sample
  is no swing), within ``toe_off_thigh_window_s`` of the contact's end (later, the foot is
  coming down again: a gyro biased forward started a swing there, on the reloading foot):
  hip flexion starts the swing (in pre-swing the thigh already flexes at 1-3
  rad/s), and a foot that leaves the ground while the thigh stands still or moves back (a
  shuffle, a weight shift, a stop) comes down again within 0.1-0.3 s - a swing started there
  lands on a knee flexed 40-50 deg under the body. The phase waits at terminal stance instead
  (flag ``stance_held``), back from pre-swing if it had got there (the set point's rate limit
  makes that a ramp), so that the foot comes down on a straight knee.

Without contacts (C3D trials, which have no contact signal) the clock alone places the frame.
The clock's stride time is 120 / cadence s for cadences within ``cadence_range_steps_per_min``
only; an estimate outside it (two heel strikes 50 ms apart give 1200 steps/min) is rejected
(flag ``cadence_rejected``) and the last plausible one is used, also for the table's speed.
A TG that ran on the clock into pre-swing or swing while the foot still carries the body
would command knee flexion under load: on the simulated walking leg the knee then buckles
(13 of the 15 gaitpdb recordings before the gate).

**Timing from the user** (``[timing] mode = "user_split"``, the packaged ``tg.toml``'s mode
since issue 24; ``"table"``, :class:`~kneectl.trajectory.config.TimingConfig`'s default, is the
plain clock): the clock above plays the table's stance (0 to ``stance_fraction``, the table's
toe-off) and its swing in the table's proportions of a stride. A user whose stance takes 0.57 of
the stride (the biomechZoo children) or 0.62 (BMClab) then meets the table's swing early or
late. In ``user_split`` the clock is warped piecewise-linearly between the two gait events the
PRM measures, as gait curves are registered between their landmarks (Helwig et al. 2011):

* in stance, the table's stance is played over this user's **learned stance share** (stance
  s / stride s from the previous strides' heel strikes and toe-offs, times the stride time at
  the cadence), held just before the table's toe-off until this step's toe-off is seen (flag
  ``stance_held``); before any measured stride, on the table's clock;
* at the measured toe-off (the gate's accepted toe-off with contacts, else the
  ``toe_off_prosthetic`` event) the fraction goes to the table's toe-off (``stance_fraction``;
  forward only), and the table's swing is played over the time left of the stride at this
  cadence, so that the swing peak's time follows this user's toe-off and cadence;
* the learned share moves by at most ``max_stance_share_change_per_stride`` per stride, and
  only measurements within ``stance_share_range`` are believed (a lost event makes a stride of
  two steps); the swing is given at least ``1 - stance_share_range[1]`` of the stride.

The state is four numbers (the share, this stride's toe-off frame, whether that toe-off was
assumed - none seen by the largest believed share - and the fraction the swing started from);
each frame costs O(1).

**Swing-peak floor** (``[timing] swing_peak_min_deg``, either timing mode; 55 deg in the
packaged ``tg.toml`` since issue 24, None, i.e. off, in :class:`TimingConfig`):
in level walking (CTW, and ECW: a curve on the level-walking curve) at cadences from
``swing_floor_min_cadence_steps_per_min`` on, where the table's swing peak at the cadence
is below the floor (the shipped table's is 49-55 deg below 110 steps/min; the toe needs about
55 to clear), the swing's flexion above the table's toe-off angle is scaled by a factor that
reaches the floor - continuous at toe-off and once the knee has extended below that angle
again. The factor moves by at most
``max_swing_gain_change_per_stride`` per accepted heel strike (a change the user feels over
several strides, not within one). The table's peak and toe-off angle per speed bin are found
once, at construction; per frame it is a multiply.

The batch form :func:`generate_batch` loops over :meth:`TrajectoryGenerator.step`.

References
----------
.. [1] Bédard S, Roy P-O. Actuated leg prosthesis for above-knee amputees. US patent
   7,314,490 (FIG. 18-21, the time-dependent equations).
.. [2] Helwig NE, Hong S, Hsiao-Wecksler ET, Polk JD. Methods to temporally align gait cycle
   data. J Biomech 44 (2011) 561-566 (piecewise-linear landmark registration).
.. [3] Perry J, Burnfield JM. Gait Analysis: Normal and Pathological Function, 2nd ed. (2010):
   stance about 60 % and swing 40 % of the stride at free speed.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

import numpy as np

from kneectl.recognition.portion import Portion
from kneectl.sensing.side import Side
from kneectl.trajectory.config import TGConfig, load_tg_config
from kneectl.trajectory.table import (
    CADENCE_LIMITED,
    CADENCE_REJECTED,
    NO_GAIT_EVENT,
    PHASE_OVERRUN,
    STANCE_HELD,
    STRIKE_FROM_CONTACT,
    STRIKE_FROM_LOAD,
    STRIKE_REJECTED,
    SWING_EARLY,
    SWING_FROM_STANDING,
    CompiledTable,
)


class TGOutput(NamedTuple):
    """One frame of the TG: knee angle (deg), moment (N·m/kg), phase index, cycle fraction,
    table flags, and the cadence it used (steps/min; NaN before a plausible estimate)."""

    knee_angle_deg: float
    knee_moment_nm_per_kg: float
    phase: int
    cycle_fraction: float
    flags: int
    cadence_steps_per_min: float = math.nan


class TrajectoryGenerator:
    """Streaming TG.

    Parameters
    ----------
    table : CompiledTable
    sampling_rate_hz : float
    prosthetic_side : {"left", "right"}
        Which foot's pressures are ipsilateral.
    mode : {"time", "static", "linear"}
        Time-dependent equations, static characteristics, or the FIG. 20-21 linear variant
        (static characteristics per binary pressure code); without pressures or fits these fall
        back to the time equations, flagged.
    stance_fraction : float
        Where stance ends in the table's cycle (foot off; 0.6 for level walking, as in the
        training data: BMClab 0.61-0.66, Bovi and Schwartz 0.56-0.64 at the middle speeds);
        used by the contact gate only.
    terminal_stance_fraction : float
        Where single support ends in the table's cycle (the other foot's strike, 0.5 in the
        training data); the gate holds a little before it, at 0.45 by default, where the knee
        is at its late-stance extension.
    cadence_range_steps_per_min : (float, float)
        Plausible cadences for the phase clock and the table's speed.
    landing_fraction : float
        From where in the swing a contact onset without a heel strike starts the cycle.
    max_cadence_change_per_step : float
        Largest relative change of the clock's cadence per accepted heel strike.
    landing_load : float
        In swing, a prosthetic-foot load at or above this (``load_prosthetic``'s unit) starts
        the cycle (the foot has landed).
    toe_off_load : float
        The swing starts only once the prosthetic foot's load is at or below this (with
        ``load_prosthetic``): a contact that ends under a loaded foot is not a toe-off.
    min_stance_s : float
        With contacts, the swing starts no sooner than this (s) after the heel strike.
    landing_hold_s : float
        ... and only once the foot's load stayed at or above ``landing_load`` this long (s)
        since the strike.
    toe_off_thigh_rate_rad_s : float
        ... and, given the thigh's rate (``thigh_rate_rad_s``, rad/s, forward positive; NaN:
        unknown, the rule is off), only while it is at least this (in two samples in a row).
    toe_off_thigh_window_s : float
        ... and no later than this (s) after the contact ended.
    first_step_off_load : float
        Before any heel strike, with the PRM's contact still on, a foot whose load (standing
        totals) is at most this has left (a first step from standing).
    timing_mode : {"table", "user_split"}
        ``table``: the shipped clock; ``user_split``: the table's stance and swing warped to
        this user's measured split (see the module docstring).
    stance_share_range : (float, float)
        Believed stance shares of a stride (stance s / stride s), ``user_split`` only.
    max_stance_share_change_per_stride : float
        Largest change of the learned stance share per stride, ``user_split`` only.
    swing_peak_min_deg : float or None
        Level walking's least swing peak (deg; None: off).
    swing_floor_min_cadence_steps_per_min : float
        No floor below this cadence (steps/min).
    max_swing_gain_change_per_stride : float
        Largest change of the swing's scale factor per stride.
    """

    __slots__ = ("table", "fs", "mode", "ipsi", "contra", "_since", "n_phases", "stance",
                 "_frac", "_swing", "_loaded", "terminal", "cadence_range", "_cadence",
                 "_peak_load", "_prev_own", "landing", "max_cadence_change",
                 "landing_load", "_cadence_ref", "toe_off_load", "min_stance_frames",
                 "hold_frames", "_load_run", "_took_load", "toe_off_thigh_rate", "_prev_thigh",
                 "thigh_window_frames", "_off_frames", "_first_swing", "_default_cadence",
                 "first_step_off_load", "_unloaded_frames", "user_split", "share_range",
                 "share_step", "_share", "_off_at", "_f_off", "floor_deg", "floor_min_cadence",
                 "gain_step", "_floor_curve", "_gain", "_floor_ref", "_off_assumed")

    @classmethod
    def from_config(cls, table: CompiledTable, sampling_rate_hz: float,
                    prosthetic_side: str = "right", mode: str = "time",
                    config: TGConfig | None = None) -> TrajectoryGenerator:
        """A TG with the gate and timing of ``config`` (default: the packaged ``tg.toml``)."""
        cfg = config or load_tg_config()
        g, tm = cfg.gate, cfg.timing
        return cls(table, sampling_rate_hz, prosthetic_side, mode, g.stance_fraction,
                   g.terminal_stance_fraction,
                   (g.cadence_min_steps_per_min, g.cadence_max_steps_per_min),
                   g.landing_fraction, g.max_cadence_change_per_step, g.landing_load,
                   g.toe_off_load, g.min_stance_s, g.landing_hold_s,
                   g.toe_off_thigh_rate_rad_s, g.toe_off_thigh_window_s,
                   g.first_step_off_load, tm.mode, (tm.stance_share_min, tm.stance_share_max),
                   tm.max_stance_share_change_per_stride, tm.swing_peak_min_deg,
                   tm.swing_floor_min_cadence_steps_per_min,
                   tm.max_swing_gain_change_per_stride)

    def __init__(self, table: CompiledTable, sampling_rate_hz: float,
                 prosthetic_side: str = "right", mode: str = "time",
                 stance_fraction: float = 0.6, terminal_stance_fraction: float = 0.45,
                 cadence_range_steps_per_min: tuple[float, float] = (40.0, 180.0),
                 landing_fraction: float = 0.9, max_cadence_change_per_step: float = 0.15,
                 landing_load: float = 0.25, toe_off_load: float = 0.2,
                 min_stance_s: float = 0.25, landing_hold_s: float = 0.05,
                 toe_off_thigh_rate_rad_s: float = 0.3,
                 toe_off_thigh_window_s: float = 0.1,
                 first_step_off_load: float = 0.05, timing_mode: str = "table",
                 stance_share_range: tuple[float, float] = (0.5, 0.72),
                 max_stance_share_change_per_stride: float = 0.03,
                 swing_peak_min_deg: float | None = None,
                 swing_floor_min_cadence_steps_per_min: float = 90.0,
                 max_swing_gain_change_per_stride: float = 0.05) -> None:
        if mode not in ("time", "static", "linear"):
            raise ValueError(f"mode must be 'time', 'static' or 'linear', got '{mode}'")
        if not 0.0 < terminal_stance_fraction < stance_fraction < 1.0:
            raise ValueError("need 0 < terminal_stance_fraction < stance_fraction < 1, got "
                             f"{terminal_stance_fraction}, {stance_fraction}")
        self.stance = stance_fraction
        self.terminal = terminal_stance_fraction
        if not stance_fraction < landing_fraction <= 1.0:
            raise ValueError(f"landing_fraction must be in (stance_fraction, 1], got "
                             f"{landing_fraction}")
        self.landing = landing_fraction
        if not (max_cadence_change_per_step > 0 and landing_load > 0):
            raise ValueError("max_cadence_change_per_step and landing_load must be > 0")
        self.max_cadence_change = float(max_cadence_change_per_step)
        self.landing_load = float(landing_load)
        if not toe_off_load > 0:
            raise ValueError("toe_off_load must be > 0")
        self.toe_off_load = float(toe_off_load)
        if not min_stance_s >= 0.0:
            raise ValueError(f"min_stance_s must be >= 0, got {min_stance_s}")
        self.min_stance_frames = float(min_stance_s) * float(sampling_rate_hz)
        if not landing_hold_s >= 0.0:
            raise ValueError(f"landing_hold_s must be >= 0, got {landing_hold_s}")
        # frames of load at or above landing_load (at least one: the old single-sample rule)
        self.hold_frames = max(1, int(round(float(landing_hold_s) * float(sampling_rate_hz))))
        if not math.isfinite(toe_off_thigh_rate_rad_s):
            raise ValueError(f"toe_off_thigh_rate_rad_s must be finite, got "
                             f"{toe_off_thigh_rate_rad_s}")
        self.toe_off_thigh_rate = float(toe_off_thigh_rate_rad_s)
        if not 0.0 <= toe_off_thigh_window_s < math.inf:
            raise ValueError(f"toe_off_thigh_window_s must be >= 0 and finite, got "
                             f"{toe_off_thigh_window_s}")
        self.thigh_window_frames = float(toe_off_thigh_window_s) * float(sampling_rate_hz)
        if not 0.0 < first_step_off_load <= toe_off_load:
            raise ValueError(f"first_step_off_load must be in (0, toe_off_load], got "
                             f"{first_step_off_load}")
        self.first_step_off_load = float(first_step_off_load)
        if timing_mode not in ("table", "user_split"):
            raise ValueError(f"timing_mode must be 'table' or 'user_split', got '{timing_mode}'")
        self.user_split = timing_mode == "user_split"
        lo_s, hi_s = float(stance_share_range[0]), float(stance_share_range[1])
        if not 0.0 < lo_s < hi_s < 1.0:
            raise ValueError(f"stance_share_range must satisfy 0 < min < max < 1, got "
                             f"{stance_share_range}")
        self.share_range = (lo_s, hi_s)
        if not max_stance_share_change_per_stride > 0.0:
            raise ValueError("max_stance_share_change_per_stride must be > 0")
        self.share_step = float(max_stance_share_change_per_stride)
        if swing_peak_min_deg is not None and not 0.0 < swing_peak_min_deg < 120.0:
            raise ValueError(f"swing_peak_min_deg must be in (0, 120) deg, got "
                             f"{swing_peak_min_deg}")
        if not max_swing_gain_change_per_stride > 0.0:
            raise ValueError("max_swing_gain_change_per_stride must be > 0")
        self.floor_deg = None if swing_peak_min_deg is None else float(swing_peak_min_deg)
        self.floor_min_cadence = float(swing_floor_min_cadence_steps_per_min)
        self.gain_step = float(max_swing_gain_change_per_stride)
        self.cadence_range = (float(cadence_range_steps_per_min[0]),
                              float(cadence_range_steps_per_min[1]))
        self.table = table
        self.fs = float(sampling_rate_hz)
        self.mode = mode
        self.n_phases = table.n_phases
        # the clock of a first step from standing (no cadence yet): the table's middle speed,
        # the one its NO_CADENCE frames are evaluated at
        speeds = next(iter(table.cells.values()))[0] if table.cells else [100.0]
        self._default_cadence = float(speeds[len(speeds) // 2])
        side = Side.parse(prosthetic_side)
        self.ipsi = side.sensors
        self.contra = side.other.sensors
        self._floor_curve = self._swing_curve(table) if self.floor_deg is not None else None
        self.reset()

    def reset(self) -> None:
        self._since = -1  # frames since the last prosthetic heel strike (-1: none yet)
        self._frac = 0.0  # gated cycle fraction
        self._swing = False
        self._loaded = False  # contact seen since the heel strike
        self._cadence = math.nan  # last plausible cadence (steps/min)
        self._peak_load = 0.0  # largest prosthetic-foot load of this stance
        self._prev_own = False  # the prosthetic foot's contact in the previous frame
        self._cadence_ref = math.nan  # the clock's cadence at the last accepted strike
        self._load_run = 0  # consecutive frames at or above landing_load
        self._took_load = False  # this stance carried weight (landing_hold_s)
        self._prev_thigh = math.nan  # the previous sample's thigh rate (rad/s)
        self._off_frames = 0  # frames since the prosthetic foot's contact ended
        self._first_swing = False  # in a first swing from standing (before any strike)
        self._unloaded_frames = -1  # frames since the load fell to first_step_off_load
        self._share = math.nan  # user_split: learned stance share of a stride (NaN: none yet)
        self._off_at = -1  # user_split: this stride's toe-off frame (-1: still in stance)
        self._f_off = 0.0  # user_split: the cycle fraction the swing started from
        self._off_assumed = False  # user_split: this stride's toe-off was missed and assumed
        self._gain = 1.0  # swing floor: the swing's scale above the toe-off angle (1: table's)
        self._floor_ref = 0.0  # swing floor: the toe-off angle (deg) it scales from

    def _swing_curve(self, table: CompiledTable,
                     ) -> tuple[list[float], list[float], list[float]] | None:
        """Per speed bin of level walking: (cadences, swing peaks deg, toe-off angles deg) of
        the table between ``stance_fraction`` and ``landing_fraction`` (once, off the hot
        path; None: no level-walking cell)."""
        key = (Portion.CTW, int(self.stance * self.n_phases))
        if key not in table.cells:
            return None
        speeds = list(table.cells[key][0])
        peaks, refs = [], []
        n = self.n_phases
        for sp in speeds:
            vals = []
            for i in range(41):
                pos = (self.stance + (self.landing - self.stance) * i / 40.0) * n
                ph = min(int(pos), n - 1)
                vals.append(table.evaluate(Portion.CTW, ph, pos - ph, sp)[0])
            peaks.append(max(vals))
            refs.append(vals[0])
        return speeds, peaks, refs

    def _update_gain(self, cad: float) -> None:
        """At an accepted heel strike: the swing's scale factor toward the one that brings the
        table's swing peak at ``cad`` to the floor (1 below the floor's cadence), by at most
        ``gain_step``."""
        curve = self._floor_curve
        if curve is None or self.floor_deg is None or cad != cad:
            return
        speeds, peaks, refs = curve
        if cad <= speeds[0] or len(speeds) == 1:
            peak, ref = peaks[0], refs[0]
        elif cad >= speeds[-1]:
            peak, ref = peaks[-1], refs[-1]
        else:
            i = bisect.bisect_right(speeds, cad)
            w = (cad - speeds[i - 1]) / (speeds[i] - speeds[i - 1])
            peak = peaks[i - 1] + w * (peaks[i] - peaks[i - 1])
            ref = refs[i - 1] + w * (refs[i] - refs[i - 1])
        target = 1.0
        if cad >= self.floor_min_cadence and ref + 1.0 < peak < self.floor_deg:
            target = (self.floor_deg - ref) / (peak - ref)
        self._floor_ref = ref
        d = target - self._gain
        step = self.gain_step
        self._gain += step if d > step else -step if d < -step else d

    def _learn_share(self) -> None:
        """At an accepted heel strike (before the count restarts): this stride's stance share,
        believed within ``share_range``, moves the learned one by at most ``share_step``."""
        if self._off_at <= 0 or self._since < 0 or self._first_swing or self._off_assumed:
            return  # no toe-off measured in a whole stride (or a first step from standing)
        share = self._off_at / (self._since + 1)  # the stride: frames from strike to strike
        if not self.share_range[0] <= share <= self.share_range[1]:
            return
        old = self._share
        if old != old:
            self._share = share  # the first measured stride: no earlier belief of this user
        else:
            d = share - old
            step = self.share_step
            self._share = old + (step if d > step else -step if d < -step else d)

    def _user_rate(self, stride_frames: float) -> float:
        """user_split: the cycle fraction's increment per frame (see the module docstring)."""
        if self._first_swing:
            # a first step from standing, on the default cadence's clock (nothing measured):
            # the table's timing. Its swing stretched over the rest of a default stride had
            # landed the foot on a knee flexed 52 deg (MuJoCo, red team)
            return 1.0 / stride_frames
        sh = self._share
        if self._off_at < 0:  # stance: the table's stance over the user's
            return 1.0 / stride_frames if sh != sh else self.stance / (sh * stride_frames)
        left = stride_frames - self._off_at  # the swing: over what is left of the stride
        least = (1.0 - self.share_range[1]) * stride_frames
        return (1.0 - self._f_off) / (left if left > least else least)

    def _count_load(self, load: float) -> None:
        """A loaded-foot sample: the run of samples at or above ``landing_load``; a stance
        has carried weight once it lasted ``landing_hold_s``."""
        if load >= self.landing_load:
            self._load_run += 1
            if self._load_run >= self.hold_frames:
                self._took_load = True
        else:
            self._load_run = 0

    def step(self, portion: Portion, heel_strike_prosthetic: bool,
             cadence_steps_per_min: float,
             pressures: tuple[float, float, float, float] | None = None,
             contact: tuple[bool, bool] | None = None,
             load_prosthetic: float | None = None,
             thigh_rate_rad_s: float = math.nan,
             toe_off_prosthetic: bool = False) -> TGOutput:
        """One frame. ``contact`` (the PRM's contacts: prosthetic foot, other foot) switches
        the contact gate on for this frame; ``load_prosthetic`` (the prosthetic foot's load,
        any unit, e.g. its heel + MP normalized pressures) paces pre-swing;
        ``thigh_rate_rad_s`` (a thigh gyro, forward positive; NaN: none) lets the swing start
        only with the thigh swinging (see the module docstring); ``toe_off_prosthetic`` (the
        PRM's toe-off of the prosthetic foot) is read by ``user_split`` without contacts only
        (with contacts the gate's accepted toe-off is the event)."""
        flags = 0
        cad = cadence_steps_per_min
        if cad == cad:
            if self.cadence_range[0] <= cad <= self.cadence_range[1]:
                self._cadence = cad
            else:
                flags |= CADENCE_REJECTED
        cad = self._cadence
        ref = self._cadence_ref
        if cad == cad and ref == ref:
            r = 1.0 + self.max_cadence_change
            if cad > ref * r:
                cad = ref * r
                flags |= CADENCE_LIMITED
            elif cad < ref / r:
                cad = ref / r
                flags |= CADENCE_LIMITED
        if (heel_strike_prosthetic and contact is not None and self._since >= 0
                and self._loaded and not self._swing):
            # loaded since the last strike and never lifted: a late heel load in mid-stance,
            # not a new step
            heel_strike_prosthetic = False
            flags |= STRIKE_REJECTED
        if (contact is not None and contact[0] and self._swing and not heel_strike_prosthetic
                and load_prosthetic is not None and load_prosthetic >= self.landing_load):
            # the foot carries weight in the swing: it has landed, whatever the clock says
            heel_strike_prosthetic = True
            flags |= STRIKE_FROM_LOAD
        if (contact is not None and contact[0] and not self._prev_own
                and not heel_strike_prosthetic and self._since >= 0
                and self._frac >= self.landing):
            # the foot lands at the end of its swing without a detected heel strike (a
            # flat-foot or toe landing): the contact's onset starts the cycle. Earlier in the
            # swing (knee flexed) a contact is not taken for a landing: the swing goes on.
            heel_strike_prosthetic = True
            flags |= STRIKE_FROM_CONTACT
        if contact is not None:
            self._prev_own = contact[0]
            self._off_frames = 0 if contact[0] else self._off_frames + 1
        # the thigh swings forward in this sample and the one before (NaN: no rate, no rule),
        # within toe_off_thigh_window_s of the contact's end: a swing not started by then
        # is not started in this step (the foot is coming down again)
        thr = thigh_rate_rad_s
        if thr == thr:
            pt = self._prev_thigh
            lo = thr if pt != pt or pt > thr else pt
            no_thigh_swing = (lo < self.toe_off_thigh_rate
                           or self._off_frames > self.thigh_window_frames)
        else:
            no_thigh_swing = False
        self._prev_thigh = thr
        started = False  # a first swing from standing starts in this frame
        if (self._since < 0 and contact is not None and load_prosthetic is not None
                and not heel_strike_prosthetic):
            # before the first heel strike: a first step taken with the prosthesis from
            # standing. The foot carried weight (landing_load for landing_hold_s), unloads to
            # toe_off_load, and a thigh gyro says the thigh swings forward (without one, or
            # with the thigh still - a weight shift - the knee waits for a heel strike as
            # before): the swing starts at its toe-off
            # the foot has left once the PRM's contact ends or, as that may lag the load by
            # 50-100 ms after a long stance, once the insole reads it all but unloaded
            # (first_step_off_load) - with the thigh's swing within toe_off_thigh_window_s of
            # that, as of a contact's end (a foot resting unloaded is not leaving)
            if load_prosthetic > self.first_step_off_load:
                self._unloaded_frames = -1
            else:
                self._unloaded_frames += 1
            off = not contact[0] or (self._took_load and self._unloaded_frames >= 0)
            if not off:
                self._count_load(load_prosthetic)
            elif (self._took_load and load_prosthetic <= self.toe_off_load and thr == thr
                  and not no_thigh_swing
                  and (not contact[0] or self._unloaded_frames <= self.thigh_window_frames)):
                self._since = 0
                self._frac = self.stance
                self._swing = self._loaded = self._first_swing = True
                self._off_at = 0
                self._f_off = self.stance
                self._load_run = 0
                self._took_load = False
                started = True
                flags |= SWING_FROM_STANDING
        if heel_strike_prosthetic:
            if self.user_split:
                self._learn_share()
                self._off_at = -1
                self._off_assumed = False
            if cad == cad:
                self._cadence_ref = cad
            if self.floor_deg is not None:
                self._update_gain(cad)
            self._since = 0
            self._frac = 0.0
            self._swing = False
            self._first_swing = False
            self._loaded = False
            self._peak_load = 0.0
            self._load_run = 0
            self._took_load = False
        elif self._since >= 0 and not started:
            self._since += 1  # (a swing from standing starts at its toe-off, as a strike does)
        if self._since < 0:
            frac = 0.0
            flags |= NO_GAIT_EVENT
        else:
            assumed = False  # the stride on the default cadence's clock (no cadence yet)
            if cad == cad and cad > 0:
                stride_frames = 120.0 * self.fs / cad
            elif self._first_swing:
                stride_frames = 120.0 * self.fs / self._default_cadence
                flags |= SWING_FROM_STANDING
            elif contact is None:
                # no contacts (a gait-lab trial, a replay): a strike before any cadence - a
                # trial's first stride, begun mid-walk - runs its stance on the default
                # cadence's clock instead of standing at phase 0 for the whole stride; the
                # swing waits for a measured cadence (a lone strike - a foot set down on a
                # plate, a stop - plays one stance and stands at terminal stance). With
                # contacts the gate's rules decide a first step, and the knee waits straight
                stride_frames = 120.0 * self.fs / self._default_cadence
                assumed = True
            else:
                stride_frames = math.inf
            user = self.user_split and stride_frames < math.inf
            rate = self._user_rate(stride_frames) if user else 1.0 / stride_frames
            if contact is None and not user:
                frac = self._since / stride_frames
                if assumed and frac > self.terminal - 1e-9:
                    frac = self.terminal - 1e-9
                    flags |= STANCE_HELD
            elif contact is None:
                # user_split without contacts: the PRM's toe-off event ends the stance
                frac = self._frac + (rate if self._since > 0 else 0.0)
                if assumed and frac > self.terminal - 1e-9:
                    frac = self.terminal - 1e-9
                    flags |= STANCE_HELD
                if self._off_at < 0 and toe_off_prosthetic and self._since > 0 and not assumed:
                    # (on the assumed cadence a toe-off starts no swing: the swing waits for a
                    # measured cadence, and the fraction stays at terminal stance)
                    self._off_at = self._since
                    # the swing starts at the table's toe-off, or where the clock already is
                    # (forward only: a knee does not go back into stance)
                    frac = frac if self._frac >= self.stance else self.stance
                    self._f_off = frac
                elif self._off_at < 0 and self._share == self._share \
                        and frac > self.stance - 1e-9:
                    if self._since < self.share_range[1] * stride_frames:
                        # a measured user's stance lasts until the toe-off: wait before the
                        # swing
                        frac = self.stance - 1e-9
                        flags |= STANCE_HELD
                    else:
                        # no toe-off by the largest believed stance share: the event was lost
                        # (a trial's missing Foot Off, a PRM's missed toe-off). The swing starts
                        # here rather than never, and this stride teaches no share
                        self._off_at = self._since
                        self._f_off = frac
                        self._off_assumed = True
                self._frac = frac
            else:
                # contact gate: the clock moves the fraction, the feet decide the sub-phase
                frac = self._frac + (rate if self._since > 0 else 0.0)
                own, other = contact
                if not self._swing and own:
                    self._loaded = True
                    hold = (self.stance if other else self.terminal) - 1e-9
                    if other and load_prosthetic is not None:
                        # pre-swing is the weight's transfer to the other foot: its progress is
                        # the prosthetic foot's unloading, not the clock (double support lasts
                        # ~0.1 of the cycle, the clock would need 0.15 to cover 0.45-0.6)
                        u = 1.0 - load_prosthetic / self._peak_load if self._peak_load > 0 else 0.0
                        u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
                        hold = min(hold, self.terminal + (self.stance - self.terminal) * u)
                        if frac >= self.terminal - 1e-9:
                            frac = hold
                    if load_prosthetic is not None:
                        if load_prosthetic > self._peak_load:
                            self._peak_load = load_prosthetic
                        self._count_load(load_prosthetic)
                    if frac > hold:
                        # waiting in stance; from pre-swing back to terminal stance if the
                        # other foot lifts again (the weight came back)
                        frac = hold
                        flags |= STANCE_HELD
                elif not self._swing and self._loaded and self._since >= self.min_stance_frames \
                        and (load_prosthetic is None
                             or (load_prosthetic <= self.toe_off_load
                                 and self._took_load)) \
                        and not no_thigh_swing:
                    # toe-off: the contact ends after it began (the PRM's contact may start a
                    # few frames after its heel strike) and the foot has unloaded (a contact
                    # that flickers under a loaded foot - noise in quiet standing - is not a
                    # swing) after it carried weight (a "stance" that never took the landing
                    # load - a strike seen in the noise of a foot in the air - is not one, and
                    # no second swing follows it: the knee stays straight for the landing)
                    self._swing = True
                    if frac < self.stance:
                        frac = self.stance
                        flags |= SWING_EARLY
                    if self._off_at < 0:
                        self._off_at = self._since
                        self._f_off = frac
                elif not self._swing:
                    # the contact is gone but no toe-off was accepted (the foot still loaded,
                    # the stance too short, or never loaded: a strike found in the noise of a
                    # foot in the air; the thigh not swinging forward: a shuffle or a weight
                    # shift, the foot back down within 0.1-0.3 s): the clock may not carry the
                    # knee into swing flexion.
                    # A stance that carried weight waits at its end; one that never did, or a
                    # foot lifted without the thigh's swing (it comes down again), at terminal
                    # stance (the knee near extension for the landing)
                    hold = (self.stance if self._took_load and not no_thigh_swing
                            else self.terminal) - 1e-9
                    if frac > hold:
                        frac = hold
                        flags |= STANCE_HELD
                self._frac = frac
            if frac >= 1.0:
                frac = 1.0 - 1e-9
                flags |= PHASE_OVERRUN
        pos = frac * self.n_phases
        phase = int(pos)
        tau = pos - phase
        p = None
        if pressures is not None:
            i, c = self.ipsi, self.contra
            p = (pressures[i[0]], pressures[i[1]], pressures[c[0]], pressures[c[1]])
        if self._first_swing and portion == Portion.STA:
            # the PRM names the walk once the other foot strikes; the first step is the
            # walk's beginning (BTW) already
            portion = Portion.BTW
        a, m, f = self.table.evaluate(portion, phase, tau, cad, p, self.mode)
        g = self._gain
        if (g != 1.0 and frac >= self.stance and a > self._floor_ref
                and (portion == Portion.CTW or portion == Portion.ECW)):
            # swing floor: the flexion above the toe-off angle scaled (continuous at toe-off
            # and once the knee is back below that angle for the landing); in level walking,
            # straight or in a curve (ECW plays the level-walking curve: the same knee)
            a = self._floor_ref + g * (a - self._floor_ref)
        return TGOutput(a, m, phase, frac, flags | f, cad)


def generate_batch(table: CompiledTable, sampling_rate_hz: float, portion: np.ndarray,
                   heel_strike_prosthetic: np.ndarray, cadence: np.ndarray,
                   pressures: np.ndarray | None = None, prosthetic_side: str = "right",
                   mode: str = "time",
                   contact: np.ndarray | None = None,
                   load_prosthetic: np.ndarray | None = None,
                   config: TGConfig | None = None,
                   thigh_rate_rad_s: np.ndarray | None = None,
                   toe_off_prosthetic: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The TG over whole arrays (a loop over :meth:`TrajectoryGenerator.step`); ``contact``
    (n, 2): prosthetic foot, other foot; ``load_prosthetic`` (n,); ``thigh_rate_rad_s`` (n,)
    the thigh gyro (rad/s); ``toe_off_prosthetic`` (n,) the PRM's toe-off events (read by
    ``[timing] mode = "user_split"`` without contacts). Gate and timing from ``config``
    (default: the packaged ``tg.toml``)."""
    tg = TrajectoryGenerator.from_config(table, sampling_rate_hz, prosthetic_side, mode, config)
    n = portion.shape[0]
    out: dict[str, np.ndarray] = {
           "knee_angle_deg": np.empty(n), "knee_moment_nm_per_kg": np.empty(n),
           "phase": np.empty(n, dtype=np.int16), "cycle_fraction": np.empty(n),
           "flags": np.empty(n, dtype=np.int32)}
    por = portion.tolist()
    hs = heel_strike_prosthetic.tolist()
    cad = cadence.tolist()
    pr = pressures.tolist() if pressures is not None else None
    ct = contact.tolist() if contact is not None else None
    ld = load_prosthetic.tolist() if load_prosthetic is not None else None
    th = thigh_rate_rad_s.tolist() if thigh_rate_rad_s is not None else None
    to = toe_off_prosthetic.tolist() if toe_off_prosthetic is not None else None
    nan = math.nan
    for k in range(n):
        o = tg.step(por[k], hs[k], cad[k], None if pr is None else pr[k],
                    None if ct is None else (bool(ct[k][0]), bool(ct[k][1])),
                    None if ld is None else float(ld[k]), nan if th is None else float(th[k]),
                    False if to is None else bool(to[k]))
        out["knee_angle_deg"][k] = o.knee_angle_deg
        out["knee_moment_nm_per_kg"][k] = o.knee_moment_nm_per_kg
        out["phase"][k] = o.phase
        out["cycle_fraction"][k] = o.cycle_fraction
        out["flags"][k] = o.flags
    return out
