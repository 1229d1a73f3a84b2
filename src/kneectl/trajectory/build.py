"""Building the lookup table by regression (patent FIG. 19, blocks 500-512).

Each training cycle is one gait cycle of the prosthetic-side leg (heel strike to heel strike)
with its cadence, knee angle (deg), knee moment (N·m/kg) and, for static characteristics, the
four localized pressures (ipsilateral heel, MP, contralateral heel, MP). Cycles are resampled to
``samples_per_cycle`` points, broken down by portion, phase and speed (block 508) - one speed bin
per distinct cadence (cycles within ``merge_steps_per_min`` share a bin) - and each cell is fitted
by least squares with a small ridge penalty (block 510), which keeps sparse cells stable. A cell
with fewer samples than coefficients is marked and takes its neighbour phase's coefficients,
never zeros.

A cycle may carry no moment (``knee_moment_nm_per_kg=None``: a C3D stance off the force plates,
where the file's moment lacks the ground reaction); the angle is fitted from every cycle of the
bin and the moment from those that have one. A speed bin with no moment at all takes the moment
coefficients of the nearest speed bin of its portion that has them, marked in ``fallback``.

**Speed dimension by regression** (:func:`fit_speed_dimension`, ``speed_fit="cv"``, the
default): the bins' time equations are regressed on cadence per (portion, phase) and quantity -
constant, a line with its slope shrunk toward 0 (clamped, or extrapolated a fixed span), a
parabola, or the per-bin fits - with the model chosen per portion and quantity by inner
cross-validation on the training cycles only (leave one subject, else one speed bin, out); the
chosen model's values at the bins become the entries, so the file format and the O(1)
evaluation stay. The rule was fixed before the outer folds were run: docs/trajectory.md.

**Speed model** (:class:`SpeedModel`, :func:`modelled_cycles`): a table built from a few
gait-lab recordings covers only their cadences, and with one subject per cadence its speed
axis mostly separates subjects. The extended recipe pools the measured level-walking cycles into
one curve at their mean cadence and adds modelled curves at other cadences: at each point of
the cycle, knee angle and moment change linearly with the dimensionless cadence
``cadence / 60 * sqrt(L / g)`` (Hof 1996 scaling; per-point linear speed effects: Hanlon &
Anderson 2006, Schwartz et al. 2008), with the slopes of published speed-stratified means
(:func:`fit_speed_model`). The entries built from modelled curves are marked ``modelled``.
See docs/trajectory.md for the model, its sources and its validation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kneectl.trajectory.config import SpeedFitConfig, load_tg_config
from kneectl.trajectory.table import (
    FORMAT,
    VERSION,
    Entry,
    Fallback,
    Source,
    SpeedFitInfo,
    SpeedModelInfo,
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
    knee_moment_nm_per_kg: FloatArray | None  # None: no valid moment for this cycle
    pressures: FloatArray | None = None   # (n, 4) or None
    foot_off_fraction: float | None = None
    """Where this foot's toe-off falls in the cycle (0..1; None: not measured): the user's
    stance/swing split, which the evaluation's ``user_split`` TG reads as the PRM would."""


def terminal_stance_extension_deg(cycles: Sequence[TrainingCycle]) -> float:
    """Mean over the level-walking (CTW) cycles of the knee's least flexion in 30-55 % of the
    cycle (deg): the late-stance extension, the landmark a knee angle's zero is judged by."""
    mins = []
    for c in cycles:
        sel = (c.portion == "CTW") & (c.cycle >= 0.30) & (c.cycle <= 0.55)
        if np.any(sel):
            mins.append(float(np.min(c.knee_angle_deg[sel])))
    if not mins:
        raise ValueError("no level-walking cycle to find the knee's late-stance extension in")
    return float(np.mean(mins))


def align_knee_zero(groups: Sequence[Sequence[TrainingCycle]],
                    ) -> tuple[list[TrainingCycle], list[float]]:
    """Shift every group's knee angles (one group per source, i.e. per laboratory and marker
    protocol) so that its late-stance extension (:func:`terminal_stance_extension_deg`) equals
    the first group's; returns the cycles and the offset (deg) added to each group.

    Each protocol puts the knee's zero elsewhere (Bovi's curves stay above 7 deg through
    stance, BMClab's reach about 0): mixing them unaligned blurs the table's angles by the
    difference. The shapes are left as they are; moments are not touched.
    """
    ref = terminal_stance_extension_deg(groups[0])
    out: list[TrainingCycle] = []
    offsets = []
    for g in groups:
        off = ref - terminal_stance_extension_deg(g)
        offsets.append(off)
        out += [dataclasses.replace(c, knee_angle_deg=c.knee_angle_deg + off) for c in g]
    return out, offsets


