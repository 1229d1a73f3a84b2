"""The PRM's evaluation protocol: tune on one part of the records, report on the other.

Protocol (fixed before the detector of issue 10 was measured; see ``data/prm_split.toml``):

* **Split.** A seeded, group-stratified split of the records into *tune* and *test*
  (:func:`load_split`). Every detector parameter chosen from data is chosen on the tune records
  of gaitndd only (:func:`tune_detector`); the test records are only ever evaluated.
* **Objective.** Mean over the tune records of the heel-strike F1 at a 25 ms tolerance
  (:data:`TUNE_TOLERANCE_S`; stricter than the 50 ms target so that early firing on pre-rises
  counts against a setting), over the grid points that meet the latency target on every tune
  record (median |dt| of the 50 ms matches <= :data:`TUNE_MAX_MEDIAN_S`); ties (within 1e-4) go
  to the larger ``rate_fraction``, then to the grid order. (The latency constraint was added
  after a first run without it chose ``rise_fraction`` = 0.1, whose median |dt| on the tune
  record control2 was 13.3 ms; docs/validation.md states this.)
* **Baseline.** A plain fixed threshold on the normalized heel pressure (strike = first frame at
  or above the threshold after at least :data:`BASELINE_MIN_OFF_S` below it), its threshold
  tuned on the same tune records by the same objective (:func:`tune_baseline`).
* **Metrics.** :mod:`kneectl.evaluation.events` (recall, precision, F1, timing errors) at
  the 50 ms target tolerance, per record, pooled and worst, for the tuned PRM (the shipped
  ``prm.toml``) and the baseline on the same records.

Everything here is computed once per process per record (``functools.lru_cache``): the report
and the tests share the expensive runs.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from kneectl._config import package_data_path
from kneectl.evaluation.events import EventMatch, match_events
from kneectl.recognition.gait_events import detect_contacts
from kneectl.runtime.recognition import RecognitionRun, run_recognition

MATCH_S = 0.05
TUNE_TOLERANCE_S = 0.025
TUNE_MAX_MEDIAN_S = 0.010 + 1e-9  # 3 frames at 300 Hz are 10 ms up to rounding
BASELINE_MIN_OFF_S = 0.1
GRID = {"rate_fraction": (0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
        "rise_fraction": (0.04, 0.06, 0.08, 0.1),
        "slope_fraction": (0.02, 0.03, 0.04)}
# What the first run of the protocol, without the latency constraint, chose (reported).
FIRST_RUN_CHOICE = {"rate_fraction": 0.1, "rise_fraction": 0.1, "slope_fraction": 0.03}
BASELINE_GRID = tuple(round(0.02 * i, 2) for i in range(1, 16))
BASELINE_THRESHOLD = 0.08
"""The baseline's threshold as :func:`tune_baseline` chooses it on the tune records (checked
by a test on ../shared/data), for scoring where the tune records are not at hand
(``kneectl evaluate``)."""


@dataclass(frozen=True)
class Split:
    seed: int
    gaitndd_tune: tuple[str, ...]
    gaitndd_test: tuple[str, ...]
    gaitpdb_tune: tuple[str, ...]
    gaitpdb_test: tuple[str, ...]

    def part(self, dataset: str, record: str) -> str:
        tune = self.gaitndd_tune if dataset == "gaitndd" else self.gaitpdb_tune
        return "tune" if record in tune else "test"


def load_split(path: Path | None = None) -> Split:
    """The fixed record split (``data/prm_split.toml``)."""
    with open(path or package_data_path("prm_split.toml"), "rb") as fh:
        d = tomllib.load(fh)
    return Split(int(d["seed"]), tuple(d["gaitndd"]["tune"]), tuple(d["gaitndd"]["test"]),
                 tuple(d["gaitpdb"]["tune"]), tuple(d["gaitpdb"]["test"]))


@dataclass(frozen=True)
class NddRecord:
    """One gaitndd record: the PRM's run and the reference events of its left foot."""

    name: str
    run: RecognitionRun
    ref_strikes_s: np.ndarray
    ref_toe_offs_s: np.ndarray

    @property
    def heel(self) -> np.ndarray:
        """Normalized left heel (= foot) pressure, as the PRM's detector sees it."""
        return self.run.result.f[:, 0]

    @property
    def t(self) -> np.ndarray:
        return self.run.recording.t


def ts_events(ts: Path) -> tuple[np.ndarray, np.ndarray]:
    """A gaitndd ``.ts`` file's left heel strikes (column 1, elapsed time) and toe-offs (each
    stride's start, end - stride interval, + its stance time: columns 1, 2 and 8), in s."""
    table = np.atleast_2d(np.loadtxt(ts))
    return table[:, 0], table[:, 0] - table[:, 1] + table[:, 7]


@cache
def ndd_record(folder: Path, name: str) -> NddRecord:
    strikes, toe_offs = ts_events(folder / f"{name}.ts")
    run = run_recognition(folder / "raw" / f"{name}.hea")
    return NddRecord(name, run, strikes, toe_offs)


def ndd_names(folder: Path) -> list[str]:
    return sorted(h.stem for h in (folder / "raw").glob("*.hea")
                  if (folder / f"{h.stem}.ts").exists())


