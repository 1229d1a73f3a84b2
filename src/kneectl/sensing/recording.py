"""The in-memory recording every reader produces.

A :class:`Recording` holds named channels sampled on a common clock ``t`` (s). Channels that a
source does not have are absent from ``channels`` (never zero-filled).

kneectl frame schema (CSV / Parquet)
------------------------------------
One row per frame; every column states its unit here (:data:`FRAME_SCHEMA_UNITS`).

=========================  ================================================================
column                     unit and meaning
=========================  ================================================================
``t``                      s, strictly increasing, uniform (``t_ms``: ms, converted to s)
``fr1`` .. ``fr4``         sensor units (N for force, mV for an FSR): left heel, left MP,
                           right heel, right MP, mapped by the ``frames`` layout
``gyro_shank_sound``       rad/s, sagittal angular speed of the sound shank, + = forward
``gyro_thigh_prosthetic``  rad/s, sagittal angular speed of the prosthetic thigh, + = forward
``knee_angle``             rad, flexion positive
``knee_moment``            N·m (absolute, not per kg)
``gyro_yaw_pelvis``        rad/s, turning rate (only the curve-walking rules)
``thigh_angle``            rad, the prosthetic thigh's sagittal angle from vertical, + = flexed
                           forward (a thigh IMU's pitch; the stairs-up rules)
=========================  ================================================================

Other pressure channels may be named freely and mapped by a layout. A time column that looks like
milliseconds or sample numbers (median step >= 0.5 s, i.e. <= 2 frames/s: no gait recording is
sampled that slowly) is refused with a one-line hint; ``time_unit="ms"`` (``--time-unit ms``)
converts it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kneectl.errors import InputError

FloatArray = NDArray[np.float64]

FRAME_SCHEMA_UNITS: dict[str, str] = {
    "t": "s", "fr1": "sensor units", "fr2": "sensor units", "fr3": "sensor units",
    "fr4": "sensor units", "gyro_shank_sound": "rad/s", "gyro_thigh_prosthetic": "rad/s",
    "knee_angle": "rad", "knee_moment": "N·m", "gyro_yaw_pelvis": "rad/s", "thigh_angle": "rad",
}
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3}
"""Accepted units of a frame table's time column and their factor to seconds."""
SLOWEST_RATE_HZ = 2.0
"""A time column whose median step means fewer frames per second is not in seconds."""

AUX_CHANNELS = ("gyro_shank_sound", "gyro_thigh_prosthetic", "knee_angle", "knee_moment",
                "gyro_yaw_pelvis", "thigh_angle")
AUX_RANGES: dict[str, tuple[float, float]] = {
    "gyro_shank_sound": (-40.0, 40.0), "gyro_thigh_prosthetic": (-40.0, 40.0),
    "knee_angle": (-0.7, 2.7), "knee_moment": (-2000.0, 2000.0),
    "gyro_yaw_pelvis": (-40.0, 40.0), "thigh_angle": (-1.6, 2.4),
}
"""The values an auxiliary channel can take (its unit in :data:`FRAME_SCHEMA_UNITS`): a knee
from 40 deg of hyperextension to 155 deg of flexion, a body-worn gyro's +/- 2000 deg/s
(35 rad/s) and a margin, a knee moment of 2.5 body weights at a 0.8 m lever, a thigh from 90
deg extended to 135 deg flexed. A recording with
a value beyond is refused (a unit mistake, a sentinel, a corrupt file), not used or dropped
without a word."""