G = 9.81  # m/s^2


def dimensionless_cadence(cadence_steps_per_min: float, leg_length_m: float) -> float:
    """Hof's (1996) dimensionless cadence: steps/s over sqrt(g / L)."""
    return float(cadence_steps_per_min) / 60.0 * float(np.sqrt(leg_length_m / G))


@dataclass(frozen=True)
class SpeedModel:
    """Per-point linear change of the knee's angle (deg) and moment (N·m/kg) per unit of
    dimensionless cadence, on ``grid`` (cycle fractions)."""

    name: str
    citation: str
    grid: FloatArray
    angle_slope_deg: FloatArray
    moment_slope_nm_per_kg: FloatArray


def _grid(samples: int) -> FloatArray:
    return (np.arange(samples) + 0.5) / samples


def fit_speed_model(curves: Sequence[TrainingCycle], dimensionless_cadences: Sequence[float],
                    name: str, citation: str, samples: int = 200) -> SpeedModel:
    """Least-squares slope, at every point of the cycle, of the curves' knee angle and moment
    on their dimensionless cadence (speed-stratified mean curves of one population)."""
    if len(curves) < 2 or len(curves) != len(dimensionless_cadences):
        raise ValueError("need at least two curves, each with its dimensionless cadence")
    g = _grid(samples)
    x = np.asarray(dimensionless_cadences, float)
    xc = x - x.mean()
    a = np.array([_on_grid(g, c.cycle, c.knee_angle_deg) for c in curves])
    m = np.array([_on_grid(g, c.cycle, c.knee_moment_nm_per_kg) for c in curves
                  if c.knee_moment_nm_per_kg is not None])
    if m.shape[0] != len(curves):
        raise ValueError("every curve of a speed model needs a knee moment")
    den = float(xc @ xc)
    return SpeedModel(name, citation, g, (xc @ (a - a.mean(axis=0))) / den,
                      (xc @ (m - m.mean(axis=0))) / den)


def pooled_cycle(cycles: Sequence[TrainingCycle], label: str, samples: int = 200,
                 model: SpeedModel | None = None, leg_length_m: float = 0.0) -> TrainingCycle:
    """The mean of level-walking cycles on a common grid, at their mean cadence (moment: mean
    of the cycles that have one; pressures: mean when every cycle has them). With a speed
    ``model`` (and the ``leg_length_m`` that turns steps/min into dimensionless cadence) each
    cycle is first moved by the model from its own cadence to the mean cadence, so that cycles
    at other cadences - and a moment known for only some of them - are pooled at one speed."""
    g = _grid(samples)
    cbar = float(np.mean([c.cadence_steps_per_min for c in cycles]))

    def shift(c: TrainingCycle, slope: FloatArray | None) -> FloatArray:
        if slope is None:
            return np.zeros(g.size)
        d = (dimensionless_cadence(cbar, leg_length_m)
             - dimensionless_cadence(c.cadence_steps_per_min, leg_length_m))
        return np.asarray(np.interp(g, model.grid, slope) * d, dtype=np.float64)  # type: ignore[union-attr]

    sa = None if model is None else model.angle_slope_deg
    sm = None if model is None else model.moment_slope_nm_per_kg
    a = np.nanmean([_on_grid(g, c.cycle, c.knee_angle_deg) + shift(c, sa) for c in cycles],
                   axis=0)
    ms = [_on_grid(g, c.cycle, c.knee_moment_nm_per_kg) + shift(c, sm) for c in cycles
          if c.knee_moment_nm_per_kg is not None]
    m = np.nanmean(ms, axis=0) if ms else None
    p = None
    if all(c.pressures is not None for c in cycles):
        p = np.nanmean([np.column_stack([_on_grid(g, c.cycle, c.pressures[:, j])
                                         for j in range(4)])
                        for c in cycles if c.pressures is not None], axis=0)
    return TrainingCycle(label, "CTW", cbar, g, a, m, p)


