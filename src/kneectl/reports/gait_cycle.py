"""Curves per % gait cycle: strides cut at one foot's heel strikes, each normalised to 0-100 %
(101 points), their mean ± SD (numpy only; the figure is :mod:`kneectl.reports.gait_cycle_plot`).

A stride is the time from one heel strike of a foot to its next. It is kept when
(:func:`keep_strides`):

* it lasts :data:`MIN_STRIDE_S` to :data:`MAX_STRIDE_S` (0.6-2.5 s: 200 to 48 steps/min; a
  shorter one is a double detection, a longer one a pause or a stop), and
* it lasts :data:`REL_STRIDE_RANGE` (0.75-1.33) x the median of the strides passing the first
  rule (a turn, a start or a missed strike), and
* no sample of it is in the safe state (the knee then holds or goes limp: not the controller's
  gait), and
* every curve is finite over it (a sample of a curve that is NaN drops the stride, for all
  curves, so that every curve's mean is over the same strides).

Normalisation (:func:`normalise_stride`): the curve at ``t0 + p / 100 (t1 - t0)``, p = 0, 1,
... 100, by linear interpolation between the samples (``numpy.interp``; a grid point before the
first or after the last sample of the stride takes that sample's value). Mean and SD
(:func:`mean_sd`) are over the kept strides per % (SD with ddof = 1; NaN for a single stride).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

N_POINTS = 101
PERCENT: FloatArray = np.linspace(0.0, 100.0, N_POINTS)
MIN_STRIDE_S = 0.6
MAX_STRIDE_S = 2.5
REL_STRIDE_RANGE = (0.75, 1.33)

__all__ = ["MAX_HELD_STRIDES", "MAX_STRIDE_S", "MIN_STRIDE_S", "N_POINTS", "PERCENT",
           "REL_STRIDE_RANGE", "CycleAccumulator", "CycleCurves", "cut_cycles", "keep_strides",
           "mean_sd", "normalise_stride", "stride_bounds", "toe_off_percent"]


def stride_bounds(strikes_s: NDArray[np.floating], t_first_s: float, t_last_s: float
                  ) -> FloatArray:
    """Consecutive heel strikes of one foot as strides, shape (k, 2) (start, end in s), only
    those wholly inside ``[t_first_s, t_last_s]`` (the data's span)."""
    hs = np.sort(np.asarray(strikes_s, dtype=np.float64))
    hs = hs[(hs >= t_first_s) & (hs <= t_last_s)]
    if hs.size < 2:
        return np.empty((0, 2), dtype=np.float64)
    return np.column_stack((hs[:-1], hs[1:]))


def normalise_stride(t: NDArray[np.floating], y: NDArray[np.floating], t0: float, t1: float,
                     n_points: int = N_POINTS) -> FloatArray:
    """``y(t)`` over the stride ``[t0, t1]`` (s) on ``n_points`` equally spaced points, 0-100 %
    (linear interpolation; see the module docstring). ``t`` is increasing."""
    if not t1 > t0:
        raise ValueError(f"stride end {t1} must come after its start {t0}")
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    # the samples of the stride and one on each side (the interpolation's neighbours)
    a = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
    b = min(int(np.searchsorted(t, t1, side="left")) + 1, t.size)
    grid = t0 + np.linspace(0.0, 1.0, n_points) * (t1 - t0)
    return np.asarray(np.interp(grid, t[a:b], y[a:b]), dtype=np.float64)


def keep_strides(bounds: NDArray[np.floating], t: NDArray[np.floating] | None = None,
                 safe: NDArray[np.bool_] | None = None) -> tuple[NDArray[np.bool_], dict[str, int]]:
    """Which strides to keep (see the module docstring) and how many each rule dropped
    (``{"too short or too long": n, "off the median": n, "safe state": n}``); ``safe``: the
    safe-state flag per sample of ``t``."""
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2)
    d = b[:, 1] - b[:, 0]
    ok_abs = (d >= MIN_STRIDE_S) & (d <= MAX_STRIDE_S)
    ok_rel = ok_abs.copy()
    if ok_abs.any():
        med = float(np.median(d[ok_abs]))
        ok_rel &= (d >= REL_STRIDE_RANGE[0] * med) & (d <= REL_STRIDE_RANGE[1] * med)
    ok_safe = np.ones(d.size, dtype=bool)
    if safe is not None and t is not None:
        s = np.asarray(safe, dtype=bool)
        # safe samples before each bound: a cumulative count answers each stride in O(1)
        cum = np.concatenate(([0], np.cumsum(s)))
        i0 = np.searchsorted(t, b[:, 0], side="left")
        i1 = np.searchsorted(t, b[:, 1], side="right")
        ok_safe = (cum[i1] - cum[i0]) == 0
    keep = ok_rel & ok_safe
    return keep, {"too short or too long": int((~ok_abs).sum()),
                  "off the median": int((ok_abs & ~ok_rel).sum()),
                  "safe state": int((ok_rel & ~ok_safe).sum())}