def threshold_strikes(x: np.ndarray, threshold: float, fs: float,
                      min_off_s: float = BASELINE_MIN_OFF_S) -> np.ndarray:
    """Baseline: frames where ``x`` reaches ``threshold`` after >= ``min_off_s`` below it."""
    on = x >= threshold
    rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    falls = np.flatnonzero(~on[1:] & on[:-1]) + 1
    out = []
    for r in rises.tolist():
        prev = falls[falls < r]
        if prev.size and (r - prev[-1]) >= min_off_s * fs:
            out.append(r)
    return np.asarray(out, dtype=np.int64)


def _strike_f1(recs: list[NddRecord], strikes: list[np.ndarray], tol: float) -> float:
    return float(np.mean([match_events(r.t[s], r.ref_strikes_s, tol).f1
                          for r, s in zip(recs, strikes, strict=True)]))


def _worst_median_abs_dt(recs: list[NddRecord], strikes: list[np.ndarray]) -> float:
    return max(match_events(r.t[s], r.ref_strikes_s, MATCH_S).median_abs_dt_s
               for r, s in zip(recs, strikes, strict=True))


@dataclass(frozen=True)
class Tuning:
    """A grid search on the tune records: the chosen point and every point's objective."""

    chosen: dict[str, float]
    objective: float
    table: list[tuple[dict[str, float], float]]
    feasible: list[bool]


@cache
def tune_detector(folder: Path, split: Split) -> Tuning:
    """Choose the heel-strike detector's fractions on the tune records (objective above).

    The other detector parameters are those of the packaged ``prm.toml``.
    """
    from kneectl.recognition.config import load_prm_config

    base = load_prm_config().gait_events
    recs = [ndd_record(folder, n) for n in split.gaitndd_tune]
    table = []
    feasible = []
    keys = list(GRID)
    for values in itertools.product(*(GRID[k] for k in keys)):
        point = dict(zip(keys, values, strict=True))
        p = base.model_copy(update=point)
        strikes = [detect_contacts(p, r.run.recording.sampling_rate_hz, r.heel).rises
                   for r in recs]
        table.append((point, _strike_f1(recs, strikes, TUNE_TOLERANCE_S)))
        feasible.append(_worst_median_abs_dt(recs, strikes) <= TUNE_MAX_MEDIAN_S)
    cand = [(pt, o) for (pt, o), ok in zip(table, feasible, strict=True) if ok] or table
    best = max(o for _, o in cand)
    ties = [pt for pt, o in cand if o >= best - 1e-4]
    chosen = max(ties, key=lambda pt: pt["rate_fraction"])
    return Tuning(chosen, best, table, feasible)


@cache
def tune_baseline(folder: Path, split: Split) -> Tuning:
    """The fixed-threshold baseline's threshold, chosen the same way."""
    recs = [ndd_record(folder, n) for n in split.gaitndd_tune]
    table = []
    for thr in BASELINE_GRID:
        strikes = [threshold_strikes(r.heel, thr, r.run.recording.sampling_rate_hz)
                   for r in recs]
        table.append(({"threshold": thr}, _strike_f1(recs, strikes, TUNE_TOLERANCE_S)))
    best = max(o for _, o in table)
    chosen = next(pt for pt, o in table if o >= best - 1e-4)
    return Tuning(chosen, best, table, [True] * len(table))


@dataclass(frozen=True)
class NddResult:
    """Per-record matched-event results on gaitndd (left foot)."""

    name: str
    part: str
    strikes: EventMatch
    toe_offs: EventMatch
    baseline: EventMatch
    repaired_samples: int
    calibration: str


def evaluate_gaitndd(folder: Path, split: Split, baseline_threshold: float,
                     tol: float = MATCH_S) -> list[NddResult]:
    """The shipped PRM and the baseline on every record, at the target tolerance."""
    out = []
    for name in ndd_names(folder):
        r = ndd_record(folder, name)
        hl, _ = r.run.heel_strike_times
        tl, _ = r.run.toe_off_times
        fs = r.run.recording.sampling_rate_hz
        b = r.t[threshold_strikes(r.heel, baseline_threshold, fs)]
        out.append(NddResult(
            name, split.part("gaitndd", name),
            match_events(hl, r.ref_strikes_s, tol, name, "heel_strike"),
            match_events(tl, r.ref_toe_offs_s, tol, name, "toe_off"),
            match_events(b, r.ref_strikes_s, tol, name, "heel_strike (baseline)"),
            int(r.run.recording.meta.get("repaired_samples", 0)), r.run.calibration.method))
    return out


def evaluate_point(folder: Path, names: tuple[str, ...], point: dict[str, float],
                   tol: float = MATCH_S) -> list[EventMatch]:
    """Left heel strikes of the detector at a grid point (gaitndd: heel rises are the strikes)."""
    from kneectl.recognition.config import load_prm_config

    p = load_prm_config().gait_events.model_copy(update=point)
    out = []
    for name in names:
        r = ndd_record(folder, name)
        k = detect_contacts(p, r.run.recording.sampling_rate_hz, r.heel).rises
        out.append(match_events(r.t[k], r.ref_strikes_s, tol, name, "heel_strike"))
    return out