def modelled_cycles(base: TrainingCycle, model: SpeedModel, cadences: Sequence[float],
                    leg_length_m: float) -> list[TrainingCycle]:
    """``base`` moved to each cadence (steps/min) by the speed model: at every point,
    + slope x (dimensionless cadence there - at the base's cadence), with ``leg_length_m`` the
    leg length that turns steps/min into dimensionless cadence. Pressures are the base's."""
    c0 = dimensionless_cadence(base.cadence_steps_per_min, leg_length_m)
    sa = np.interp(base.cycle, model.grid, model.angle_slope_deg)
    sm = np.interp(base.cycle, model.grid, model.moment_slope_nm_per_kg)
    out = []
    for cad in cadences:
        d = dimensionless_cadence(cad, leg_length_m) - c0
        out.append(dataclasses.replace(
            base, label=f"modelled:{cad:.1f}", cadence_steps_per_min=float(cad),
            knee_angle_deg=base.knee_angle_deg + sa * d,
            knee_moment_nm_per_kg=(None if base.knee_moment_nm_per_kg is None
                                   else base.knee_moment_nm_per_kg + sm * d)))
    return out


def mark_modelled(table: TableFile, info: SpeedModelInfo) -> TableFile:
    """The table with its entries at ``info``'s modelled speeds marked ``modelled``."""
    mod = {round(s, 6) for s in info.modelled_speeds_steps_per_min}
    note = (f"{info.name}: {info.measured_speed_steps_per_min:.1f} steps/min measured curve "
            "moved by the speed model")
    entries = [e.model_copy(update={"modelled": note})
               if round(e.speed_steps_per_min, 6) in mod else e for e in table.entries]
    return table.model_copy(update={"entries": entries, "speed_model": info})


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


