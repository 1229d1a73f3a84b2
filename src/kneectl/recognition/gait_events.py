"""Heel strikes, toe-offs and cadence, detected causally frame by frame (patent Equations 5-6).

Equation 6 of the patent declares a heel strike when the heel pressure rises by more than a
fixed ``THRESHOLD_HEEL_LOADING`` between two frames. Real insoles drift, go negative and differ
in range from person to person, so kneectl's :class:`ContactDetector` makes that threshold
adaptive (``method = "adaptive"``, the default):

* during a swing it tracks the running minimum ``m`` of the signal and declares a **rise**
  (heel strike) at the first frame where ``s[k] >= m + rise_fraction * R`` and the signal rose
  steeply, ``s[k] - s[k - L] >= slope_fraction * R`` over ``L = slope_window_s`` (Equation 6's
  frame-to-frame rise, scaled to the person's range), once the swing has lasted
  ``min_swing_s``; the slope test rejects the slow creep of a drifting or lightly brushing
  sensor;
* during a contact it tracks the running maximum ``M`` and declares a **fall** (toe-off) at the
  first frame where ``s[k] <= M - fall_fraction * min(R, M - m_last)``, once the contact has
  lasted ``min_contact_s`` (a weaker step than the last is judged on its own height);
* ``R`` is the foot's loading range ``M_last - m_last`` of the previous contact and swing (never
  below ``min_range``), so it follows each person's and each sensor's own scale and drift.

``method = "patent_eq6"`` applies Equation 6 literally: a rise when
``s[k] - s[k-1] > threshold_heel_loading`` (and a fall when the signal drops below
``zero_level``).

Detection is causal: an event is reported at the frame where it is decided, and its latency is
part of every timing error reported in ``docs/validation.md``. The batch form
:func:`detect_contacts` runs the streaming step over a whole signal, or its compiled fast path
(numba, when installed); a test checks them against each other on real recordings.
:class:`AdaptiveContactDetection` is the same detector as a gaitmap-style algorithm object.

Cadence (Equation 5): ``x = 60 f_s / (s_heel[k] - s_heel[k-1])`` steps/min from the frames
between two successive heel strikes of alternating feet (two steps when the same foot strikes
twice in a row), per frame in :class:`CadenceEstimator`; a recording's cadence
(:func:`cadence_steps_per_min`) keeps only steady step intervals (turns and stops left out).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field

from kneectl._config import StrictModel
from kneectl.sensing.recording import FloatArray


class ContactParams(StrictModel):
    """Parameters of :class:`ContactDetector` (normalized pressure units, seconds)."""

    method: Literal["adaptive", "patent_eq6"] = "adaptive"
    rise_fraction: float = Field(default=0.08, ge=0.0, le=1.0)
    fall_fraction: float = Field(default=0.85, ge=0.0, le=1.0)
    initial_range: float = Field(default=0.2, gt=0.0)
    min_range: float = Field(default=0.05, gt=0.0)
    contact_level: float = Field(default=0.05, ge=0.0)
    min_swing_s: float = Field(default=0.25, ge=0.0, le=5.0)
    min_contact_s: float = Field(default=0.12, ge=0.0, le=5.0)
    slope_fraction: float = Field(default=0.02, ge=0.0, le=1.0)
    slope_window_s: float = Field(default=0.01, ge=0.0, le=1.0)
    rate_fraction: float = Field(default=0.0, ge=0.0, le=1.0)
    rate_window_s: float = Field(default=0.1, gt=0.0, le=1.0)
    rate_history: int = Field(default=4, ge=1, le=16)
    relax_swing_s: float = Field(default=1.2, ge=0.0)
    threshold_heel_loading: float = Field(default=0.01, ge=0.0)
    zero_level: float = Field(default=0.02, ge=0.0)
    swing_max_share: float = Field(default=0.25, ge=0.0, le=1.0)
    """The PRM's strike rule (not the detector's): a heel rise ends a swing, and is a heel
    strike, only if the foot carried at most this share of the two feet's load at some frame
    since its toe-off (see :mod:`kneectl.recognition.prm`)."""


class ContactDetector:
    """Streaming rise/fall (contact) detector on one foot's loading signal.

    Parameters
    ----------
    params : ContactParams
    sampling_rate_hz : float

    Attributes
    ----------
    in_contact : bool
        Current contact state.
    frames_in_segment : int
        Frames since the last rise or fall.
    last_swing_frames : int
        Duration of the last completed swing (frames), 0 before the first one.
    loading_rate : float
        The foot's typical loading rate: the smallest of the last ``rate_history`` contacts'
        largest rise over ``slope_window_s`` within ``rate_window_s`` of the strike
        (normalized units per window), 0 before the first contact.

    Notes
    -----
    The state has a fixed size (a ring of ``slope_window_s`` samples and one of
    ``rate_history`` loading rates): O(1) work and no allocation per frame.
    """

    __slots__ = ("rise", "fall", "min_range", "min_swing", "min_contact", "eq6", "thr6", "zero6",
                 "in_contact", "run_min", "run_max", "ref_low", "ref_high", "range",
                 "frames_in_segment", "last_swing_frames", "prev", "_p", "_first", "slope",
                 "lag", "_ring", "_pos", "rate", "rate_window", "relax", "_rates", "_n_rates",
                 "_rate_pos", "loading_rate", "peak_rate", "thr_slope", "thr_rate")

    def __init__(self, params: ContactParams, sampling_rate_hz: float) -> None:
        self._p = params
        self.rise = params.rise_fraction
        self.fall = params.fall_fraction
        self.min_range = params.min_range
        self.min_swing = max(1, int(round(params.min_swing_s * sampling_rate_hz)))
        self.min_contact = max(1, int(round(params.min_contact_s * sampling_rate_hz)))
        self.eq6 = params.method == "patent_eq6"
        self.thr6 = params.threshold_heel_loading
        self.zero6 = params.zero_level
        self.slope = params.slope_fraction
        self.lag = max(1, int(round(params.slope_window_s * sampling_rate_hz)))
        self.rate = params.rate_fraction
        # the loading rate is measured before any toe-off can end the contact
        self.rate_window = min(self.min_contact,
                               max(1, int(round(params.rate_window_s * sampling_rate_hz))))
        self.relax = max(self.min_swing, int(round(params.relax_swing_s * sampling_rate_hz)))
        self._ring = [0.0] * self.lag
        self._rates = [0.0] * params.rate_history
        self.reset()

    def reset(self) -> None:
        self._first = True
        self.in_contact = False
        self.run_min = self.run_max = self.ref_low = self.ref_high = self.prev = 0.0
        self.range = self._p.initial_range
        self.frames_in_segment = 0
        self.last_swing_frames = 0
        self._pos = 0
        self._n_rates = 0
        self._rate_pos = 0
        self.loading_rate = 0.0
        self.peak_rate = 0.0
        self.thr_slope = self.thr_rate = self.slope * self.range

    def _thresholds(self) -> None:
        # the rise's steepness test: a share of the range and a share of the typical loading
        # rate (the latter waived after ``relax`` frames of swing, so that a gait that becomes
        # softer cannot lock the detector out)
        self.thr_slope = self.slope * self.range
        r = self.rate * self.loading_rate
        self.thr_rate = r if r > self.thr_slope else self.thr_slope

    def step(self, s: float) -> int:
        """Push one sample; returns +1 on a rise (strike), -1 on a fall (toe-off), else 0."""
        if self._first:
            self._first = False
            self.in_contact = s >= self._p.contact_level
            self.run_min = self.run_max = self.prev = s
            # Until a stride has been seen, the floor is the calibrated zero (0 in normalized
            # units) and the loading range is ``initial_range``.
            self.ref_low = 0.0
            self.ref_high = self._p.initial_range
            for i in range(self.lag):
                self._ring[i] = s
            return 0
        # s_lag = s[k - lag] (held at s[0] at the start), from a fixed-size ring buffer.
        ring = self._ring
        pos = self._pos
        s_lag = ring[pos]
        ring[pos] = s
        pos += 1
        self._pos = pos if pos < self.lag else 0
        self.frames_in_segment = fr = self.frames_in_segment + 1
        event = 0
        if self.eq6:
            if not self.in_contact:
                if fr >= self.min_swing and s - self.prev > self.thr6:
                    event = 1
            elif fr >= self.min_contact and s < self.zero6:
                event = -1
        elif not self.in_contact:
            run_min = self.run_min
            if s < run_min:
                self.run_min = run_min = s
            if (fr >= self.min_swing and s >= run_min + self.rise * self.range
                    and s - s_lag >= (self.thr_rate if fr < self.relax else self.thr_slope)):
                event = 1
        else:
            run_max = self.run_max
            if s > run_max:
                self.run_max = run_max = s
            if fr < self.rate_window and s - s_lag > self.peak_rate:
                self.peak_rate = s - s_lag
            if fr >= self.min_contact:
                # The fall is measured against this contact's own height above the last swing
                # floor when that is smaller than the last stride's range (a weaker step):
                # rng = min(range, max(run_max - ref_low, min_range)), written out as the
                # builtins evaluate it (a call each costs more than the comparison)
                h = run_max - self.ref_low
                mr = self.min_range
                h = mr if mr > h else h
                rg = self.range
                rng = h if h < rg else rg
                if s <= run_max - self.fall * rng:
                    event = -1
        self.prev = s
        if event == 0:
            return 0
        if event == 1:
            self.ref_low = self.run_min
            self.range = max(self.ref_high - self.ref_low, self.min_range)
            self.in_contact = True
            self.last_swing_frames = self.frames_in_segment
            self.frames_in_segment = 0
            self.run_max = s
            self.peak_rate = s - s_lag
        elif event == -1:
            self.ref_high = self.run_max
            self.range = max(self.ref_high - self.ref_low, self.min_range)
            self.in_contact = False
            self.frames_in_segment = 0
            self.run_min = s
            if not self.eq6:
                self._push_rate(self.peak_rate)
            self._thresholds()
        return event

    def _push_rate(self, r: float) -> None:
        rates = self._rates
        rates[self._rate_pos] = r
        self._rate_pos = (self._rate_pos + 1) % len(rates)
        if self._n_rates < len(rates):
            self._n_rates += 1
        m = rates[0]
        for i in range(1, self._n_rates):
            if rates[i] < m:
                m = rates[i]
        self.loading_rate = m


class ContactEvents(NamedTuple):
    """Batch result of :func:`detect_contacts`: frame indices and the per-frame contact state."""

    rises: np.ndarray
    falls: np.ndarray
    contact: np.ndarray


def detect_contacts(params: ContactParams, sampling_rate_hz: float, s: FloatArray,
                    fast: bool | None = None) -> ContactEvents:
    """Batch form of :class:`ContactDetector` over a whole signal (identical events).

    ``fast``: use the compiled kernel of :mod:`kneectl.recognition._fastpath` (numba) - None
    means "when numba is installed"; False runs :meth:`ContactDetector.step` sample by sample.

    Notes
    -----
    The compiled kernel is a fast path, kept because it is measurably needed: the batch PRM
    runs four detectors per frame and is benchmarked at > 2 M frames/s
    (``bench/bench_prm.py``); the compiled kernel runs at ~140 M samples/s, the streaming step
    in a Python loop at 2-4 M samples/s (loaded 2-core machine). It is the streaming step's
    arithmetic written once more for numba (no fast-math, so bit-identical);
    ``tests/test_gait_events.py`` compares both on real recordings. Without numba (an optional
    dependency of the ``analysis`` extra) the streaming step itself runs.
    """
    det = ContactDetector(params, sampling_rate_hz)  # derived parameters
    n = s.shape[0]
    if n == 0:
        empty = np.array([], dtype=np.int64)
        return ContactEvents(empty, empty, np.zeros(0, dtype=bool))
    sc = np.ascontiguousarray(s, dtype=np.float64)
    initial = bool(sc[0] >= params.contact_level)
    kernel = None
    if fast is not False:
        from kneectl.recognition._fastpath import contact_kernel

        kernel = contact_kernel()
        if kernel is None and fast:
            raise RuntimeError("the compiled fast path needs numba "
                               "(pip install 'kneectl[analysis]')")
    if kernel is not None:
        rbuf = np.empty(n, dtype=np.int64)
        fbuf = np.empty(n, dtype=np.int64)
        nr, nf = kernel(sc, det.eq6, det.rise, det.fall, det.min_range, det.min_swing,
                        det.min_contact, det.lag, det.slope, det.thr6, det.zero6,
                        params.contact_level, params.initial_range, det.rate,
                        det.rate_window, det.relax, np.zeros(params.rate_history), rbuf, fbuf)
        r = rbuf[:nr].copy()
        f = fbuf[:nf].copy()
    else:
        step = det.step
        ev = np.fromiter((step(v) for v in sc.tolist()), dtype=np.int64, count=n)
        r = np.flatnonzero(ev == 1)
        f = np.flatnonzero(ev == -1)
    return ContactEvents(r, f, contact_from_events(n, initial, r, f))


def contact_from_events(n: int, initial: bool, rises: np.ndarray, falls: np.ndarray) -> np.ndarray:
    """Per-frame contact state from rise/fall frames (state after each frame)."""
    # +1 at each rise, -1 at each fall (bincount: the counts np.add.at makes, ~10x faster)
    step = (np.bincount(np.asarray(rises, dtype=np.int64), minlength=n + 1)[:n + 1]
            - np.bincount(np.asarray(falls, dtype=np.int64), minlength=n + 1)[:n + 1])
    return np.asarray((np.cumsum(step[:n]) + int(initial)) > 0, dtype=bool)


MIN_STEP_S = 0.2
"""The shortest step interval that is a step (300 steps/min; a sprint's are about 0.25 s): two
strikes closer than this are one contact seen twice (a glitch, a gap in a force plate)."""


def cadence_steps_per_min(t_left: FloatArray, t_right: FloatArray,
                          max_interval_s: float = 2.0,
                          steady_band: tuple[float, float] = (0.5, 1.5),
                          min_interval_s: float = MIN_STEP_S) -> tuple[float, int]:
    """Cadence of steady walking, as defined for kneectl summaries and reports.

    60 x (number of step intervals kept) / (their total duration). A step interval is the time
    between successive heel strikes of alternating feet; kept are those at least
    ``min_interval_s`` and at most ``max_interval_s`` long and within ``steady_band`` x the
    median of all such intervals of the record, so that the short steps and pivots of a turn
    and the long intervals of a stop do not count (each would add or remove a step without
    walking).

    Returns
    -------
    cadence : float
        Steps per minute (NaN when there is no valid interval).
    n_intervals : int
    """
    times = np.concatenate((np.asarray(t_left, float), np.asarray(t_right, float)))
    feet = np.concatenate((np.zeros(len(t_left), int), np.ones(len(t_right), int)))
    order = np.argsort(times, kind="stable")
    times, feet = times[order], feet[order]
    if times.size < 2:
        return float("nan"), 0
    dt = np.diff(times)
    ok = (feet[1:] != feet[:-1]) & (dt <= max_interval_s) & (dt >= min_interval_s)
    if not ok.any():
        return float("nan"), 0
    med = float(np.median(dt[ok]))
    ok &= (dt >= steady_band[0] * med) & (dt <= steady_band[1] * med)
    n = int(ok.sum())
    if n == 0:
        return float("nan"), 0
    return float(60.0 * n / dt[ok].sum()), n


class CadenceEstimator:
    """Streaming Equation 5: steps/min updated at each heel strike.

    Attributes
    ----------
    cadence_steps_per_min : float
        Latest estimate (NaN until two heel strikes are seen).
    """

    __slots__ = ("fs", "max_frames", "last_frame", "last_foot", "cadence_steps_per_min")

    def __init__(self, sampling_rate_hz: float, max_interval_s: float = 2.0) -> None:
        self.fs = sampling_rate_hz
        self.max_frames = max_interval_s * sampling_rate_hz
        self.reset()

    def reset(self) -> None:
        self.last_frame = -1
        self.last_foot = -1
        self.cadence_steps_per_min = float("nan")

    def heel_strike(self, frame: int, foot: int) -> float:
        if self.last_frame >= 0:
            frames = frame - self.last_frame
            steps = 1.0 if foot != self.last_foot else 2.0
            if 0 < frames <= self.max_frames * steps:
                self.cadence_steps_per_min = 60.0 * steps * self.fs / frames
        self.last_frame = frame
        self.last_foot = foot
        return self.cadence_steps_per_min


class AdaptiveContactDetection:
    """Heel strikes and toe-offs of one foot: the adaptive form of the patent's Equation 6.

    Parameters
    ----------
    params : ContactParams, optional
        Detector parameters (normalized pressure units, seconds); the defaults of
        :class:`ContactParams` when omitted (``method = "adaptive"``; ``"patent_eq6"`` gives the
        literal Equation 6).

    Attributes
    ----------
    rises_ : ndarray of int
        Frames of the rises (heel strikes when the signal is a heel pressure).
    falls_ : ndarray of int
        Frames of the falls (toe-offs).
    contact_ : ndarray of bool
        Contact state after each frame.
    rises_s_, falls_s_ : ndarray of float
        The same events in seconds from the first frame.

    Notes
    -----
    Causal: each event is reported at the frame where it is decided (see the module docstring
    for the rule). The swing's running minimum and the contact's running maximum set the
    thresholds as shares of the foot's own loading range, so that drifting, offset and
    differently scaled insoles need no per-person threshold. :meth:`detect` runs
    :func:`detect_contacts` (the streaming :class:`ContactDetector`, or its compiled fast path,
    bit-identical); the streaming detector is the one the run-time PRM steps.

    References
    ----------
    .. [1] Bédard S, Roy P-O. Control system and method for controlling an actuated
       prosthesis. US Patent 7,147,667 B2, Equation 6 (priority US provisional applications
       60/405,281, 60/424,261 and 60/453,556).
    .. [2] Hausdorff JM, Lertratanakul A, Cudkowicz ME, Peterson AL, Kaliton D, Goldberger AL.
       Dynamic markers of altered gait rhythm in amyotrophic lateral sclerosis. J Appl Physiol
       88:2045-2053 (2000). doi:10.1152/jappl.2000.88.6.2045 (the footswitch recordings the
       parameters were tuned on, PhysioNet gaitndd).

    Examples
    --------
    >>> import numpy as np
    >>> steps = np.tile(np.r_[np.zeros(60), np.ones(60)], 5)
    >>> AdaptiveContactDetection().detect(steps, 100.0).rises_.tolist()
    [60, 180, 300, 420, 540]
    """

    def __init__(self, params: ContactParams | None = None) -> None:
        self.params = params

    def detect(self, signal: FloatArray, sampling_rate_hz: float) -> AdaptiveContactDetection:
        """Find the rises and falls of ``signal`` (one foot's normalized loading)."""
        p = self.params if self.params is not None else ContactParams()
        ev = detect_contacts(p, sampling_rate_hz, np.asarray(signal, dtype=np.float64))
        self.rises_ = ev.rises
        self.falls_ = ev.falls
        self.contact_ = ev.contact
        self.rises_s_ = ev.rises / float(sampling_rate_hz)
        self.falls_s_ = ev.falls / float(sampling_rate_hz)
        return self


class StepCadence:
    """Cadence of steady walking from heel strikes (the patent's Equation 5, summarised).

    Parameters
    ----------
    max_interval_s : float
        Longest step interval kept (s); longer ones are stops.
    steady_band : tuple of 2 float
        Kept intervals lie within this band times the record's median step interval.

    Attributes
    ----------
    cadence_steps_per_min_ : float
        Cadence of the kept step intervals (steps/min; NaN when none is kept).
    n_intervals_ : int
        Number of step intervals kept.
    step_cadence_steps_per_min_ : ndarray of float
        Equation 5 at each heel strike after the first, in time order: ``60 / dt`` for a step
        between alternating feet, ``120 / dt`` when the same foot strikes twice (what the
        streaming :class:`CadenceEstimator` reports at that strike; NaN where it keeps its
        last value because the interval is longer than ``max_interval_s`` per step).

    Notes
    -----
    Equation 5 gives ``x = 60 f_s / (s_heel[k] - s_heel[k-1])`` steps/min from the frames
    between two heel strikes; :meth:`estimate` keeps the steps between alternating feet that
    are at most ``max_interval_s`` long and within ``steady_band`` of the median, so that the
    short steps of a turn and the long intervals of a stop do not count, and returns 60 x (the
    number kept) / (their total duration) (:func:`cadence_steps_per_min`).

    References
    ----------
    .. [1] Bédard S, Roy P-O. Control system and method for controlling an actuated
       prosthesis. US Patent 7,147,667 B2, Equation 5.

    Examples
    --------
    >>> StepCadence().estimate([0.0, 1.0, 2.0], [0.5, 1.5, 2.5]).cadence_steps_per_min_
    120.0
    """

    def __init__(self, max_interval_s: float = 2.0,
                 steady_band: tuple[float, float] = (0.5, 1.5)) -> None:
        self.max_interval_s = max_interval_s
        self.steady_band = steady_band

    def estimate(self, strikes_left_s: FloatArray | list[float],
                 strikes_right_s: FloatArray | list[float]) -> StepCadence:
        """Cadence from the heel-strike times (s) of the left and right feet."""
        tl = np.asarray(strikes_left_s, dtype=np.float64)
        tr = np.asarray(strikes_right_s, dtype=np.float64)
        self.cadence_steps_per_min_, self.n_intervals_ = cadence_steps_per_min(
            tl, tr, self.max_interval_s, self.steady_band)
        times = np.concatenate((tl, tr))
        feet = np.concatenate((np.zeros(tl.size, int), np.ones(tr.size, int)))
        order = np.argsort(times, kind="stable")
        times, feet = times[order], feet[order]
        dt = np.diff(times)
        steps = np.where(feet[1:] != feet[:-1], 1.0, 2.0)
        ok = (dt > 0) & (dt <= self.max_interval_s * steps)
        with np.errstate(divide="ignore"):
            self.step_cadence_steps_per_min_ = np.where(ok, 60.0 * steps / np.where(ok, dt, 1.0),
                                                        np.nan)
        return self
