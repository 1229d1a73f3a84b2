"""The thigh's sagittal rate for the TG's swing rule, with the gyro's plausibility judged.

The TG lets a swing start only while the thigh swings forward (``tg.toml``
``toe_off_thigh_rate_rad_s``). A wrong rate is worse than none: a gyro mounted reversed or
biased starts swings just before a shuffle's landing (the knee lands flexed), one stuck at 0
never lets a swing start (no swing flexion: the toe catches). :class:`ThighRateMonitor` gives the
TG, once per pressure sample, the rate it may use (rad/s, knee forward positive; NaN: none, the
rule is off):

* the gyro's reading, while it is **plausible**: finite, within ``max_rate_rad_s``, not
  bit-identical for ``stuck_s`` (a live gyro's noise never repeats that long), and - where the
  device also gives the thigh angle - its mean over the sample interval within
  ``agreement_tolerance_rad_s`` of the angle's rate over it, or not for longer than
  ``disagreement_s`` of net disagreement (agreeing samples undo it at half the rate; a
  reversed or biased gyro disagrees with the angle at every stride). The tolerance must stay
  below the TG's ``toe_off_thigh_rate_rad_s``: a bias the check lets pass must not make a
  still thigh read as a swinging one. An implausible gyro stays so until it has been
  plausible again for ``recovery_s``;
* without a usable gyro reading (or with an implausible gyro), the thigh angle's rate over the
  sample interval when the angle is known: the angle of an IMU is its fusion with the
  accelerometer's inclination, which a gyro's bias or a stuck gyro does not move (a mirrored
  IMU reverses both alike and is not caught here: ``docs/safety.md``, residual risks);
* else NaN (the TG's rule is off).

O(1) per sample; a reason's text is formatted when it changes, not per sample.
Configuration: ``[thigh_gyro]`` in ``data/safety.toml``.
"""

from __future__ import annotations

import math

from pydantic import Field

from kneectl._config import StrictModel

NAN = math.nan


class ThighGyroConfig(StrictModel):
    """Plausibility of the thigh gyro (``[thigh_gyro]`` in ``data/safety.toml``)."""

    max_rate_rad_s: float = Field(default=20.0, gt=0.0, le=1000.0)
    """|gyro| above this is no thigh's (walking thighs stay within 5 rad/s)."""
    agreement_tolerance_rad_s: float = Field(default=0.2, gt=0.0, le=10.0)
    """|gyro - the thigh angle's rate| above this counts as disagreement."""
    disagreement_s: float = Field(default=0.2, gt=0.0, le=10.0)
    """Disagreement this long makes the gyro implausible."""
    stuck_s: float = Field(default=0.5, gt=0.0, le=10.0)
    """A gyro bit-identical this long is stuck."""
    recovery_s: float = Field(default=1.0, ge=0.0, le=60.0)
    """An implausible gyro is used again after this long plausible."""


# what the monitor gave the TG (counted per sample; ``summary.json`` reports the shares)
SOURCE_GYRO, SOURCE_ANGLE, SOURCE_NONE = 0, 1, 2
SOURCE_NAMES = ("gyro", "thigh_angle", "none")