def _on_grid(grid: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
    """``y(x)`` linearly interpolated on ``grid``; NaN where the nearest sample of ``x`` is more
    than 1.5 sample spacings away (outside the cycle's recorded span or inside a gap), so a
    partly recorded cycle is never extrapolated."""
    out = np.interp(grid, x, y)
    if x.size > 1:
        dx = float(np.median(np.diff(x)))
        i = np.clip(np.searchsorted(x, grid), 1, x.size - 1)
        near = np.minimum(np.abs(grid - x[i - 1]), np.abs(grid - x[i]))
        out[near > 1.5 * dx] = np.nan
    return np.asarray(out, dtype=np.float64)


def _fill_moments(entries: list[Entry], missing: list[int]) -> None:
    """Moment coefficients of the bins that had no moment: the nearest speed bin of the same
    portion and phase that has them (marked); a portion without any moment is an error."""
    lacking = set(missing)
    for i in missing:
        e = entries[i]
        donors = [d for j, d in enumerate(entries) if j not in lacking
                  and d.portion == e.portion and d.phase == e.phase]
        if not donors:
            raise ValueError(f"portion {e.portion}: no training cycle has a knee moment")
        d = min(donors, key=lambda d: abs(d.speed_steps_per_min - e.speed_steps_per_min))
        note = f"moment from {d.speed_steps_per_min:.1f} steps/min (no moment in this bin)"
        entries[i] = e.model_copy(update={
            "time": TimeFit(angle=e.time.angle, moment=d.time.moment),
            "rmse_moment_nm_per_kg": d.rmse_moment_nm_per_kg,
            "fallback": f"{e.fallback}; {note}" if e.fallback else note})


def build_table(cycles: Sequence[TrainingCycle], sources: Sequence[Source], n_phases: int = 25,
                order_time: int = 3, order_static: int = 1, ridge: float = 1e-6,
                samples_per_cycle: int = 1000, merge_steps_per_min: float = 1.0,
                created_by: str = "kneectl table build", linear_variant: bool = False,
                binary_threshold_bw: float = 0.02, min_code_samples: int = 10,
                knee_floor_deg: float | None = 0.0, speed_fit: str = "cv",
                group_of: Callable[[TrainingCycle], str] | None = None,
                speed_fit_config: SpeedFitConfig | None = None) -> TableFile:
    """Fit every (portion, phase, speed) cell of the table from the training cycles.

    ``linear_variant`` adds FIG. 20-21's breakdown: within each cell, a linear static
    characteristic per binary-formatted pressure code (pressure j >= ``binary_threshold_bw``
    sets bit j), for the codes with at least ``min_code_samples`` samples. ``knee_floor_deg``:
    the least knee angle the table commands (0: never hyperextension; None: no floor).

    ``speed_fit``: ``"cv"`` regresses the time equations on cadence with the model chosen by
    inner cross-validation (:func:`fit_speed_dimension`; ``group_of`` names each cycle's
    subject for the inner folds, ``speed_fit_config`` defaults to ``[build]`` of tg.toml);
    ``"bins"`` keeps one independent fit per speed bin.
    """
    if speed_fit not in ("cv", "bins"):
        raise ValueError(f"speed_fit must be 'cv' or 'bins', not {speed_fit!r}")
    grid = (np.arange(samples_per_cycle) + 0.5) / samples_per_cycle
    # group cycles into speed bins per portion
    bins: dict[tuple[str, float], list[TrainingCycle]] = {}
    members: dict[tuple[str, float], list[int]] = {}
    order = sorted(range(len(cycles)),
                   key=lambda i: (cycles[i].portion, cycles[i].cadence_steps_per_min))
    for i in order:
        c = cycles[i]
        key = None
        for (por, cad) in bins:
            if por == c.portion and abs(cad - c.cadence_steps_per_min) <= merge_steps_per_min:
                key = (por, cad)
        key = key or (c.portion, c.cadence_steps_per_min)
        bins.setdefault(key, []).append(c)
        members.setdefault(key, []).append(i)
    bin_of = {i: b for b, key in enumerate(bins) for i in members[key]}
    entries: list[Entry] = []
    moment_less: list[int] = []  # indices into entries of bins without any moment
    for (portion, _), group in bins.items():
        speed = float(np.mean([c.cadence_steps_per_min for c in group]))
        with_m = [c for c in group if c.knee_moment_nm_per_kg is not None]
        angles = [_on_grid(grid, c.cycle, c.knee_angle_deg) for c in group]
        moments = [_on_grid(grid, c.cycle, c.knee_moment_nm_per_kg) for c in with_m
                   if c.knee_moment_nm_per_kg is not None]
        # static characteristics need pressures and moments for every cycle of the bin
        press = None
        if with_m and len(with_m) == len(group) and all(c.pressures is not None for c in group):
            press = [np.column_stack([_on_grid(grid, c.cycle, c.pressures[:, j])
                                      for j in range(4)])
                     for c in group if c.pressures is not None]
        phase_of = np.minimum((grid * n_phases).astype(int), n_phases - 1)
        tau = grid * n_phases - phase_of
        cell_entries: list[Entry | None] = []
        has_moment = [False] * n_phases
        for ph in range(n_phases):
            sel = phase_of == ph
            t = np.concatenate([tau[sel]] * len(angles))
            ya = np.concatenate([r[sel] for r in angles])
            fin = np.isfinite(ya)   # samples outside a cycle's recorded span are not fitted
            t, ya = t[fin], ya[fin]
            if t.size < order_time + 1:
                cell_entries.append(None)
                continue
            a = np.column_stack([t**i for i in range(order_time + 1)])
            ca = _ridge(a, ya, ridge)
            rmse_a = float(np.sqrt(np.mean((a @ ca - ya) ** 2)))
            cm_list: list[float] = [0.0] * (order_time + 1)  # replaced below when no moment
            rmse_m = 0.0
            tm = np.concatenate([tau[sel]] * len(moments)) if moments else np.empty(0)
            ym = np.concatenate([r[sel] for r in moments]) if moments else np.empty(0)
            tm, ym = tm[np.isfinite(ym)], ym[np.isfinite(ym)]
            if tm.size >= order_time + 1:
                am = np.column_stack([tm**i for i in range(order_time + 1)])
                cm = _ridge(am, ym, ridge)
                cm_list = cm.tolist()
                has_moment[ph] = True
                rmse_m = float(np.sqrt(np.mean((am @ cm - ym) ** 2)))
            static = None
            s_ra = s_rm = None
            by_code: dict[str, StaticFit] | None = None
            if press is not None:
                p = np.concatenate([r[sel] for r in press])
                ya_all = np.concatenate([r[sel] for r in angles])
                ym_all = np.concatenate([r[sel] for r in moments])
                ok = np.isfinite(p).all(axis=1) & np.isfinite(ya_all) & np.isfinite(ym_all)
                p, ya_s, ym_all = p[ok], ya_all[ok], ym_all[ok]
            if press is not None and p.shape[0] > 4 * order_static + 1:
                static, s_ra, s_rm = _fit_static(p, ya_s, ym_all, order_static, ridge)
                if linear_variant:
                    bits = (p >= binary_threshold_bw).astype(int)
                    codes = bits[:, 0] | bits[:, 1] << 1 | bits[:, 2] << 2 | bits[:, 3] << 3
                    by_code = {}
                    for code in np.unique(codes):
                        cs = codes == code
                        if cs.sum() >= min_code_samples:
                            by_code[str(int(code))] = _fit_static(p[cs], ya_s[cs], ym_all[cs],
                                                                  1, ridge)[0]
            cell_entries.append(Entry(
                portion=portion, phase=ph, speed_steps_per_min=speed,
                time=TimeFit(angle=ca.tolist(), moment=cm_list), static=static,
                n_samples=int(t.size), n_cycles=len(group), rmse_angle_deg=rmse_a,
                rmse_moment_nm_per_kg=rmse_m, static_rmse_angle_deg=s_ra,
                static_rmse_moment_nm_per_kg=s_rm, by_code=by_code or None))
        fitted = [(q, c) for q, c in enumerate(cell_entries) if c is not None]
        if not fitted:
            raise ValueError(f"{portion} at {speed:.1f} steps/min: no phase of the cycle has "
                             f"the {order_time + 1} samples a fit needs ({len(group)} cycles)")
        for ph in range(n_phases):
            e = cell_entries[ph]
            if e is None:
                # too little data: take the nearest phase that has a fit, marked
                near, src = min(fitted, key=lambda qc: abs(qc[0] - ph))
                e = src.model_copy(update={"phase": ph, "n_samples": 0,
                                           "fallback": f"phase {near} (too few samples)"})
                has_moment[ph] = has_moment[near]
            if not has_moment[ph]:
                moment_less.append(len(entries))
            entries.append(e)
    _fill_moments(entries, moment_less)
    infos = None
    if speed_fit == "cv":
        entries, infos = fit_speed_dimension(
            entries, cycles, bin_of, group_of, n_phases, order_time, ridge, samples_per_cycle,
            speed_fit_config or load_tg_config().build)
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
                     portion_fallbacks=DEFAULT_FALLBACKS, entries=entries,
                     knee_floor_deg=knee_floor_deg, speed_fit=infos)


