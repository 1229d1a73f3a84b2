"""Zero and weight calibration (patent FIG. 16, 17) and the normalization of block 106.

The patent computes two calibration values before use: the **zero value** of each localized
pressure (sensors unloaded, FIG. 16) and the **weight value**, the total response of the four
sensors while the subject stands still for 10 s (FIG. 17). Block 106 then normalizes::

    f_rx_norm(k) = (f_rx_raw(k) - zero_x) / weight

so a quiet stance gives a four-sensor total of 1 (dimensionless, "fraction of the standing
total").

Recordings here rarely contain a calibration trial, so :func:`calibrate` looks for one:

* ``quiet_standing``: the longest span of at least ``min_quiet_s`` where both feet are loaded
  and the four-sensor total is steady; the weight value is its mean total.
* ``walking_mean`` (documented fallback, flagged in every summary): over whole strides the mean
  vertical force equals body weight, so the weight value is the mean four-sensor total over the
  recording. It is exact for the total foot force and approximate for the four localized sensors.

The zero value is taken as the 1st percentile of each sensor over the recording (each sensor is
unloaded during its foot's swing); a separate zero-calibration recording can be given instead.
``method = "quiet_standing"`` without a quiet span is an error, never a silent guess, and so are
a recording in which a foot never unloads (standing only: its least values are the standing
load, not the zero; :func:`unloaded_share`) and a sensor that never changes (dead or stuck).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
from pydantic import Field

from kneectl._config import StrictModel
from kneectl.errors import CalibrationError
from kneectl.sensing.recording import FloatArray, hold_where
from kneectl.sensing.side import SIDES


class CalibrationConfig(StrictModel):
    """Parameters of :func:`calibrate` (section ``[calibration]`` of ``prm.toml``)."""

    method: Literal["auto", "quiet_standing", "walking_mean"] = "auto"
    min_quiet_s: float = Field(default=2.0, gt=0.0)
    quiet_max_relative_range: float = Field(default=0.10, gt=0.0)
    quiet_min_foot_share: float = Field(default=0.15, ge=0.0, le=0.5)
    zero_percentile: float = Field(default=1.0, ge=0.0, le=100.0)
    # the zero values need each foot in the air for a while (FIG. 16): a foot is taken to
    # unload when, in some window of unloaded_window_s, it spends min_unloaded_share of the
    # time within unloaded_band of that window's range above its least value (a swing); quiet
    # standing, even with sway, never does (its least values are noise)
    unloaded_window_s: float = Field(default=5.0, gt=0.0)
    unloaded_band: float = Field(default=0.10, gt=0.0, lt=1.0)
    min_unloaded_share: float = Field(default=0.15, ge=0.0, lt=1.0)


@dataclass(frozen=True, slots=True)
class Calibration:
    """Calibration values for the four localized pressures.

    Attributes
    ----------
    zero : tuple of 4 float
        Zero value of each sensor, sensor units (0 for a missing sensor).
    weight : float
        Weight value: four-sensor total of a quiet stance after zero removal, sensor units.
    method : str
        ``quiet_standing``, ``walking_mean`` or ``given``.
    span_s : tuple of 2 float
        Time span the weight value was taken from (s).
    rejected_frames : int
        Frames left out as implausible before calibrating (see :func:`plausible_frames`).
    """

    zero: tuple[float, float, float, float]
    weight: float
    method: str
    span_s: tuple[float, float]
    rejected_frames: int = 0

    def normalize(self, raw: FloatArray) -> FloatArray:
        """Block 106 over an (n, 4) array; missing sensors (NaN) become 0."""
        r = np.nan_to_num(raw, nan=0.0)
        cols = normalize_pressures(r[:, 0], r[:, 1], r[:, 2], r[:, 3], self.zero, self.weight,
                                   _ALL_SENSORS)
        out = np.empty(r.shape, dtype=np.float64)
        for j in range(4):
            out[:, j] = cols[j]
        return out


_ALL_SENSORS = (True, True, True, True)
_P = TypeVar("_P", float, FloatArray)


def normalize_pressures(r1: _P, r2: _P, r3: _P, r4: _P, zero: tuple[float, float, float, float],
                        weight: float, available: tuple[bool, bool, bool, bool],
                        ) -> tuple[_P | float, _P | float, _P | float, _P | float]:
    """The kernel of block 106: ``(f_rx - zero_x) / weight`` for f_r1..f_r4.

    Floats (one frame; the streaming PRM) or arrays (a recording's columns; the batch PRM and
    :meth:`Calibration.normalize`): the same subtraction and division either way. A sensor the
    layout lacks (``available[x]`` false) is ``0.0``.
    """
    return ((r1 - zero[0]) / weight if available[0] else 0.0,
            (r2 - zero[1]) / weight if available[1] else 0.0,
            (r3 - zero[2]) / weight if available[2] else 0.0,
            (r4 - zero[3]) / weight if available[3] else 0.0)


def _quiet_span(total: FloatArray, left: FloatArray, right: FloatArray, fs: float,
                cfg: CalibrationConfig) -> tuple[int, int] | None:
    w = max(2, int(round(cfg.min_quiet_s * fs)))
    n = total.shape[0]
    if n < w:
        return None
    # Sliding max/min of the total via a strided view; mean via cumulative sums.
    view = np.lib.stride_tricks.sliding_window_view(total, w)
    rng = view.max(axis=1) - view.min(axis=1)
    c = np.concatenate(([0.0], np.cumsum(total)))
    mean = (c[w:] - c[:-w]) / w
    cl = np.concatenate(([0.0], np.cumsum(left)))
    cr = np.concatenate(([0.0], np.cumsum(right)))
    share_l = (cl[w:] - cl[:-w]) / w / np.maximum(mean, 1e-12)
    share_r = (cr[w:] - cr[:-w]) / w / np.maximum(mean, 1e-12)
    ok = (mean > 0) & (rng <= cfg.quiet_max_relative_range * np.abs(mean))
    ok &= (share_l >= cfg.quiet_min_foot_share) & (share_r >= cfg.quiet_min_foot_share)
    # The total must also be a "full" stance: close to the recording's typical peak support.
    ok &= mean >= 0.5 * np.percentile(total, 95)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return None
    # Longest run of consecutive good window starts.
    breaks = np.flatnonzero(np.diff(idx) != 1)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [idx.size - 1]))
    best = int(np.argmax(ends - starts))
    a = int(idx[starts[best]])
    b = int(idx[ends[best]]) + w
    return a, b


OUTLIER_FACTOR = 20.0
"""A sample more than this many times its channel's 99th percentile is implausible."""
DEAD_FOOT_SHARE = 0.05
"""A foot whose load range is below this share of the other foot's is a dead insole."""


