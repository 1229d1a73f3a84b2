"""A graded "flexion under load" figure: how far the knee flexed while the foot carried how
much of the body, over every control period (issue 21 item 4).

The buckle criterion (:mod:`kneectl.evaluation.buckle`) is binary and sees only a knee flexing
past 40 deg under a quarter of the body weight or more. Two things a user feels fall under it
(found by a red-team pass on unseen walks): a swing started while the foot still carried
0.1-0.2 body weight (the knee went from 22 to 63 deg in 0.14 s) and a foot landing on a knee
flexed 46 deg under 0.31 body weight while the knee extended. This figure counts both, and
grades the rest:

* **time in each cell** (s) of load band (the foot's vertical force over the body weight:
  ``[0.10, 0.25)``, ``[0.25, 0.50)``, ``>= 0.50``) by knee flexion (``>= 20``, ``>= 35``,
  ``>= 50`` deg, cumulative), with the largest flexion per band;
* **loaded swing starts**: the knee flexing upward through :data:`LOADED_SWING_FLEXION_DEG`
  (40 deg; a human knee is at 35-40 deg at toe-off, with the foot all but unloaded) while the
  foot carries :data:`LOADED_SWING_LOAD_SHARE` (0.10) body weight or more; one per swing
  (counted again once the knee is back below 30 deg);
* **flexed landings**: the foot's load rising through :data:`FLEXED_LANDING_LOAD_SHARE`
  (0.25) body weight with the knee at :data:`FLEXED_LANDING_FLEXION_DEG` (30 deg) or more (a
  human knee is at 0-10 deg when the load reaches a quarter of the body weight); one per
  landing (counted again once the load is back below 0.10 body weight);
* the **worst** :data:`WORST_KEPT` such events (time, knee, load), largest flexion first.

The thresholds were fixed from human level walking (the knee at toe-off and in the loading
response) before any run was measured against them (2026-12-25), and are not tuned.

One kernel, two faces: :class:`FlexionUnderLoad` takes consecutive chunks of control periods
(``add``) with its state carried between them (the previous period's knee, load and time), in
memory that does not grow with the run; :func:`flexion_under_load` runs it over whole arrays.
"""

from __future__ import annotations

import heapq
import math
from typing import Any

import numpy as np

__all__ = ["CRITERION", "FLEXED_LANDING_FLEXION_DEG", "FLEXED_LANDING_LOAD_SHARE",
           "FLEXION_GRADES_DEG", "LOAD_BANDS", "LOADED_SWING_FLEXION_DEG",
           "LOADED_SWING_LOAD_SHARE", "WORST_KEPT",
           "FlexionUnderLoad", "flexion_under_load"]

LOAD_BANDS: tuple[tuple[float, float], ...] = ((0.10, 0.25), (0.25, 0.50), (0.50, math.inf))
"""Load bands, body weights (lower bound included, upper excluded)."""
FLEXION_GRADES_DEG: tuple[float, ...] = (20.0, 35.0, 50.0)
"""Knee flexion grades (deg, at or above; cumulative)."""
LOADED_SWING_FLEXION_DEG = 40.0
LOADED_SWING_LOAD_SHARE = 0.10
FLEXED_LANDING_FLEXION_DEG = 30.0
FLEXED_LANDING_LOAD_SHARE = 0.25
WORST_KEPT = 5
CRITERION = (f"loaded swing start: the knee flexing through {LOADED_SWING_FLEXION_DEG:g} deg "
             f"with {LOADED_SWING_LOAD_SHARE:g} body weight or more on the foot; flexed "
             f"landing: the load rising through {FLEXED_LANDING_LOAD_SHARE:g} body weight with "
             f"the knee at {FLEXED_LANDING_FLEXION_DEG:g} deg or more")
"""The two events, in words (summary.json's and the reports')."""


def _band_name(lo: float, hi: float) -> str:
    return f"{lo:.2f}-{hi:.2f}" if hi < math.inf else f">={lo:.2f}"


