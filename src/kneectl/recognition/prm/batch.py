"""The batch face of the PRM: :func:`recognize_batch`, the algorithm over whole arrays.

The kernels shared with the streaming face are called on arrays here: normalization
(:func:`~kneectl.sensing.calibration.normalize_pressures`), the phase word
(:func:`~kneectl.recognition.phase.phase_word`), the Table 16 events
(:func:`~kneectl.recognition.prm.events.event_mask`), the sensor state machines
(:meth:`~kneectl.recognition.states.SensorStateMachine.run`) and the portion state machine
(:meth:`~kneectl.recognition.portion.PortionStateMachine.run`).

Notes
-----
Separate batch implementations are kept where they are measurably needed: the pre-processor's
filters and binary formatting run as one compiled pass
(:func:`~kneectl.sensing.preprocess.preprocess_batch`, numba; ``scipy.signal.lfilter`` per filter
without it), the contact detectors as a numba loop
(:func:`~kneectl.recognition.gait_events.detect_contacts`), the portion machine as a numba loop
(:meth:`~kneectl.recognition.portion.PortionStateMachine.run`), and the state the events read
(frames since a strike, values held since one) is derived with running maxima instead of
frame by frame. Frame by frame in Python the PRM costs about
10 us per frame (``bench/bench_prm.py``: some 0.1 M frames/s), against millions per second for
this face, which ``kneectl validate`` and ``kneectl evaluate`` need over every recording of
``../shared/data``. ``tests/test_prm.py`` asserts that both faces give identical outputs and
event masks, bit for bit, on real recordings.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from kneectl.recognition._fastpath import hold_kernel
from kneectl.recognition.config import PRMConfig
from kneectl.recognition.gait_events import CadenceEstimator, ContactEvents, detect_contacts
from kneectl.recognition.phase import encode_phase_batch
from kneectl.recognition.portion import (
    AvailabilityReport,
    PortionStateMachine,
    PortionTable,
)
from kneectl.recognition.prm.events import AuxInputs, LatchedInputs, event_mask
from kneectl.recognition.prm.plan import LEFT, RIGHT, Plan
from kneectl.recognition.states import SensorStateMachine, SensorStateTables
from kneectl.sensing.calibration import Calibration, normalize_pressures
from kneectl.sensing.filters import filter_batch
from kneectl.sensing.preprocess import BatchFeatures, preprocess_batch
from kneectl.sensing.recording import FloatArray, hold_nonfinite


class BatchRecognition(NamedTuple):
    """:class:`Recognition` over a whole recording (arrays with one row per frame)."""

    f: FloatArray
    f_filtered: FloatArray
    states: np.ndarray
    phase: np.ndarray
    portion: np.ndarray
    heel_strike: np.ndarray
    toe_off: np.ndarray
    contact: np.ndarray
    cadence_steps_per_min: FloatArray
    event_masks: np.ndarray



def _accepted_strikes(heel_rises: np.ndarray, foot_falls: np.ndarray,
                      swung_at_start: bool, unloaded: np.ndarray) -> np.ndarray:
    """Heel rises preceded by a foot toe-off since the previous heel rise, with a frame since
    that toe-off (before the rise) where the foot was unloaded (``unloaded``, per frame: it
    carried at most ``swing_max_share`` of the two feet's load; see ``step``)."""
    if heel_rises.size == 0:
        return heel_rises
    prev = np.concatenate(([0], heel_rises[:-1]))
    # number of foot falls in [prev, rise): falls at the previous rise's frame count
    first = np.searchsorted(foot_falls, prev, side="left")
    n_falls = np.searchsorted(foot_falls, heel_rises, side="left") - first
    ok = n_falls > 0
    # the swing began at the first of those falls (frame 0 for a foot in the air at the
    # start); the sentinel 0 stands for no fall at all, where the rise is rejected anyway
    start = np.concatenate((foot_falls, [0]))[first]
    if swung_at_start:
        start[0] = 0
        ok[0] = True
    counts = np.concatenate(([0], np.cumsum(unloaded, dtype=np.int64)))
    ok &= counts[heel_rises] - counts[start] > 0
    return heel_rises[ok]


def _latest(n: int, frames: np.ndarray) -> np.ndarray:
    """Per frame, the index into ``frames`` (sorted, in [0, n)) of the last one at or before
    it (of equal ones the last), -1 before the first: a running maximum, O(n)."""
    frames = np.asarray(frames, dtype=np.int64)
    last_of_equal = np.r_[frames[1:] != frames[:-1], True]
    mark = np.zeros(n, dtype=np.int64)
    mark[frames[last_of_equal]] = np.flatnonzero(last_of_equal) + 1
    return np.asarray(np.maximum.accumulate(mark) - 1, dtype=np.int64)


def _held(n: int, frames: np.ndarray, values: np.ndarray, fill: Any,
          compiled: bool = True) -> np.ndarray:
    """Value decided at each of ``frames`` (sorted, in [0, n)), held until the next one
    (``fill`` before); ``compiled``: by :func:`~kneectl.recognition._fastpath.hold_kernel`
    when numba is installed (the same values)."""
    out = np.full(n, fill, dtype=np.asarray(values).dtype if frames.size else None)
    if frames.size == 0:
        return out
    kernel = hold_kernel() if compiled else None
    if kernel is not None:
        kernel(np.ascontiguousarray(frames, dtype=np.int64), np.ascontiguousarray(values), out)
        return out
    pos = _latest(n, frames)
    ok = pos >= 0
    out[ok] = values[pos[ok]]
    return out


def _thigh_max_since_strike(thigh: FloatArray, strikes: np.ndarray, window: int) -> FloatArray:
    """Per frame, the prosthetic thigh's largest angle from the last prosthetic strike over the
    ``window`` frames after it (``np.fmax``: NaN samples skipped), held until the next strike;
    NaN before the first (the streaming face's running value)."""
    n = thigh.shape[0]
    out = np.full(n, np.nan)
    for i, s in enumerate(strikes.tolist()):
        stop = int(strikes[i + 1]) if i + 1 < strikes.size else n
        w = min(s + window + 1, stop)
        seg = np.fmax.accumulate(thigh[s:w])
        out[s:w] = seg
        out[w:stop] = seg[-1]
    return out


def _frames_in_segment(n: int, rises: np.ndarray, falls: np.ndarray) -> np.ndarray:
    """ContactDetector.frames_in_segment after each frame."""
    ev = np.concatenate((rises, falls)).astype(np.int64)
    if ev.size == 0:  # no event (a foot never on a plate): counting from the first frame
        return np.arange(n)
    mark = np.zeros(n, dtype=np.int64)  # 0 before the first event: counting from frame 0
    mark[ev] = ev
    return np.arange(n) - np.maximum.accumulate(mark)


def _held_finite(raw: FloatArray, zero: Sequence[float]) -> FloatArray:
    """Each non-finite raw sample (NaN, +-inf) replaced by its sensor's last finite one, its
    calibrated zero before any: the streaming face's hold (``PhaseRecognizer.begin``), which
    keeps a non-finite sample from poisoning the recursive filters."""
    if np.isfinite(raw).all():
        return raw
    out = raw.copy()
    for j in range(raw.shape[1]):
        col = np.concatenate(([float(zero[j])], raw[:, j]))  # the zero: held before any
        hold_nonfinite(col)
        out[:, j] = col[1:]
    return out


def _aux_derivative(plan: Plan, v: FloatArray) -> FloatArray:
    prev = np.empty_like(v)
    prev[0] = v[0]
    prev[1:] = v[:-1]
    return filter_batch(plan.dcoef, (v - prev) * plan.fs)


def recognize_batch(config: PRMConfig, calibration: Calibration, sampling_rate_hz: float,
                    raw: FloatArray, available: tuple[bool, bool, bool, bool] = (True,) * 4,
                    aux: dict[str, FloatArray] | None = None,
                    states: SensorStateTables | None = None,
                    portions: PortionTable | None = None,
                    ) -> tuple[BatchRecognition, AvailabilityReport]:
    """Batch face of the PRM: the algorithm of :class:`PhaseRecognizer` over whole arrays.

    Parameters
    ----------
    raw : ndarray, shape (n, 4)
        Raw localized pressures f_r1..f_r4 (sensor units).
    aux : dict of str to ndarray, optional
        Auxiliary channels (rad/s, rad), each of shape (n,), without NaN.

    Returns
    -------
    result : BatchRecognition
    report : AvailabilityReport
    """
    aux = aux or {}
    plan = Plan(config, calibration, sampling_rate_hz, available, frozenset(aux), states,
                 portions)
    n = raw.shape[0]
    r = _held_finite(np.asarray(raw, dtype=np.float64), calibration.zero)
    cols = normalize_pressures(r[:, 0], r[:, 1], r[:, 2], r[:, 3], calibration.zero,
                               calibration.weight, available)
    x = np.empty((n, 4))
    for j in range(4):
        x[:, j] = cols[j]
    feats = preprocess_batch(config.preprocess, plan.fs, x)
    st = np.full((n, 4), -1, dtype=np.int8)
    for j in range(4):
        if available[j]:
            st[:, j] = SensorStateMachine(plan.state_rules[j % 2]).run(feats.codes[:, j])
    phase = encode_phase_batch(st) if plan.all_sensors else np.zeros(n, dtype=np.int64)
    gp = config.gait_events
    hs = np.zeros((n, 2), dtype=bool)
    to = np.zeros((n, 2), dtype=bool)
    contact = np.zeros((n, 2), dtype=bool)
    seg = np.zeros((n, 2), dtype=np.int64)
    heel_events = []
    foot_rises = []
    strikes_by_side = []
    loads = (x[:, 0] + x[:, 1], x[:, 2] + x[:, 3])
    share_cap = gp.swing_max_share * (np.maximum(loads[0], 0.0) + np.maximum(loads[1], 0.0))
    for side in (LEFT, RIGHT):
        he = detect_contacts(gp, plan.fs, x[:, 2 * side])
        heel_events.append(he)
        if available[2 * side + 1]:
            fe = detect_contacts(gp, plan.fs, loads[side])
            foot_rises.append(fe.rises)
            strikes = _accepted_strikes(he.rises, fe.falls, not (n and bool(fe.contact[0])),
                                        np.maximum(loads[side], 0.0) <= share_cap)
        else:
            fe = he
            foot_rises.append(np.array([], dtype=np.int64))
            strikes = he.rises
        strikes_by_side.append(strikes)
        hs[strikes, side] = True
        to[fe.falls, side] = True
        contact[:, side] = fe.contact
        seg[:, side] = _frames_in_segment(n, fe.rises, fe.falls)
    # cadence (Equation 5), updated at each strike in frame order, left before right
    cad = CadenceEstimator(plan.fs)
    cadence = np.full(n, np.nan)
    strike_list = sorted([(int(k), LEFT) for k in strikes_by_side[LEFT]]
                         + [(int(k), RIGHT) for k in strikes_by_side[RIGHT]])
    frames_c = []
    values_c = []
    for k, side in strike_list:
        frames_c.append(k)
        values_c.append(cad.heel_strike(k, side))
    if frames_c:
        cadence = _held(n, np.asarray(frames_c), np.asarray(values_c, dtype=np.float64),
                        np.nan)
    masks = _event_masks_batch(plan, feats, x, hs, contact, seg, heel_events, foot_rises, aux, n)
    sm = PortionStateMachine(plan.rules, plan.initial_portion)
    portion = sm.run(masks)
    return BatchRecognition(x, feats.f, st, phase, portion, hs, to, contact, cadence,
                            masks), plan.report


def _event_masks_batch(plan: Plan, feats: BatchFeatures, x: FloatArray, hs: np.ndarray,
                       contact: np.ndarray, seg: np.ndarray, heel_events: Sequence[ContactEvents],
                       foot_rises: list[np.ndarray], aux: dict[str, FloatArray],
                       n: int) -> np.ndarray:
    """The event kernel :func:`~kneectl.recognition.prm.events.event_mask` on whole arrays.

    What the streaming face keeps frame by frame (frames since an event, values held since
    one) is derived here with running maxima and searches.
    """
    p = plan.config.portion
    idx = np.arange(n)
    since = [idx - np.maximum.accumulate(np.where(hs[:, side], idx, -(10**12)))
             for side in (LEFT, RIGHT)]
    # the sound heel's last completed swing: its length at each rise, held (0 before the first)
    he_leg = heel_events[plan.leg]
    rises = he_leg.rises
    last_swing = np.zeros(n, dtype=np.int64)
    if rises.size:
        ev = np.sort(np.concatenate((rises, he_leg.falls)))
        pos = np.searchsorted(ev, rises, side="left") - 1
        prev = np.where(pos >= 0, ev[np.maximum(pos, 0)], 0)
        last_swing = _held(n, rises, rises - prev, 0)
    aux_in = None
    if plan.has_aux:
        g_leg = aux.get("gyro_shank_sound")
        g_prost = aux.get("gyro_thigh_prosthetic")
        knee = aux.get("knee_angle")
        since_btw = None
        if g_leg is not None:
            hit = np.abs(g_leg) >= p.btw_swing_speed_rad_s
            since_btw = idx - np.maximum.accumulate(np.where(hit, idx, -(10**12)))
        aux_in = AuxInputs(g_leg, None if g_leg is None else _aux_derivative(plan, g_leg),
                           g_prost, None if g_prost is None else _aux_derivative(plan, g_prost),
                           since_btw, knee, None if knee is None else _aux_derivative(plan, knee),
                           aux.get("gyro_yaw_pelvis"))
    latched = None
    if plan.has_aux or plan.has_mp:
        strikes = np.flatnonzero(hs[:, plan.prost])
        kn = aux.get("knee_angle")
        th = aux.get("thigh_angle")
        ff = []
        for side in (LEFT, RIGHT):
            fr = foot_rises[side]
            fr = fr[fr > 0]
            ff.append(_held(n, fr, x[fr, 2 * side + 1] > x[fr, 2 * side], False))
        latched = LatchedInputs(
            None if kn is None else _held(n, strikes, kn[strikes], np.nan),
            _held(n, strikes, feats.d1[strikes, 2 * plan.prost], np.nan), (ff[0], ff[1]),
            None if th is None else _thigh_max_since_strike(th, strikes, plan.thigh_window))
    codes = feats.codes
    mask = event_mask(plan, [codes[:, j] for j in range(4)], feats.sta_bin,
                      [x[:, j] for j in range(4)], since, [contact[:, 0], contact[:, 1]],
                      [seg[:, 0], seg[:, 1]], last_swing, aux_in, latched)
    return np.asarray(mask, dtype=np.int64)
