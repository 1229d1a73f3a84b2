"""The Table 16 events of the PRM (block 124's inputs), written once for both faces.

:func:`event_mask` is the kernel: from one frame's signals (ints, floats and bools; the
streaming :class:`~kneectl.recognition.prm.streaming.PhaseRecognizer`) or from whole arrays
of them (:func:`~kneectl.recognition.prm.batch.recognize_batch`) it returns the event mask
(bit ``EVENT_BIT[name]`` set when the event holds). Every condition is an expression that
means the same on a float and on an array (``&`` rather than ``and``, ``b * cond`` rather
than ``if``), so both faces run the same comparisons on the same values.

What the two faces compute differently is only the *state* the events read, each in its own
way: the frames since a foot's last heel strike, since the last fast sound-shank swing, the
contact detectors' segment lengths, and the values held from the last strike or contact
onset. The streaming face keeps them frame by frame; the batch face derives them with running
maxima and searches (:mod:`.batch`). ``tests/test_prm.py`` asserts that both give the same
masks, bit for bit, on real recordings.

Notes
-----
Level events (FR_LOW, FR_HIGH, SUM_BIN) use the normalized pressures: the filter's lag
(~0.1 s) would make them disagree with the strikes they are combined with. An auxiliary
channel that is absent is ``None`` (batch) or NaN (streaming; every comparison with NaN is
false, which leaves its events unset, as for an absent channel).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from kneectl.recognition.prm.plan import Plan
from kneectl.sensing.preprocess import FR_BIN

# a frame's value (int, float, bool) or an array of them: the kernel is elementwise
Value = Any


class AuxInputs(NamedTuple):
    """Auxiliary channels of a frame (or of arrays of frames) and what derives from them.

    Angular rates in rad/s, their derivatives in rad/s^2, the knee angle in rad; ``None`` for
    a channel the recording lacks (batch), NaN (streaming). ``frames_since_btw``: frames since
    the sound shank last turned faster than ``btw_swing_speed_rad_s``.
    """

    gyro_leg: Value
    dgyro_leg: Value
    gyro_prost: Value
    dgyro_prost: Value
    frames_since_btw: Value
    knee: Value
    dknee: Value
    yaw: Value


class LatchedInputs(NamedTuple):
    """Values held from the last prosthetic heel strike and the last foot-contact onsets.

    ``knee_at_strike`` (rad) and ``d1_heel_at_strike`` (the prosthetic heel's filtered first
    derivative, 1/s) are NaN before the first strike (and the knee when there is no knee
    channel); ``forefoot_first`` per foot (left, right): the MP loaded more than the heel at
    the last contact onset (False before the first).
    """

    knee_at_strike: Value
    d1_heel_at_strike: Value
    forefoot_first: tuple[Value, Value]
    thigh_max_since_strike: Value = None
    """The prosthetic thigh's largest angle (rad, flexion from vertical) from the last
    prosthetic strike over the thigh window after it (``stair_thigh_window_s``), then held: the
    thigh at the foot strike of the normative data, robust to a strike detected before the
    foot's landing (on a stair, its heel meeting the riser); None without the ``thigh_angle``
    channel (batch), NaN before the first strike."""


def event_mask(plan: Plan, codes: Sequence[Value], sta_bin: Value, f: Sequence[Value],
               frames_since_strike: Sequence[Value], contact: Sequence[Value],
               frames_in_segment: Sequence[Value], last_swing_leg: Value,
               aux: AuxInputs | None = None, latched: LatchedInputs | None = None) -> Value:
    """The Table 16 event mask of a frame (an int) or of arrays of frames (an int64 array).

    Parameters
    ----------
    plan : Plan
    codes : 4 ints or int arrays
        Binary event codes of f_r1..f_r4 (:mod:`kneectl.sensing.preprocess`).
    sta_bin : bool or bool array
    f : 4 floats or arrays
        Normalized pressures (fraction of the standing total).
    frames_since_strike : per foot (left, right)
        Frames since the foot's last accepted heel strike (a huge number before the first).
    contact, frames_in_segment : per foot (left, right)
        The foot's contact state and its contact detector's frames since the last rise/fall.
    last_swing_leg : int or int array
        Frames of the sound heel's last completed swing (0 before the first).
    aux : AuxInputs, optional
        Auxiliary channels; ``None`` when the recording has none.
    latched : LatchedInputs, optional
        ``None`` when neither auxiliary channels nor MP sensors are present (no latched
        events then).
    """
    sw_window, env_heel, env_mp, zv_fr, still, swing_min, swing_max, b_sta, b_typical = (
        plan.level_consts)
    m = b_sta * sta_bin | b_typical * ((swing_min <= last_swing_leg)
                                       & (last_swing_leg <= swing_max))
    for (side, jh, jm, b_swing, b_bin_h, b_bin_m, b_low_h, b_high_h, b_low_m, b_high_m, b_sum,
         b_still) in plan.side_consts:
        fh = f[jh]
        fm = f[jm]
        # FR_BIN is bit 0 of a code (value 1): ``code & FR_BIN`` is 0 or 1; FR_LOW and FR_HIGH
        # are complementary: one of the two bits, chosen by ``f < envelope``
        m = (m | b_swing * (frames_since_strike[side] <= sw_window)
             | b_bin_h * (codes[jh] & FR_BIN) | b_bin_m * (codes[jm] & FR_BIN)
             | b_high_h + (b_low_h - b_high_h) * (fh < env_heel)
             | b_high_m + (b_low_m - b_high_m) * (fm < env_mp)
             | b_sum * ((fh + fm) / 2.0 >= zv_fr)
             | b_still * (contact[side] & (frames_in_segment[side] >= still)))
    if aux is not None:
        m = m | _aux_events(plan, aux)
    if latched is not None:
        ks, d1s, (ff_left, ff_right), ts = latched
        (b_flexed, b_mid, b_extended, b_fast, b_ff_left, b_ff_right, b_thigh,
         b_thigh_low) = plan.latched_bits
        stair, ramp, extended, fast, stair_thigh = plan.latched_consts
        m = (m | b_fast * (d1s >= fast) | b_ff_left * ff_left | b_ff_right * ff_right)
        if ts is not None:
            done = frames_since_strike[plan.prost] > plan.thigh_window
            m = m | b_thigh * (ts >= stair_thigh) | b_thigh_low * (done & (ts < stair_thigh))
        if ks is not None:
            m = (m | b_flexed * (ks >= stair) | b_mid * ((ks < stair) & (ks >= ramp))
                 | b_extended * (ks <= extended))
    return m


def _aux_events(plan: Plan, a: AuxInputs) -> Value:
    p = plan.config.portion
    b = plan.bits
    m: Value = 0
    for g, dg, (b_static, b_pos) in ((a.gyro_leg, a.dgyro_leg, plan.gyro_bits[0]),
                                     (a.gyro_prost, a.dgyro_prost, plan.gyro_bits[1])):
        if g is not None:
            m = (m | b_static * ((abs(g) <= p.zero_speed_rad_s) & (abs(dg) <= p.zero_accel_rad_s2))
                 | b_pos * (g > 0.0))
    if a.frames_since_btw is not None:
        m = m | b["BTW_SWING"] * (a.frames_since_btw <= plan.btw_window)
    kn = a.knee
    if kn is not None:
        below = kn <= p.sta_knee_rad  # not "above" negated: a NaN knee sets neither
        m = (m | b["PKA_SDW"] * (kn > p.sta_knee_rad)
             | (b["PKA_ETW"] | b["PKA_STA"]) * below
             | b["PKA_SIT"] * (kn > p.sit_knee_rad)
             | b["PKA_SUP_RAMP"] * ((kn == kn) & (-a.dknee >= p.sup_ramp_rad_s)))
    if a.yaw is not None:
        m = m | b["TURNING"] * (abs(a.yaw) >= p.turn_rate_rad_s)
    return m