# --- the speed dimension by regression (docs/trajectory.md) ----------------------------------


@dataclass(frozen=True)
class _Unit:
    """One bin's (or one subject's part of one bin's) time coefficients per phase."""

    bin: int
    group: str
    cadence: float
    n_cycles: int
    n_moment: int
    angle: FloatArray    # (n_phases, k); NaN rows: that phase has no fit
    moment: FloatArray


@dataclass(frozen=True)
class _Candidate:
    name: str
    kind: str      # "constant", "linear", "quadratic", "bins"
    k: float = 1.0
    extrapolate: bool = False
    min_cadences: int = 1


def speed_candidates(shrinkage: Sequence[float]) -> list[_Candidate]:
    """The candidate cadence models, simplest first (the order that breaks ties)."""
    out = [_Candidate("constant", "constant")]
    for k in shrinkage:
        out.append(_Candidate(f"linear k={k:g}", "linear", k, False, 2))
        out.append(_Candidate(f"linear k={k:g} extrapolated", "linear", k, True, 2))
    out += [_Candidate("quadratic", "quadratic", min_cadences=3), _Candidate("bins", "bins")]
    return out


def _unit_coeffs(cycles: Sequence[TrainingCycle], grid: FloatArray, n_phases: int,
                 order: int, ridge: float) -> tuple[FloatArray, FloatArray]:
    """Per phase the cubic time coefficients of angle and moment of ``cycles`` pooled (NaN
    rows where a phase has too few samples; moment NaN where no cycle has one)."""
    phase_of = np.minimum((grid * n_phases).astype(int), n_phases - 1)
    tau = grid * n_phases - phase_of
    k = order + 1
    out = []
    for moment in (False, True):
        ys = [c.knee_moment_nm_per_kg if moment else c.knee_angle_deg for c in cycles]
        rows = [_on_grid(grid, c.cycle, y) for c, y in zip(cycles, ys, strict=True)
                if y is not None]
        co = np.full((n_phases, k), np.nan)
        for ph in range(n_phases):
            if not rows:
                break
            sel = phase_of == ph
            t = np.concatenate([tau[sel]] * len(rows))
            y = np.concatenate([r[sel] for r in rows])
            fin = np.isfinite(y)
            if fin.sum() < k:
                continue
            co[ph] = _ridge(np.column_stack([t[fin] ** i for i in range(k)]), y[fin], ridge)
        out.append(co)
    return out[0], out[1]


