"""Stress variants: the closed loop on recordings altered the way real ones go wrong.

The 15 gaitpdb recordings are the only walking records here with foot forces, and the TG's
stance rules and the supervisor's thresholds were developed on them. To see how the loop does
on walking it was not tuned on, each of a few recordings is altered in ways that real
recordings and real users differ (deterministic, seeded):

* ``slow20`` / ``fast20``: time stretched by 1.2 / compressed by 0.8 (a slower or a hurried
  walker: 0.8 puts the cadence above the table's range);
* ``prosthetic_x0.3`` / ``prosthetic_x3``: the prosthetic insole's gain x0.3 / x3 (a
  mis-scaled or another make of insole); ``sound_x0.3`` / ``sound_x3``: the other foot's;
* ``noise1`` / ``noise5``: white noise of 1 % / 5 % of each sensor's full scale added;
* the insole variants (gain, noise, spike) alter the 16 sensors the controller reads and
  keep the recorded totals, which the simulated world applies as the feet's real forces; the
  gait variants (stretch, stop) alter both;
* ``stop15``: 15 s of quiet standing spliced into the walk at 60 s (the splice lands the
  prosthetic foot on the ground mid-swing: a forced, early landing such as a stumble);
* ``spike``: one 1e30 sample on the prosthetic heel at 30 s.

Every variant runs through :func:`~kneectl.evaluation.closed_loop.run_closed_loop` (walking
leg, PID, 70 kg) and, as the baseline, the same loop with the supervisor's stance envelope
off. The figures are rendered by :mod:`kneectl.reports.stress` into ``docs/stress.md``.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.evaluation.closed_loop import DEFAULT_MASS_KG, run_closed_loop

RECORDS = ("GaCo02_01", "GaPt07_01", "GaCo07_01")
"""The recordings altered (a control, a patient and the control with the shortest steps)."""

_FS = 100.0  # gaitpdb's rate (Hz)
_LEFT, _RIGHT = slice(1, 9), slice(9, 17)  # the eight sensors under each foot


def _totals(a: np.ndarray) -> np.ndarray:
    a[:, 17] = a[:, _LEFT].sum(axis=1)
    a[:, 18] = a[:, _RIGHT].sum(axis=1)
    return a


def _stretch(a: np.ndarray, factor: float) -> np.ndarray:
    n = int(len(a) * factor)
    x = np.linspace(0.0, len(a) - 1.0, n)
    k = np.arange(len(a), dtype=float)
    return np.column_stack([np.interp(x, k, a[:, j]) for j in range(a.shape[1])])


def _gain(cols: slice, g: float) -> Callable[[np.ndarray, np.random.Generator], np.ndarray]:
    # the insole's sensors only: the totals (columns 17-18) stay the recorded ones, because
    # the simulated world applies them as the foot's real force - a mis-scaled insole does not
    # put three body weights on the leg
    def f(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        b = a.copy()
        b[:, cols] *= g
        return b
    return f


def _noise(share: float) -> Callable[[np.ndarray, np.random.Generator], np.ndarray]:
    # sensor noise is in what the controller reads, not in the world's force: the totals stay
    # (recomputing them from the noisy sensors kicked the swinging foot with phantom forces)
    def f(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        b = a.copy()
        scale = a[:, 1:17].max(axis=0)
        b[:, 1:17] = np.clip(b[:, 1:17] + rng.normal(0.0, 1.0, (len(a), 16)) * scale * share,
                             0.0, None)
        return b
    return f


def _stop(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    k = int(60 * _FS)
    stand = np.repeat(a[:1], int(15 * _FS), axis=0)
    stand[:, 1:] += rng.normal(0.0, 1.0, (len(stand), a.shape[1] - 1)) * 0.005 * \
        np.clip(a[:1, 1:], 1.0, None)
    return _totals(np.vstack([a[:k], np.clip(stand, 0.0, None), a[k:]]))


def _spike(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    b = a.copy()
    b[int(30 * _FS), 9] = 1e30  # the right (prosthetic) heel's first sensor
    return b


VARIANTS: dict[str, Callable[[np.ndarray, np.random.Generator], np.ndarray]] = {
    "slow20": lambda a, rng: _stretch(a, 1.2),
    "fast20": lambda a, rng: _stretch(a, 0.8),
    "prosthetic_x0.3": _gain(_RIGHT, 0.3),
    "prosthetic_x3": _gain(_RIGHT, 3.0),
    "sound_x0.3": _gain(_LEFT, 0.3),
    "sound_x3": _gain(_LEFT, 3.0),
    "noise1": _noise(0.01),
    "noise5": _noise(0.05),
    "stop15": _stop,
    "spike": _spike,
}
"""Name -> the alteration of a gaitpdb array (time, 16 sensors, 2 totals)."""


@dataclass(frozen=True)
class StressRun:
    """One variant through the loop (``baseline_*``: the stance envelope off)."""

    record: str
    variant: str
    duration_s: float
    stop_reason: str
    buckled: bool
    max_flexion_under_load_deg: float
    max_flexion_flexing_under_load_deg: float
    safe_state_s: float
    hazards: tuple[str, ...]
    baseline_buckled: bool
    baseline_max_flexion_flexing_under_load_deg: float
    # the graded flexion under load (kneectl.evaluation.flexion_load): kneectl's run
    loaded_swing_starts: int = 0
    flexed_landings: int = 0

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hazards"] = list(self.hazards)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StressRun:
        return cls(**{**d, "hazards": tuple(d["hazards"])})


def make_variant(array: np.ndarray, variant: str, seed: int = 0) -> np.ndarray:
    """``array`` (a gaitpdb recording) altered by ``variant``, its time column rewritten."""
    b = VARIANTS[variant](array, np.random.default_rng(seed))
    b[:, 0] = np.arange(len(b)) / _FS
    return b


def _num(x: Any) -> float:
    return float(x) if x is not None and math.isfinite(float(x)) else math.nan


def run_variant(gaitpdb: Path, record: str, variant: str, workdir: Path) -> StressRun:
    """One record's variant through the loop, and the baseline."""
    a = np.loadtxt(gaitpdb / f"{record}.txt")
    path = workdir / f"{record}_{variant}.txt"
    np.savetxt(path, make_variant(a, variant), fmt="%.4f", delimiter="\t")
    _, s = run_closed_loop(path, DEFAULT_MASS_KG, None)
    _, b = run_closed_loop(path, DEFAULT_MASS_KG, None, stance_envelope=False)
    codes = sorted({x["code"] for x in s["faults"] if x["event"] == "start"
                    and x["code"] != "implausible_event"})
    return StressRun(record, variant, float(s["duration_s"]), str(s["stop_reason"]),
                     bool(s["buckled"]), _num(s["knee_max_flexion_under_load_deg"]),
                     _num(s["knee_max_flexion_while_flexing_under_load_deg"]),
                     float(s["safe_state_s"]), tuple(codes), bool(b["buckled"]),
                     _num(b["knee_max_flexion_while_flexing_under_load_deg"]),
                     int(s["flexion_under_load"]["loaded_swing_starts"]),
                     int(s["flexion_under_load"]["flexed_landings"]))


def stress_results(gaitpdb: Path, records: Iterable[str] = RECORDS,
                   variants: Iterable[str] = tuple(VARIANTS),
                   progress: Callable[[str], None] | None = None) -> list[StressRun]:
    """Every record x variant (the slow part of ``make stress``: about 10 s a run)."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        for r in records:
            for v in variants:
                if progress is not None:
                    progress(f"{r} {v}")
                out.append(run_variant(gaitpdb, r, v, Path(d)))
    return out