@dataclass(frozen=True, slots=True)
class Recording:
    """Channels of one recording on a uniform clock.

    Attributes
    ----------
    path : Path
        The file it was read from (for error messages).
    t : ndarray, shape (n,)
        Time of each frame in seconds.
    sampling_rate_hz : float
        Frames per second.
    channels : dict[str, ndarray]
        Raw channel values, each of shape (n,), in the source's own units.
    source_format : str
        The reader that produced it (``gaitpdb``, ``wfdb``, ``csv``, ``parquet``).
    meta : dict[str, str]
        Free-form provenance (record name, units...).
    """

    path: Path
    t: FloatArray
    sampling_rate_hz: float
    channels: dict[str, FloatArray]
    source_format: str
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.n_frames / self.sampling_rate_hz)

    def channel(self, name: str) -> FloatArray:
        try:
            return self.channels[name]
        except KeyError:
            raise InputError(
                f"{self.path}: no channel '{name}' (has: {', '.join(sorted(self.channels))})"
            ) from None

    def validate(self, min_duration_s: float = 2.0, nan_policy: str = "error") -> Recording:
        """Check for NaN/inf samples, a non-uniform clock and a too-short recording; return
        the recording to use (``self`` when nothing was repaired).

        ``nan_policy="hold"`` repairs non-finite samples instead of failing: each takes the
        previous finite value of its channel (the first finite one at the start), as a causal
        sample-and-hold would at run time. The repair goes to a new :class:`Recording` (repaired
        channels copied, the count in its ``meta["repaired_samples"]``); ``self``, its channels
        and its ``meta`` are never changed.
        """
        if self.n_frames < 2 or self.duration_s < min_duration_s:
            raise InputError(
                f"{self.path}: recording too short ({self.duration_s:.2f} s, "
                f"{self.n_frames} frames; need at least {min_duration_s:g} s)"
            )
        repaired = 0
        fixed: dict[str, FloatArray] = {}
        meta: dict[str, str] = {}
        for name, x in self.channels.items():
            if x.shape != self.t.shape:
                raise InputError(f"{self.path}: channel '{name}' has {x.shape[0]} samples, "
                                 f"clock has {self.t.shape[0]}")
            bad = np.flatnonzero(~np.isfinite(x))
            if bad.size and nan_policy == "hold" and bad.size < x.size:
                y = x.copy()
                hold_nonfinite(y)
                fixed[name] = y
                if not repaired:
                    meta["repaired_first"] = (f"channel '{name}' frame {bad[0]} "
                                              f"(t = {self.t[bad[0]]:.4f} s)")
                repaired += int(bad.size)
            elif bad.size:
                raise InputError(
                    f"{self.path}: channel '{name}' has a non-finite sample at frame {bad[0]} "
                    f"(t = {self.t[bad[0]]:.4f} s; {bad.size} in all)"
                )
        for name, (lo, hi) in AUX_RANGES.items():
            col = fixed.get(name, self.channels.get(name))
            if col is None:
                continue
            out = np.flatnonzero(np.isfinite(col) & ((col < lo) | (col > hi)))
            if out.size:
                unit = FRAME_SCHEMA_UNITS[name]
                hint = (" (in degrees? give radians)" if unit == "rad"
                        and float(np.nanmax(np.abs(col[np.isfinite(col)]))) <= 200.0 else "")
                raise InputError(
                    f"{self.path}: channel '{name}' is {col[out[0]]:g} {unit} at frame {out[0]} "
                    f"(t = {self.t[out[0]]:.4f} s; {out.size} in all), outside the "
                    f"{lo:g} to {hi:g} {unit} a {name.replace('_', ' ')} can take{hint}")
        dt = np.diff(self.t)
        if not np.all(np.isfinite(self.t)):
            raise InputError(f"{self.path}: time column has non-finite values")
        nonpos = np.flatnonzero(dt <= 0)
        if nonpos.size:
            raise InputError(f"{self.path}: time does not increase at frame {nonpos[0] + 1}")
        expected = 1.0 / self.sampling_rate_hz
        off = np.flatnonzero(np.abs(dt - expected) > 0.25 * expected)
        if off.size:
            raise InputError(
                f"{self.path}: non-uniform clock at frame {off[0] + 1} "
                f"(dt = {dt[off[0]]:.5f} s, expected {expected:.5f} s)"
            )
        if not repaired:
            return self
        meta["repaired_samples"] = str(repaired)
        return replace(self, channels={**self.channels, **fixed}, meta={**self.meta, **meta})


def hold_nonfinite(x: FloatArray) -> None:
    """In place: replace non-finite samples by the previous finite one (first finite at start)."""
    hold_where(x, ~np.isfinite(x))


def hold_where(x: FloatArray, bad: np.ndarray) -> None:
    """In place: replace the samples where ``bad`` (bool, x's shape) by the previous good one
    (the first good one at the start); the others are left as they are."""
    ok = ~bad
    idx = np.where(ok, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(ok))
    idx[: first] = first
    x[:] = x[idx]


BODY_MASS_RANGE_KG = (20.0, 300.0)
"""Body masses kneectl accepts (kg), from ``--mass`` or a file, for every command."""


def check_body_mass(mass_kg: float | None, what: str = "--mass") -> None:
    """A one-line :class:`InputError` unless ``mass_kg`` is None or a finite mass in
    :data:`BODY_MASS_RANGE_KG`."""
    lo, hi = BODY_MASS_RANGE_KG
    if mass_kg is not None and not (np.isfinite(mass_kg) and lo <= mass_kg <= hi):
        raise InputError(f"{what}: body mass must be {lo:g}-{hi:g} kg, got {mass_kg:g}")