def _param_model(cand: _Candidate, x: FloatArray, w: FloatArray, y: FloatArray,
                 q: FloatArray) -> FloatArray:
    """A parametric candidate fitted per phase to units at cadences ``x`` (n,) with weights
    ``w`` (n, P) and coefficients ``y`` (n, P, k), evaluated at cadences ``q`` (m,): (m, P, k)
    (NaN for a phase without data)."""
    y = np.where(w[:, :, None] > 0, y, 0.0)
    sw = w.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.einsum("np,npk->pk", w, y) / sw[:, None]
        xbar = (w * x[:, None]).sum(axis=0) / sw
    d = q[:, None] - xbar[None, :]                                  # (m, P)
    if cand.kind == "constant":
        return np.broadcast_to(mean, (q.size, *mean.shape)).copy()
    xc = x[:, None] - xbar[None, :]
    if cand.kind == "linear":
        sxx = (w * xc**2).sum(axis=0)
        sxy = np.einsum("np,np,npk->pk", w, xc, y)
        with np.errstate(invalid="ignore", divide="ignore"):
            b = np.where(sxx[:, None] > 1e-12, sxy / sxx[:, None], 0.0)
        return np.asarray(mean[None] + cand.k * b[None] * d[:, :, None], dtype=np.float64)
    # quadratic: weighted least squares per phase on the standardized cadence
    out = np.full((q.size, *mean.shape), np.nan)
    for p in range(w.shape[1]):
        wp = w[:, p]
        if wp.sum() <= 0:
            continue
        s = float(np.sqrt((wp * xc[:, p] ** 2).sum() / wp.sum())) or 1.0
        z = xc[:, p] / s
        a = np.column_stack([np.ones_like(z), z, z**2]) * np.sqrt(wp)[:, None]
        coef, *_ = np.linalg.lstsq(a, y[:, p, :] * np.sqrt(wp)[:, None], rcond=None)
        zq = d[:, p] / s
        out[:, p, :] = np.column_stack([np.ones_like(zq), zq, zq**2]) @ coef
    return out


def _interp_nodes(q: float, xs: FloatArray, v: FloatArray) -> FloatArray:
    """The table's evaluation in cadence: linear between the two bracketing nodes, clamped
    outside; ``xs`` (m,) increasing, ``v`` (m, k) -> (k,)."""
    if q <= xs[0] or xs.size == 1:
        return np.asarray(v[0], dtype=np.float64)
    if q >= xs[-1]:
        return np.asarray(v[-1], dtype=np.float64)
    i = int(np.searchsorted(xs, q, side="right"))
    t = (q - xs[i - 1]) / (xs[i] - xs[i - 1])
    return np.asarray(v[i - 1] + t * (v[i] - v[i - 1]), dtype=np.float64)