def mean_sd(cycles: NDArray[np.floating]) -> tuple[FloatArray, FloatArray]:
    """Mean and SD (ddof = 1; NaN for fewer than two strides) per % over the strides (rows)."""
    c = np.asarray(cycles, dtype=np.float64).reshape(-1, N_POINTS)
    if c.shape[0] == 0:
        nan = np.full(N_POINTS, np.nan)
        return nan, nan.copy()
    mean = np.mean(c, axis=0)
    sd = np.std(c, axis=0, ddof=1) if c.shape[0] > 1 else np.full(N_POINTS, np.nan)
    return np.asarray(mean, dtype=np.float64), np.asarray(sd, dtype=np.float64)


def toe_off_percent(bounds: NDArray[np.floating], toe_offs_s: NDArray[np.floating]
                    ) -> FloatArray:
    """Each stride's first toe-off of the same foot, in % of the stride (NaN: none in it)."""
    b = np.asarray(bounds, dtype=np.float64).reshape(-1, 2)
    to = np.sort(np.asarray(toe_offs_s, dtype=np.float64))
    out = np.full(b.shape[0], np.nan)
    for i, (a, e) in enumerate(b):
        j = int(np.searchsorted(to, a, side="right"))
        if j < to.size and to[j] < e:
            out[i] = 100.0 * (to[j] - a) / (e - a)
    return out


@dataclass
class CycleCurves:
    """One foot's curves per % gait cycle: ``cycles[name]`` (kept strides x 101), with the
    unit of each curve, how many strides there were and why some were dropped."""

    side: str
    cycles: dict[str, FloatArray]
    units: dict[str, str]
    n_strides: int
    dropped: dict[str, int] = field(default_factory=dict)
    stride_s: FloatArray = field(default_factory=lambda: np.empty(0))
    toe_off_percent: FloatArray = field(default_factory=lambda: np.empty(0))
    # mean and SD per curve over every kept stride when ``cycles`` holds only the first
    # :data:`MAX_HELD_STRIDES` of them (:class:`CycleAccumulator`: a long run)
    stats: dict[str, tuple[FloatArray, FloatArray]] | None = None

    @property
    def n_kept(self) -> int:
        return int(self.stride_s.size)

    def mean_sd(self, name: str) -> tuple[FloatArray, FloatArray]:
        if self.stats is not None:
            return self.stats[name]
        return mean_sd(self.cycles[name])


def cut_cycles(side: str, t: NDArray[np.floating], curves: Mapping[str, NDArray[np.floating]],
               units: Mapping[str, str], strikes_s: NDArray[np.floating],
               toe_offs_s: NDArray[np.floating] | None = None,
               safe: NDArray[np.bool_] | None = None) -> CycleCurves:
    """Cut ``curves`` (values per sample of ``t``, s) at one foot's heel strikes, keep the
    strides of :func:`keep_strides` over which every curve is finite, normalise each."""
    t = np.asarray(t, dtype=np.float64)
    if t.size < 2:
        return CycleCurves(side, {k: np.empty((0, N_POINTS)) for k in curves}, dict(units), 0)
    bounds = stride_bounds(strikes_s, float(t[0]), float(t[-1]))
    keep, dropped = keep_strides(bounds, t, safe)
    rows: dict[str, list[FloatArray]] = {k: [] for k in curves}
    kept: list[int] = []
    nonfinite = 0
    for i in np.flatnonzero(keep):
        t0, t1 = float(bounds[i, 0]), float(bounds[i, 1])
        one = {k: normalise_stride(t, np.asarray(v, dtype=np.float64), t0, t1)
               for k, v in curves.items()}
        if not all(np.isfinite(v).all() for v in one.values()):
            nonfinite += 1
            continue
        for k, v in one.items():
            rows[k].append(v)
        kept.append(int(i))
    dropped["non-finite samples"] = nonfinite
    kb = bounds[kept] if kept else np.empty((0, 2))
    to = (toe_off_percent(kb, toe_offs_s) if toe_offs_s is not None
          else np.full(len(kept), np.nan))
    return CycleCurves(side, {k: (np.vstack(v) if v else np.empty((0, N_POINTS)))
                              for k, v in rows.items()},
                       dict(units), int(bounds.shape[0]), dropped, kb[:, 1] - kb[:, 0], to)


MAX_HELD_STRIDES = 1000
"""Normalised strides a :class:`CycleAccumulator` keeps (3.2 MB for four curves); mean and SD
are over every kept stride whatever their number."""