class ThighRateMonitor:
    """Per pressure sample: the thigh rate the TG may use (see the module docstring).

    Parameters
    ----------
    config : ThighGyroConfig

    Attributes
    ----------
    plausible : bool
        Whether the gyro's readings are currently used (False before any finite reading).
    reason : str
        Why the gyro is not used ("" while it is).
    counts : list of int
        Samples per source: gyro, thigh angle, none.
    """

    __slots__ = ("cfg", "plausible", "reason", "counts", "_t", "_angle", "_gyro", "_stuck",
                 "_dis", "_ok_since", "_bad")

    def __init__(self, config: ThighGyroConfig | None = None) -> None:
        self.cfg = config or ThighGyroConfig()
        self.counts = [0, 0, 0]
        self.reset()

    def reset(self) -> None:
        self.plausible = False
        self.reason = "no reading yet"
        self.counts[0] = self.counts[1] = self.counts[2] = 0
        self._t = NAN
        self._angle = NAN
        self._gyro = NAN
        self._stuck = 0.0  # s the gyro has been bit-identical
        self._dis = 0.0  # s the gyro has disagreed with the angle's rate
        self._ok_since = NAN  # when the gyro's readings became plausible again
        self._bad = False  # latched implausible (disagreement, stuck) until recovery_s

    def step(self, t: float, gyro_rad_s: float, angle_rad: float) -> float:
        """One sample at ``t`` (s): the gyro's reading and the thigh angle (NaN: unknown) ->
        the rate for the TG (rad/s; NaN: none). Updates :attr:`plausible` and
        :attr:`reason`."""
        c = self.cfg
        dt = t - self._t
        if not abs(angle_rad) < math.inf:
            angle_rad = NAN  # an absurd angle is no angle (nor the next sample's reference)
        rate = NAN
        if angle_rad == angle_rad and self._angle == self._angle and dt > 0.0:
            rate = (angle_rad - self._angle) / dt
        ok = gyro_rad_s == gyro_rad_s and abs(gyro_rad_s) <= c.max_rate_rad_s
        why = ""
        if not ok:
            # (the reason's text is formatted only when it changes: no string per sample)
            why = self.reason if self.reason.startswith("gyro reads") else \
                f"gyro reads {gyro_rad_s}"
            self._stuck = self._dis = 0.0
            self._ok_since = NAN
        else:
            step = dt if dt > 0.0 else 0.0
            self._stuck = self._stuck + step if gyro_rad_s == self._gyro else 0.0
            if self._stuck >= c.stuck_s:
                why = (self.reason if self._bad and self.reason.startswith("gyro stuck") else
                       f"gyro stuck at {gyro_rad_s:.3f} rad/s for {self._stuck:.2f} s")
                self._bad = True
            pg = self._gyro
            if rate == rate and pg == pg and abs(pg) <= c.max_rate_rad_s:
                # the angle's rate over the interval against the gyro's mean over it (the
                # trapezoid: a thigh accelerating at 30 rad/s^2 would make the end-point
                # reading differ by 0.15 rad/s)
                mean = 0.5 * (gyro_rad_s + pg)
                if abs(mean - rate) > c.agreement_tolerance_rad_s:
                    self._dis += step
                    if self._dis >= c.disagreement_s and not why:
                        why = (self.reason if self._bad and "against" in self.reason else
                               f"gyro {gyro_rad_s:+.2f} rad/s against the thigh angle's "
                               f"{rate:+.2f} rad/s for {self._dis:.2f} s")
                        self._bad = True
                else:
                    # leaky: agreeing samples undo disagreement at half its rate, so that a
                    # gyro that disagrees every other sample does not pass
                    d = self._dis - 0.5 * step
                    self._dis = d if d > 0.0 else 0.0
            if not why and self._bad:
                # plausible again: used once it has stayed so for recovery_s
                if self._ok_since != self._ok_since:
                    self._ok_since = t
                if t - self._ok_since >= c.recovery_s:
                    self._bad = False
                else:
                    why = "recovering"
            if why and why != "recovering":
                self._ok_since = NAN
        self._t = t
        self._angle = angle_rad
        self._gyro = gyro_rad_s
        if not why and not self._bad:
            self.plausible = True
            self.reason = ""
            self.counts[SOURCE_GYRO] += 1
            return gyro_rad_s
        self.plausible = False
        if why != "recovering" or not self.reason:
            self.reason = why or self.reason
        if rate == rate:
            # no usable gyro reading: the angle's rate stands in
            self.counts[SOURCE_ANGLE] += 1
            return rate
        self.counts[SOURCE_NONE] += 1
        return NAN