def _beyond(x: FloatArray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """(finite, finite and beyond ``factor`` x the 99th percentile of the finite |x|)."""
    fin = np.isfinite(x)
    if not fin.any():
        return fin, fin
    p99 = float(np.percentile(np.abs(x[fin]), 99))
    return fin, fin & (np.abs(np.where(fin, x, 0.0)) > factor * max(p99, 1e-12))


def plausible_frames(raw: FloatArray, available: tuple[bool, bool, bool, bool],
                     source: str = "recording") -> np.ndarray:
    """Which frames may enter the calibration (bool, shape (n,)): plausibility before
    calibrating, so that one absurd sample cannot set the body weight.

    A frame is left out when an available sensor's sample is not finite or exceeds
    ``OUTLIER_FACTOR`` times that sensor's 99th percentile (a 1e30 sample, a short to the
    rail).
    """
    ok = np.ones(raw.shape[0], dtype=bool)
    for j in range(4):
        if not available[j]:
            continue
        fin, beyond = _beyond(raw[:, j], OUTLIER_FACTOR)
        if not fin.any():
            raise CalibrationError(f"{source}: sensor fr{j + 1} has no finite sample")
        ok &= fin & ~beyond
    if not ok.any():
        raise CalibrationError(f"{source}: no frame with plausible values on every sensor")
    return ok


SPIKE_FACTOR = 10.0
"""A sample more than this many times its channel's 99th percentile (of |value|) is beyond any
load a foot carries (running: about 3 body weights; a foot's p99 is about one): batch
recognition holds it (:func:`hold_implausible`), as the supervisor rejects it at run time."""


def hold_implausible(raw: FloatArray, available: tuple[bool, bool, bool, bool],
                     factor: float = SPIKE_FACTOR) -> tuple[FloatArray, int, int, int]:
    """Samples beyond ``factor`` x their channel's 99th percentile of |value| replaced by the
    previous plausible sample of the channel (the first plausible one at the start), so that one
    absurd sample (a 1e9 N glitch) cannot set a detector's loading range for the rest of the
    recording. Returns (the pressures, a copy when anything was held; how many were held; the
    first one's frame and channel index, -1 when none)."""
    out = raw
    held = 0
    first, chan = -1, -1
    for j in range(4):
        if not available[j]:
            continue
        _, bad = _beyond(raw[:, j], factor)
        if not bad.any():
            continue
        if out is raw:
            out = raw.copy()
        hold_where(out[:, j], bad)
        idx = np.flatnonzero(bad)
        held += int(idx.size)
        if first < 0 or idx[0] < first:
            first, chan = int(idx[0]), j
    return out, held, first, chan


def check_feet_loaded(raw: FloatArray, available: tuple[bool, bool, bool, bool],
                      source: str = "recording") -> None:
    """Refuse a dead insole before a prosthesis starts on it: a foot whose sensors' load range
    is below ``DEAD_FOOT_SHARE`` of the other foot's raises a :class:`CalibrationError` naming
    it. (Insoles only: force plates see one foot at a time by design.)"""
    ok = plausible_frames(raw, available, source)
    feet = []
    for name, cols in ((s.value, s.sensors) for s in SIDES):
        cols_av = [c for c in cols if available[c]]
        if cols_av:
            tot = raw[ok][:, cols_av].sum(axis=1)
            feet.append((name, float(np.percentile(tot, 99) - np.percentile(tot, 1))))
    if len(feet) == 2:
        (a, ra), (b, rb) = feet
        for name, r, other in ((a, ra, rb), (b, rb, ra)):
            if other > 0 and r < DEAD_FOOT_SHARE * other:
                raise CalibrationError(
                    f"{source}: the {name} insole shows no load (range {r:.3g} against "
                    f"{other:.3g} on the other foot): a dead or disconnected sensor?")


DEAD_SENSOR_SHARE = 0.01
"""A sensor whose range (99th minus 1st percentile) is at most this share of the largest other
sensor's is dead or stuck (the least over the shared recordings' 5 s windows is 0.058)."""


def unloaded_share(x: FloatArray, sampling_rate_hz: float, cfg: CalibrationConfig) -> float:
    """The largest share, over consecutive windows of ``cfg.unloaded_window_s`` (the whole of a
    shorter ``x``), of a foot's samples within ``cfg.unloaded_band`` of the window's range
    (99th minus 1st percentile) above its least value (1st percentile): about the swing's
    share of the gait cycle (0.24-0.43 over the shared gaitpdb recordings' windows) where the
    foot walks, a few per cent where it stands (the least values then are noise). 0 for a
    foot that never changes."""
    w = max(2, int(round(cfg.unloaded_window_s * sampling_rate_hz)))
    n = x.shape[0]
    best = 0.0
    for a in range(0, max(1, n - w + 1), w):
        seg = x[a:a + w]
        lo, hi = np.percentile(seg, (1.0, 99.0))
        if hi > lo:
            best = max(best, float(np.mean(seg - lo <= cfg.unloaded_band * (hi - lo))))
    return best


def _check_sensors(x: FloatArray, available: tuple[bool, bool, bool, bool],
                   sampling_rate_hz: float, cfg: CalibrationConfig, zero_given: bool,
                   source: str) -> None:
    """Refuse what cannot be calibrated: a sensor that never changes while another does, and
    (without given zero values) a foot that never unloads."""
    rng = {j: float(np.percentile(x[:, j], 99) - np.percentile(x[:, j], 1))
           for j in range(4) if available[j]}
    for j, r in rng.items():
        others = [v for k, v in rng.items() if k != j]
        if others and max(others) > 0 and r <= DEAD_SENSOR_SHARE * max(others):
            k = max((k for k in rng if k != j), key=lambda k: rng[k])
            raise CalibrationError(
                f"{source}: sensor fr{j + 1} does not change (range {r:.3g} against "
                f"{rng[k]:.3g} on fr{k + 1}): a dead or stuck sensor? (calibration refused)")
    if zero_given:
        return
    for name, cols in ((s.value, s.sensors) for s in SIDES):
        av = [c for c in cols if available[c]]
        if not av:
            continue
        share = unloaded_share(x[:, av].sum(axis=1), sampling_rate_hz, cfg)
        if share < cfg.min_unloaded_share:
            raise CalibrationError(
                f"{source}: the {name} foot never unloads (at most {100 * share:.0f} % of a "
                f"{cfg.unloaded_window_s:g} s window near its least value, "
                f"{100 * cfg.min_unloaded_share:.0f} % needed): standing only gives no zero "
                "values (FIG. 16: each foot in the air) - calibrate on a stretch with walking")


def calibrate(raw: FloatArray, available: tuple[bool, bool, bool, bool], sampling_rate_hz: float,
              t0: float = 0.0, cfg: CalibrationConfig | None = None,
              zero: tuple[float, float, float, float] | None = None,
              source: str = "recording") -> Calibration:
    """Zero and weight calibration values from a recording of the four localized pressures.

    Parameters
    ----------
    raw : ndarray, shape (n, 4)
        Raw localized pressures f_r1..f_r4 (sensor units; NaN columns for missing sensors).
    available : tuple of 4 bool
        Which sensors exist.
    sampling_rate_hz : float
        Frame rate (Hz).
    t0 : float
        Time of the first frame (s), for reporting the span.
    cfg : CalibrationConfig
        Method and thresholds.
    zero : tuple of 4 float, optional
        Zero values from a separate zero calibration (FIG. 16); else estimated.
    source : str
        Name used in error messages.
    """
    cfg = cfg or CalibrationConfig()
    good = plausible_frames(raw, available, source)
    rejected = int((~good).sum())
    x = np.nan_to_num(raw[good], nan=0.0)
    _check_sensors(x, available, sampling_rate_hz, cfg, zero is not None, source)
    if zero is None:
        zero_est = tuple(float(np.percentile(x[:, j], cfg.zero_percentile)) if available[j]
                         else 0.0 for j in range(4))
        zero = (zero_est[0], zero_est[1], zero_est[2], zero_est[3])
    xz = x - np.asarray(zero)
    for j in range(4):
        if not available[j]:
            xz[:, j] = 0.0
    total = xz.sum(axis=1)
    left = xz[:, 0] + xz[:, 1]
    right = xz[:, 2] + xz[:, 3]
    span = None
    if cfg.method in ("auto", "quiet_standing"):
        span = _quiet_span(total, left, right, sampling_rate_hz, cfg)
        if span is None and cfg.method == "quiet_standing":
            raise CalibrationError(
                f"{source}: no quiet-standing span of {cfg.min_quiet_s:g} s with both feet "
                "loaded for the weight calibration (use calibration method 'walking_mean' "
                "or give a calibration recording)"
            )
    if span is not None:
        a, b = span
        weight = float(np.mean(total[a:b]))
        method = "quiet_standing"
    else:
        a, b = 0, total.shape[0]
        weight = float(np.mean(total))
        method = "walking_mean"
    if not weight > 0:
        raise CalibrationError(f"{source}: weight calibration value is not positive ({weight:g})")
    return Calibration(zero, weight, method,
                       (t0 + a / sampling_rate_hz, t0 + b / sampling_rate_hz), rejected)


def body_weight_calibration(weight_n: float, span_s: tuple[float, float]) -> Calibration:
    """Calibration of force plates: zero 0 N (a plate reads 0 off contact) and the subject's
    body weight (N) as the weight value, so that a quiet stance would read 1 (FIG. 17's
    standing total, known rather than measured)."""
    if not (np.isfinite(weight_n) and weight_n > 0):
        raise CalibrationError(f"body weight must be a positive number of N, got {weight_n}")
    return Calibration((0.0, 0.0, 0.0, 0.0), float(weight_n), "body_weight",
                       (float(span_s[0]), float(span_s[1])))