class CycleAccumulator:
    """:func:`cut_cycles` over consecutive chunks of samples, in bounded memory: the strides
    are known beforehand (every heel strike, ``t_first_s`` and ``t_last_s``: the samples' span),
    so are the duration rules of :func:`keep_strides`; the samples are held from the start of
    the next stride to cut only (a stride lasts 2.5 s at most), the safe-state and finiteness
    rules are judged as each stride's samples arrive, and mean and SD are accumulated (Welford)
    over every kept stride. The first :data:`MAX_HELD_STRIDES` kept strides' curves are kept
    too; with no more kept strides than that, :meth:`result` is :func:`cut_cycles`'s exactly
    (mean and SD from those curves)."""

    def __init__(self, side: str, units: Mapping[str, str], strikes_s: NDArray[np.floating],
                 t_first_s: float, t_last_s: float,
                 toe_offs_s: NDArray[np.floating] | None = None,
                 max_held: int = MAX_HELD_STRIDES) -> None:
        self.side = side
        self.units = dict(units)
        self.toe_offs_s = toe_offs_s
        self.max_held = max_held
        self.bounds = (stride_bounds(strikes_s, t_first_s, t_last_s) if t_last_s > t_first_s
                       else np.empty((0, 2)))
        keep, self.dropped = keep_strides(self.bounds)
        self._todo = np.flatnonzero(keep).tolist()
        self._i = 0
        self._t = np.empty(0)
        self._y: dict[str, FloatArray] = {k: np.empty(0) for k in units}
        self._safe = np.empty(0, dtype=bool)
        self._held: dict[str, list[FloatArray]] = {k: [] for k in units}
        self._n = 0
        self._mean = {k: np.zeros(N_POINTS) for k in units}
        self._m2 = {k: np.zeros(N_POINTS) for k in units}
        self._kept: list[int] = []
        self._nonfinite = 0

    def add(self, t: NDArray[np.floating], curves: Mapping[str, NDArray[np.floating]],
            safe: NDArray[np.bool_] | None = None) -> None:
        """The next samples: times (s, increasing), each curve's values, the safe state."""
        t = np.asarray(t, dtype=np.float64)
        self._t = np.concatenate((self._t, t))
        for k in self._y:
            self._y[k] = np.concatenate((self._y[k], np.asarray(curves[k], dtype=np.float64)))
        s = np.zeros(t.size, dtype=bool) if safe is None else np.asarray(safe, dtype=bool)
        self._safe = np.concatenate((self._safe, s))
        self._cut()

    def _cut(self) -> None:
        tb = self._t
        while self._i < len(self._todo) and tb.size and tb[-1] >= self.bounds[self._todo[
                self._i], 1]:
            j = self._todo[self._i]
            t0, t1 = float(self.bounds[j, 0]), float(self.bounds[j, 1])
            i0 = int(np.searchsorted(tb, t0, side="left"))
            i1 = int(np.searchsorted(tb, t1, side="right"))
            if self._safe[i0:i1].any():
                self.dropped["safe state"] += 1
            else:
                one = {k: normalise_stride(tb, v, t0, t1) for k, v in self._y.items()}
                if all(np.isfinite(v).all() for v in one.values()):
                    self._keep(j, one)
                else:
                    self._nonfinite += 1
            self._i += 1
        # hold the samples from the last one at or before the next stride's start
        if self._i < len(self._todo):
            a = int(np.searchsorted(tb, self.bounds[self._todo[self._i], 0], side="right")) - 1
        else:
            a = tb.size - 1
        a = max(a, 0)
        if a:
            self._t = tb[a:]
            self._y = {k: v[a:] for k, v in self._y.items()}
            self._safe = self._safe[a:]

    def _keep(self, j: int, one: dict[str, FloatArray]) -> None:
        self._n += 1
        for k, v in one.items():
            d = v - self._mean[k]
            self._mean[k] += d / self._n
            self._m2[k] += d * (v - self._mean[k])
            if self._n <= self.max_held:
                self._held[k].append(v)
        self._kept.append(j)

    def result(self) -> CycleCurves:
        """The strides cut so far (call after the last :meth:`add`)."""
        dropped = {**self.dropped, "non-finite samples": self._nonfinite}
        kb = self.bounds[self._kept] if self._kept else np.empty((0, 2))
        to = (toe_off_percent(kb, self.toe_offs_s) if self.toe_offs_s is not None
              else np.full(len(self._kept), np.nan))
        stats = None
        if self._n > self.max_held:
            stats = {k: (self._mean[k].copy(),
                         np.sqrt(np.maximum(self._m2[k], 0.0) / (self._n - 1)))
                     for k in self._y}
        return CycleCurves(self.side, {k: (np.vstack(v) if v else np.empty((0, N_POINTS)))
                                       for k, v in self._held.items()},
                           dict(self.units), int(self.bounds.shape[0]), dropped,
                           kb[:, 1] - kb[:, 0], to, stats)
