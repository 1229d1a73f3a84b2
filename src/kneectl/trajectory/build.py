"""Building the lookup table by regression (patent FIG. 19, blocks 500-512).

Each training cycle is one gait cycle of the prosthetic-side leg (heel strike to heel strike)
with its cadence, knee angle (deg), knee moment (N·m/kg) and, for static characteristics, the
four localized pressures (ipsilateral heel, MP, contralateral heel, MP). Cycles are resampled to
``samples_per_cycle`` points, broken down by portion, phase and speed (block 508) - one speed bin
per distinct cadence (cycles within ``merge_steps_per_min`` share a bin) - and each cell is fitted
by least squares with a small ridge penalty (block 510), which keeps sparse cells stable. A cell
with fewer samples than coefficients is marked and takes its neighbour phase's coefficients,
never zeros.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kneectl.trajectory.table import (
    FORMAT,
    VERSION,
    Entry,
    Fallback,
    Source,
    StaticFit,
    TableFile,
    TimeFit,
)

FloatArray = NDArray[np.float64]

DEFAULT_FALLBACKS = {
    "BTW": Fallback(portion="CTW"), "ETW": Fallback(portion="CTW"),
    "STA": Fallback(portion="CTW", phase=0), "SDW": Fallback(portion="CTW", phase=0),
    "SIT": Fallback(portion="CTW", phase=0), "SUP": Fallback(portion="CTW", phase=0),
    "BGU": Fallback(portion="CGU"), "EGU": Fallback(portion="CGU"),
    "BGD": Fallback(portion="CGD"), "EGD": Fallback(portion="CGD"),
    "BUW": Fallback(portion="CTW"), "CUW": Fallback(portion="CTW"),
    "EUW": Fallback(portion="CTW"), "BDW": Fallback(portion="CTW"),
    "CDW": Fallback(portion="CTW"), "EDW": Fallback(portion="CTW"),
    "ECW": Fallback(portion="CTW"), "CGU": Fallback(portion="CTW"),
    "CGD": Fallback(portion="CTW"),
}


@dataclass(frozen=True)
class TrainingCycle:
    """One cycle of training data (arrays over the cycle fraction 0..1)."""

    label: str
    portion: str
    cadence_steps_per_min: float
    cycle: FloatArray
    knee_angle_deg: FloatArray
    knee_moment_nm_per_kg: FloatArray
    pressures: FloatArray | None = None   # (n, 4) or None


def _ridge(a: FloatArray, y: FloatArray, lam: float) -> FloatArray:
    n = a.shape[1]
    reg = lam * np.eye(n)
    reg[0, 0] = 0.0  # do not shrink the intercept
    return np.asarray(np.linalg.solve(a.T @ a + reg, a.T @ y), dtype=np.float64)


def _static_design(p: FloatArray, pmin: FloatArray, pmax: FloatArray, order: int) -> FloatArray:
    span = np.where(pmax - pmin > 0, pmax - pmin, 1.0)
    x = np.clip((p - pmin) / span, 0.0, 1.0)
    x = np.where(pmax - pmin > 0, x, 0.0)
    cols = [np.ones(p.shape[0])]
    for j in range(4):
        for i in range(1, order + 1):
            cols.append(x[:, j] ** i)
    return np.column_stack(cols)


def _fit_static(p: FloatArray, ya: FloatArray, ym: FloatArray, order: int, ridge: float,
                ) -> tuple[StaticFit, float, float]:
    pmin, pmax = p.min(axis=0), p.max(axis=0)
    d = _static_design(p, pmin, pmax, order)
    sa, sm = _ridge(d, ya, ridge), _ridge(d, ym, ridge)
    fit = StaticFit(angle=sa.tolist(), moment=sm.tolist(), pmin=pmin.tolist(), pmax=pmax.tolist())
    return (fit, float(np.sqrt(np.mean((d @ sa - ya) ** 2))),
            float(np.sqrt(np.mean((d @ sm - ym) ** 2))))


def build_table(cycles: Sequence[TrainingCycle], sources: Sequence[Source], n_phases: int = 25,
                order_time: int = 3, order_static: int = 1, ridge: float = 1e-6,
                samples_per_cycle: int = 1000, merge_steps_per_min: float = 1.0,
                created_by: str = "kneectl table build", linear_variant: bool = False,
                binary_threshold_bw: float = 0.02, min_code_samples: int = 10) -> TableFile:
    """Fit every (portion, phase, speed) cell of the table from the training cycles.

    ``linear_variant`` adds FIG. 20-21's breakdown: within each cell, a linear static
    characteristic per binary-formatted pressure code (pressure j >= ``binary_threshold_bw``
    sets bit j), for the codes with at least ``min_code_samples`` samples.
    """
    grid = (np.arange(samples_per_cycle) + 0.5) / samples_per_cycle
    # group cycles into speed bins per portion
    bins: dict[tuple[str, float], list[TrainingCycle]] = {}
    for c in sorted(cycles, key=lambda c: (c.portion, c.cadence_steps_per_min)):
        key = None
        for (por, cad) in bins:
            if por == c.portion and abs(cad - c.cadence_steps_per_min) <= merge_steps_per_min:
                key = (por, cad)
        bins.setdefault(key or (c.portion, c.cadence_steps_per_min), []).append(c)
    entries: list[Entry] = []
    for (portion, _), group in bins.items():
        speed = float(np.mean([c.cadence_steps_per_min for c in group]))
        res = [(np.interp(grid, c.cycle, c.knee_angle_deg),
                np.interp(grid, c.cycle, c.knee_moment_nm_per_kg),
                None if c.pressures is None else np.column_stack(
                    [np.interp(grid, c.cycle, c.pressures[:, j]) for j in range(4)]))
               for c in group]
        phase_of = np.minimum((grid * n_phases).astype(int), n_phases - 1)
        tau = grid * n_phases - phase_of
        cell_entries: list[Entry | None] = []
        for ph in range(n_phases):
            sel = phase_of == ph
            t = np.concatenate([tau[sel]] * len(res))
            ya = np.concatenate([r[0][sel] for r in res])
            ym = np.concatenate([r[1][sel] for r in res])
            if t.size < order_time + 1:
                cell_entries.append(None)
                continue
            a = np.column_stack([t**i for i in range(order_time + 1)])
            ca, cm = _ridge(a, ya, ridge), _ridge(a, ym, ridge)
            rmse_a = float(np.sqrt(np.mean((a @ ca - ya) ** 2)))
            rmse_m = float(np.sqrt(np.mean((a @ cm - ym) ** 2)))
            static = None
            s_ra = s_rm = None
            by_code: dict[str, StaticFit] | None = None
            if all(r[2] is not None for r in res):
                p = np.concatenate([r[2][sel] for r in res])  # type: ignore[index]
                static, s_ra, s_rm = _fit_static(p, ya, ym, order_static, ridge)
                if linear_variant:
                    bits = (p >= binary_threshold_bw).astype(int)
                    codes = bits[:, 0] | bits[:, 1] << 1 | bits[:, 2] << 2 | bits[:, 3] << 3
                    by_code = {}
                    for code in np.unique(codes):
                        cs = codes == code
                        if cs.sum() >= min_code_samples:
                            by_code[str(int(code))] = _fit_static(p[cs], ya[cs], ym[cs], 1,
                                                                  ridge)[0]
            cell_entries.append(Entry(
                portion=portion, phase=ph, speed_steps_per_min=speed,
                time=TimeFit(angle=ca.tolist(), moment=cm.tolist()), static=static,
                n_samples=int(t.size), n_cycles=len(group), rmse_angle_deg=rmse_a,
                rmse_moment_nm_per_kg=rmse_m, static_rmse_angle_deg=s_ra,
                static_rmse_moment_nm_per_kg=s_rm, by_code=by_code or None))
        for ph in range(n_phases):
            e = cell_entries[ph]
            if e is None:
                # too little data: take the nearest phase that has a fit, marked
                near = min((q for q in range(n_phases) if cell_entries[q] is not None),
                           key=lambda q: abs(q - ph))
                src = cell_entries[near]
                assert src is not None
                e = src.model_copy(update={"phase": ph, "n_samples": 0,
                                           "fallback": f"phase {near} (too few samples)"})
            entries.append(e)
    units = {"knee_angle": "deg, flexion positive", "knee_moment": "N·m/kg, extension positive",
             "speed": "steps/min (cadence)",
             "time_input": "time within the phase as a fraction of the phase (0..1)",
             "pressure_input": "ipsilateral heel, MP, contralateral heel, MP; each set into "
                               "[0, 1] by its range in the entry (pmin, pmax)"}
    return TableFile(format=FORMAT, version=VERSION, created_by=created_by,
                     sources=list(sources), units=units, n_phases=n_phases,
                     order_time=order_time, order_static=order_static, ridge=ridge,
                     binary_threshold_bw=binary_threshold_bw,
                     body_weight_normalization=(
                         "moments divided by body mass (N·m/kg); pressures normalized per entry "
                         "to [0, 1] (block 502/506), so the table is independent of body weight"),
                     portion_fallbacks=DEFAULT_FALLBACKS, entries=entries)