def _table_nodes(cand: _Candidate, units: Sequence[_Unit], w: FloatArray, y: FloatArray,
                 extrapolation: float) -> tuple[list[FloatArray], list[FloatArray]]:
    """The nodes (cadences, coefficients) per phase that a table built from ``units`` with
    ``cand`` holds: one node per bin (the bin's weighted cadence), plus the two extrapolation
    nodes. Per phase only the bins that have data there."""
    bins = sorted({u.bin for u in units})
    x = np.array([u.cadence for u in units])
    n = np.array([float(u.n_cycles) for u in units])
    ub = np.array([u.bin for u in units])
    members = [np.flatnonzero(ub == b) for b in bins]
    bx = np.array([float(np.average(x[m], weights=n[m])) for m in members])
    order = np.argsort(bx)
    bins = [bins[i] for i in order]
    members = [members[i] for i in order]
    bx = bx[order]
    bin_w = np.array([w[m].sum(axis=0) for m in members])    # (bins, P)
    if cand.kind == "bins":
        vals = np.full((len(bins), w.shape[1], y.shape[2]), np.nan)
        for j, idx in enumerate(members):
            wb = w[idx]
            yb = np.where(wb[:, :, None] > 0, y[idx], 0.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                vals[j] = np.einsum("np,npk->pk", wb, yb) / wb.sum(axis=0)[:, None]
        xs_all = bx
    else:
        xs_all = bx
        if cand.extrapolate:
            xs_all = np.concatenate(([bx[0] - extrapolation], bx, [bx[-1] + extrapolation]))
        vals = _param_model(cand, x, w, y, xs_all)
        # a phase's nodes: the bins with data there (the model's value is defined everywhere)
    xs_out, v_out = [], []
    for p in range(w.shape[1]):
        have = bin_w[:, p] > 0
        if cand.kind != "bins" and cand.extrapolate:
            have = np.concatenate(([have.any()], have, [have.any()]))
        ok = have & np.isfinite(vals[:, p, 0])
        xs_out.append(xs_all[ok])
        v_out.append(vals[ok, p, :])
    return xs_out, v_out


def _inner_cv(cands: Sequence[_Candidate], units: Sequence[_Unit], w: FloatArray,
              y: FloatArray, folds: list[list[int]], basis: FloatArray,
              extrapolation: float) -> dict[str, float]:
    """Each eligible candidate's inner-CV score: mean over the folds of the held-out units'
    RMSE (over phases and ``basis``'s points per phase, weighted by cycles)."""
    scores: dict[str, float] = {}
    for cand in cands:
        errs = []
        ok = True
        for held in folds:
            out_ = set(held)
            tr = [i for i in range(len(units)) if i not in out_]
            if len({units[i].bin for i in tr}) < cand.min_cadences:
                ok = False
                break
            xs, vs = _table_nodes(cand, [units[i] for i in tr], w[tr], y[tr], extrapolation)
            se = wsum = 0.0
            for i in held:
                for p in range(w.shape[1]):
                    if w[i, p] <= 0 or xs[p].size == 0:
                        continue
                    d = (_interp_nodes(units[i].cadence, xs[p], vs[p]) - y[i, p]) @ basis.T
                    se += w[i, p] * float(np.mean(d**2))
                    wsum += w[i, p]
            if wsum > 0:
                errs.append(float(np.sqrt(se / wsum)))
        if ok and errs:
            scores[cand.name] = float(np.mean(errs))
    return scores


def fit_speed_dimension(entries: list[Entry], cycles: Sequence[TrainingCycle],
                        bin_of: dict[int, int], group_of: Callable[[TrainingCycle], str] | None,
                        n_phases: int, order_time: int, ridge: float, samples: int,
                        config: SpeedFitConfig) -> tuple[list[Entry], list[SpeedFitInfo]]:
    """The speed dimension of the table by regression, its complexity chosen by inner
    cross-validation on the training cycles (rule: docs/trajectory.md).

    ``entries``: the per-bin entries, bin by bin in order (n_phases each); ``bin_of``: cycle
    index -> bin index. Returns the new entries (the chosen model's values at the bins, plus
    the extrapolation entries) and the choice per portion and quantity.
    """
    grid = (np.arange(samples) + 0.5) / samples
    tpts = (np.arange(config.points_per_phase) + 0.5) / config.points_per_phase
    basis = np.column_stack([tpts**i for i in range(order_time + 1)])
    cands = speed_candidates(config.slope_shrinkage)
    n_bins = len(entries) // n_phases
    out = list(entries)
    extra: list[Entry] = []
    infos: list[SpeedFitInfo] = []
    portions = list(dict.fromkeys(entries[b * n_phases].portion for b in range(n_bins)))
    for portion in portions:
        bins = [b for b in range(n_bins) if entries[b * n_phases].portion == portion]
        idx = [i for i, b in bin_of.items() if b in bins]
        groups = {i: (group_of(cycles[i]) if group_of is not None else "") for i in idx}
        by_subject = len(set(groups.values())) >= config.min_subjects
        keyed: dict[tuple[int, str], list[int]] = {}
        for i in idx:
            keyed.setdefault((bin_of[i], groups[i] if by_subject else f"bin{bin_of[i]}"),
                             []).append(i)
        units = []
        for (b, g), members in keyed.items():
            cs = [cycles[i] for i in members]
            ca, cm = _unit_coeffs(cs, grid, n_phases, order_time, ridge)
            units.append(_Unit(b, g, float(np.mean([c.cadence_steps_per_min for c in cs])),
                               len(cs), sum(c.knee_moment_nm_per_kg is not None for c in cs),
                               ca, cm))
        fold_keys = list(dict.fromkeys(u.group for u in units))
        folds = [[i for i, u in enumerate(units) if u.group == g] for g in fold_keys]
        grouping = "subject" if by_subject else "speed bin"
        extrapolated: dict[str, FloatArray] = {}  # quantity -> (2, n_phases, k): low, high
        for quantity in ("angle", "moment"):
            y = np.array([u.angle if quantity == "angle" else u.moment for u in units])
            cnt = np.array([u.n_cycles if quantity == "angle" else u.n_moment for u in units],
                           dtype=float)
            w = np.where(np.isfinite(y[:, :, 0]), cnt[:, None], 0.0)
            y = np.nan_to_num(y)
            if len(folds) < config.min_inner_folds:
                infos.append(SpeedFitInfo(portion=portion, quantity=quantity, chosen="bins",
                                          inner_folds=len(folds), grouping="none", scores={}))
                continue
            scores = _inner_cv(cands, units, w, y, folds, basis,
                               config.extrapolation_steps_per_min)
            best = min(scores.values())
            chosen = next(c for c in cands if c.name in scores
                          and scores[c.name] <= best * (1 + 1e-9) + 1e-15)
            infos.append(SpeedFitInfo(portion=portion, quantity=quantity, chosen=chosen.name,
                                      inner_folds=len(folds), grouping=grouping,
                                      scores={k: round(v, 9) for k, v in scores.items()}))
            if chosen.kind == "bins":
                continue
            bx = np.array([entries[b * n_phases].speed_steps_per_min for b in bins])
            x = np.array([u.cadence for u in units])
            q = bx
            if chosen.extrapolate:
                q = np.concatenate((bx, [bx.min() - config.extrapolation_steps_per_min,
                                         bx.max() + config.extrapolation_steps_per_min]))
            vals = _param_model(chosen, x, w, y, q)
            for j, b in enumerate(bins):
                for ph in range(n_phases):
                    if not np.isfinite(vals[j, ph, 0]):
                        continue
                    e = out[b * n_phases + ph]
                    t = (TimeFit(angle=vals[j, ph].tolist(), moment=e.time.moment)
                         if quantity == "angle" else
                         TimeFit(angle=e.time.angle, moment=vals[j, ph].tolist()))
                    upd: dict[str, object] = {"time": t}
                    if (quantity == "moment" and e.fallback
                            and "no moment in this bin" in e.fallback):
                        upd["fallback"] = ("moment from the cadence model (no moment in this "
                                           "bin)")
                    out[b * n_phases + ph] = e.model_copy(update=upd)
            if chosen.extrapolate:
                extrapolated[quantity] = vals[-2:]
        if extrapolated:
            speeds = [entries[b * n_phases].speed_steps_per_min for b in bins]
            ends = (bins[int(np.argmin(speeds))], bins[int(np.argmax(speeds))])
            e_speed = (min(speeds) - config.extrapolation_steps_per_min,
                       max(speeds) + config.extrapolation_steps_per_min)
            for side in (0, 1):
                if e_speed[side] <= 0:
                    continue
                for ph in range(n_phases):
                    src = out[ends[side] * n_phases + ph]
                    ang, mom = src.time.angle, src.time.moment
                    va, vm = extrapolated.get("angle"), extrapolated.get("moment")
                    if va is not None and np.isfinite(va[side, ph, 0]):
                        ang = va[side, ph].tolist()
                    if vm is not None and np.isfinite(vm[side, ph, 0]):
                        mom = vm[side, ph].tolist()
                    extra.append(src.model_copy(update={
                        "speed_steps_per_min": float(e_speed[side]),
                        "time": TimeFit(angle=ang, moment=mom), "n_samples": 0, "n_cycles": 0,
                        "modelled": (f"extrapolated {config.extrapolation_steps_per_min:g} "
                                     "steps/min beyond the training cadences by the cadence "
                                     "model chosen by inner CV ("
                                     + ", ".join(f"{k}: {i.chosen}" for k, i in
                                                 ((i.quantity, i) for i in infos
                                                  if i.portion == portion)) + ")")}))
    return out + extra, infos