class FlexionUnderLoad:
    """The graded figure over consecutive chunks of control periods.

    Parameters
    ----------
    body_weight_n : float
        The body weight (N) the foot's force is judged against.

    Examples
    --------
    >>> f = FlexionUnderLoad(700.0)
    >>> f.add(np.array([0.0, 0.001, 0.002]), np.array([38.0, 41.0, 45.0]),
    ...       np.array([100.0, 100.0, 100.0]))
    >>> f.finish()["loaded_swing_starts"]
    1
    """

    def __init__(self, body_weight_n: float) -> None:
        if not body_weight_n > 0:
            raise ValueError(f"body_weight_n must be > 0, got {body_weight_n}")
        self.body_weight_n = float(body_weight_n)
        self.periods_ = 0
        self._time_s = np.zeros((len(LOAD_BANDS), len(FLEXION_GRADES_DEG)))
        self._max_deg = np.full(len(LOAD_BANDS), -np.inf)
        self.loaded_swing_starts_ = 0
        self.flexed_landings_ = 0
        self._worst: list[tuple[float, float, float, str]] = []  # (knee, t, load, kind) heap
        self._prev_t = math.nan
        self._prev_knee = math.nan
        self._prev_share = math.nan
        # hysteresis (one event per swing / per landing): (resets seen so far, the reset count
        # at the last counted event; -1: none counted)
        self._swing_epochs = [0, -1]
        self._landing_epochs = [0, -1]

    @staticmethod
    def _first_per_epoch(candidate: np.ndarray, reset: np.ndarray, epochs: list[int]
                         ) -> np.ndarray:
        """The candidates that count: the first after each reset (a load that dithers about
        its threshold, or a knee about 40 deg, is one event), ``epochs`` carried."""
        at = np.flatnonzero(candidate)
        seen = epochs[0] + np.cumsum(reset)
        if at.size:
            e = seen[at]
            first = np.r_[e[0] != epochs[1], e[1:] != e[:-1]]
            at = at[first]
            if at.size:
                epochs[1] = int(seen[at[-1]])
        epochs[0] = int(seen[-1])
        return at

    def _keep(self, t: np.ndarray, knee: np.ndarray, share: np.ndarray, at: np.ndarray,
              kind: str) -> None:
        # only the chunk's largest WORST_KEPT can enter the kept few (bounded work)
        idx = at[np.argsort(-knee[at], kind="stable")[:WORST_KEPT]]
        for i in idx:
            item = (float(knee[i]), float(t[i]), float(share[i]), kind)
            if len(self._worst) < WORST_KEPT:
                heapq.heappush(self._worst, item)
            elif item[0] > self._worst[0][0]:
                heapq.heapreplace(self._worst, item)

    def add(self, t_s: np.ndarray, knee_deg: np.ndarray, grf_vertical_n: np.ndarray) -> None:
        """The next control periods: time (s), the knee where each left it (deg, flexion
        positive) and the foot's vertical force (N; NaN counts as unloaded)."""
        t = np.asarray(t_s, dtype=np.float64)
        n = t.size
        if n == 0:
            return
        knee = np.asarray(knee_deg, dtype=np.float64)
        knee = np.where(np.isfinite(knee), knee, np.nan)  # a lost or broken reading: none
        f = np.asarray(grf_vertical_n, dtype=np.float64)
        share = np.where(np.isfinite(f), f, 0.0) / self.body_weight_n  # ... counts as unloaded
        # each period's duration: the time since the period before it (the run's first
        # period none)
        prev_t = np.concatenate(([self._prev_t], t[:-1]))
        dt = np.nan_to_num(t - prev_t)
        for b, (lo, hi) in enumerate(LOAD_BANDS):
            in_band = (share >= lo) & (share < hi)
            if in_band.any():
                kb = knee[in_band]
                with np.errstate(invalid="ignore"):
                    self._max_deg[b] = max(self._max_deg[b], float(np.nanmax(kb))
                                           if np.isfinite(kb).any() else -np.inf)
                for g, deg in enumerate(FLEXION_GRADES_DEG):
                    self._time_s[b, g] += float(np.sum(dt[in_band & (knee >= deg)]))
        # the knee before each period: the last reading there was (a knee that passes 40 deg
        # across a lost sample has still passed it)
        filled = np.concatenate(([self._prev_knee], knee))
        ok = np.isfinite(filled)
        filled = filled[np.maximum.accumulate(np.where(ok, np.arange(n + 1), 0))]
        prev_knee = filled[:-1]
        prev_share = np.concatenate(([self._prev_share], share[:-1]))
        with np.errstate(invalid="ignore"):
            swing = ((knee >= LOADED_SWING_FLEXION_DEG) & (prev_knee < LOADED_SWING_FLEXION_DEG)
                     & (share >= LOADED_SWING_LOAD_SHARE))
            landing = ((share >= FLEXED_LANDING_LOAD_SHARE)
                       & (prev_share < FLEXED_LANDING_LOAD_SHARE)
                       & (knee >= FLEXED_LANDING_FLEXION_DEG))
        # re-armed once the knee is back below the landing's 30 deg / the foot unloaded
        with np.errstate(invalid="ignore"):
            s_at = self._first_per_epoch(swing, knee < FLEXED_LANDING_FLEXION_DEG,
                                         self._swing_epochs)
        l_at = self._first_per_epoch(landing, share < LOADED_SWING_LOAD_SHARE,
                                     self._landing_epochs)
        self.loaded_swing_starts_ += int(s_at.size)
        self.flexed_landings_ += int(l_at.size)
        if s_at.size:
            self._keep(t, knee, share, s_at, "loaded_swing_start")
        if l_at.size:
            self._keep(t, knee, share, l_at, "flexed_landing")
        self.periods_ += n
        self._prev_t, self._prev_knee, self._prev_share = float(t[-1]), float(filled[-1]), \
            float(share[-1])

    def finish(self) -> dict[str, Any]:
        """The figure: ``time_s`` per load band and flexion grade, ``max_flexion_deg`` per load
        band (None: never in the band), the two event counts and the worst events."""
        bands = [_band_name(lo, hi) for lo, hi in LOAD_BANDS]
        grades = [f">={g:g}deg" for g in FLEXION_GRADES_DEG]
        return {
            "load_bands_bw": bands,
            "time_s": {b: {g: round(float(self._time_s[i, j]), 3)
                           for j, g in enumerate(grades)} for i, b in enumerate(bands)},
            "max_flexion_deg": {b: (round(float(self._max_deg[i]), 2)
                                    if self._max_deg[i] > -np.inf else None)
                                for i, b in enumerate(bands)},
            "loaded_swing_starts": self.loaded_swing_starts_,
            "flexed_landings": self.flexed_landings_,
            "worst": [{"t_s": round(t, 3), "kind": kind, "knee_deg": round(k, 2),
                       "load_bw": round(s, 3)}
                      for k, t, s, kind in sorted(self._worst, key=lambda w: (-w[0], w[1]))],
            "criterion": CRITERION,
        }


def flexion_under_load(t_s: np.ndarray, knee_deg: np.ndarray, grf_vertical_n: np.ndarray,
                       body_weight_n: float) -> dict[str, Any]:
    """:class:`FlexionUnderLoad` over whole arrays of control periods (see the module)."""
    f = FlexionUnderLoad(body_weight_n)
    f.add(t_s, knee_deg, grf_vertical_n)
    return f.finish()
