"""Validation of the Trajectory Generator on data its table was not built from.

* leave-one-speed-out on the Bovi et al. level-walking curves (5 speed classes x 2 age groups):
  the table is built from the other nine curves and predicts the held-out one at its cadence;
  stairs (one curve per age group): leave-one-group-out;
* leave-one-speed-out on the Schwartz et al. curves (5 speeds, children), and each normative set
  predicted by a table of the other (cross-laboratory);
* leave-one-trial-out on the gait-lab trials - BMClab walk1, walk2 and the single-limb class
  trial BiomecII2018_gait_n (knee angle from markers, moment by inverse dynamics) and the C3D
  trial gait-pig.c3d (Plug-in-Gait knee angle and moment, gait events from the file; moment
  only for the cycles whose stance is on a force plate): the table is built from the other
  trials (every cycle of the held-out trial, both legs, is left out), and once more with the
  Bovi curves added (the cross-laboratory case);
* kneectl's inverse dynamics against Plug-in-Gait's knee moment on gait-pig (the check behind
  the BMClab reference moments);
* peak stance flexion (max over 0-40 % of the cycle) and peak swing flexion (max over 60-100 %)
  of each held-out level-walking prediction against that curve's mean +- 1 SD.

Errors: RMSE over the cycle of the knee angle (deg) and moment (N·m/kg), for the time-dependent
equations ("time") and the static characteristics on foot-model pressures ("static").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kneectl.analysis.normative import SCHWARTZ_LEG_LENGTH_M, NormativeCycle
from kneectl.analysis.tg_data import (
    BOVI_FILE,
    BOVI_SOURCE,
    C3D_FILE,
    SCHWARTZ_FILE,
    bmclab_cycles,
    bovi_cycles,
    c3d_cycles,
    schwartz_cycles,
)
from kneectl.trajectory.build import TrainingCycle, align_knee_zero, build_table
from kneectl.trajectory.table import SPEED_CLAMPED, CompiledTable, flag_names

ANGLE_TARGET_DEG = 5.0
MOMENT_TARGET = 0.15


def predict_cycle(table: CompiledTable, portion: str, cadence: float, cycle: np.ndarray,
                  pressures: np.ndarray | None = None, mode: str = "time",
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    n = table.n_phases
    ang = np.empty(cycle.size)
    mom = np.empty(cycle.size)
    flags = 0
    for k, c in enumerate(np.clip(cycle, 0.0, 1.0 - 1e-9)):
        pos = c * n
        ph = int(pos)
        p = None if pressures is None else (float(pressures[k, 0]), float(pressures[k, 1]),
                                            float(pressures[k, 2]), float(pressures[k, 3]))
        a, m, f = table.evaluate(portion, ph, pos - ph, cadence, p, mode)
        ang[k], mom[k] = a, m
        flags |= f
    return ang, mom, flags


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMSE over the samples where both are finite (C3D outputs have gaps)."""
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean((a[ok] - b[ok]) ** 2))) if ok.any() else float("nan")


def _bias(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.mean(a[ok] - b[ok])) if ok.any() else float("nan")


def _moment(c: TrainingCycle) -> np.ndarray:
    """The moment of a cycle that must have one (the normative curves)."""
    if c.knee_moment_nm_per_kg is None:
        raise ValueError(f"{c.label}: no knee moment")
    return c.knee_moment_nm_per_kg


def _table(cycles: list[TrainingCycle]) -> CompiledTable:
    return CompiledTable(build_table(cycles, [BOVI_SOURCE], linear_variant=True))


def _trial_of(c: TrainingCycle) -> str:
    """The recording a cycle comes from: 'bmclab:walk1:R' -> 'bmclab:walk1', C3D -> the file."""
    return c.label.rsplit(":", 1)[0] if c.label.startswith("bmclab:") else c.label.split(":")[0]


def _held_out_trials(data_dir: Path, bovi: list[TrainingCycle],
                     ) -> tuple[list[str], dict[str, float], list[tuple[str, str, float, float]]]:
    """Leave-one-trial-out over the gait-lab trials (BMClab walk1, walk2, BiomecII2018_gait_n,
    gait-pig.c3d).

    Two tables per held-out trial, both without any cycle of it: (a) the other gait-lab trials
    only - gait-lab data predicting gait-lab data, like the shipped table; (b) the same
    plus the Bovi normative curves, which shows what a second laboratory's knee-angle zero and
    moment model do to the prediction.
    """
    pool = bmclab_cycles(data_dir)
    c3d = data_dir / C3D_FILE
    if c3d.exists():
        pool += c3d_cycles(c3d)
    rows = ["| held-out cycle | reference | cadence (steps/min) | angle RMSE (deg) | "
            "moment RMSE (N·m/kg) | flags | angle RMSE, + normative (deg) | angle bias, "
            "+ normative (deg) | moment RMSE, + normative | angle RMSE, + normative "
            "zero-aligned (deg) |", "|" + "---|" * 10]
    out: dict[str, list[float]] = {k: [] for k in ("a", "m", "a_n", "m_n", "a_z")}
    per = []
    for held in pool:
        others = [c for c in pool if _trial_of(c) != _trial_of(held)]
        res = []
        aligned, _ = align_knee_zero([others, bovi])
        for train in (others, bovi + others, aligned):
            tab = _table(train)
            a, m, f = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle)
            rm = (_rmse(m, held.knee_moment_nm_per_kg)
                  if held.knee_moment_nm_per_kg is not None else float("nan"))
            res.append((_rmse(a, held.knee_angle_deg), rm, _bias(a, held.knee_angle_deg), f))
        (ra, rm, _, f), (ra_n, rm_n, b_n, _), (ra_z, _, _, _) = res
        out["a"].append(ra)
        out["a_n"].append(ra_n)
        out["a_z"].append(ra_z)
        per.append(("leave-one-trial-out (gait-lab trials)", "CTW", ra, rm))
        if np.isfinite(rm):
            out["m"].append(rm)
            out["m_n"].append(rm_n)
        ref = ("markers + inverse dynamics" if held.label.startswith("bmclab:")
               else "Plug-in-Gait angle and moment")
        mcell = f"{rm:.3f}" if np.isfinite(rm) else "- (stance off the plates)"
        mcell_n = f"{rm_n:.3f}" if np.isfinite(rm_n) else "-"
        rows.append(f"| {held.label} | {ref} | {held.cadence_steps_per_min:.1f} | {ra:.2f} | "
                    f"{mcell} | {flag_names(f)} | {ra_n:.2f} | {b_n:+.2f} | {mcell_n} | "
                    f"{ra_z:.2f} |")
    return rows, {
        "trial_angle_rmse_mean_deg": float(np.mean(out["a"])),
        "trial_angle_rmse_worst_deg": float(np.max(out["a"])),
        "trial_moment_rmse_mean": float(np.mean(out["m"])),
        "trial_moment_rmse_worst": float(np.max(out["m"])),
        "trial_angle_rmse_normative_mean_deg": float(np.mean(out["a_n"])),
        "trial_moment_rmse_normative_mean": float(np.mean(out["m_n"])),
        "trial_angle_rmse_aligned_mean_deg": float(np.mean(out["a_z"])),
        "trial_cycles": float(len(out["a"])), "trial_cycles_moment": float(len(out["m"])),
    }, per


def inverse_dynamics_check(data_dir: Path) -> list[tuple[str, float, float, float]]:
    """kneectl's inverse dynamics (the model of :mod:`kneectl.plant.model` with the Table 1 body,
    ground reaction at the measured centre of pressure) against Plug-in-Gait's knee moment on
    the gait-pig cycles whose stance is on a force plate - the check behind using inverse
    dynamics as the BMClab reference moment.

    Returns (cycle, correlation, slope in kg, RMSE after the fit in N·m) per cycle: Plug-in-Gait
    reports N·m/kg and the file holds no body mass, so the slope of kneectl's N·m on it is the
    implied mass.
    """
    from kneectl.analysis.c3d import read_c3d_trial
    from kneectl.analysis.gait_input import load_c3d_cycle
    from kneectl.plant.model import AKPModel

    path = data_dir / C3D_FILE
    model = AKPModel()
    out = []
    for side in ("right", "left"):
        mo = load_c3d_cycle(path, side, h_s=0.005, lookahead_s=0.0)
        n = mo.n_cycle + 1
        u1, _ = model.inverse_dynamics(mo.phi_s, mo.phi_t, mo.dphi_s, mo.dphi_t, mo.ddphi_s,
                                       mo.ddphi_t, mo.inputs)
        tr = read_c3d_trial(path, side)
        assert tr.knee_moment_nm_per_kg is not None
        pig = np.interp(mo.t[:n], tr.t, tr.knee_moment_nm_per_kg)
        ok = np.isfinite(pig)
        slope, icpt = np.polyfit(pig[ok], u1[:n][ok], 1)
        resid = u1[:n][ok] - (slope * pig[ok] + icpt)
        out.append((mo.source, float(np.corrcoef(pig[ok], u1[:n][ok])[0, 1]), float(slope),
                    float(np.sqrt(np.mean(resid**2)))))
    return out


def _leave_one_speed_out(level: list[TrainingCycle], pool: list[TrainingCycle],
                         bands: dict[str, NormativeCycle], name: str,
                         ) -> tuple[list[str], dict[str, list[float]], tuple[int, int]]:
    """Each level-walking curve of ``level`` predicted by a table of the rest of ``pool``.

    Returns the table rows, the RMSE lists ("angle", "moment"; "angle_in", "moment_in" for the
    held-out speeds inside the remaining bins) and (peaks in band, peaks).
    """
    rows = []
    stats: dict[str, list[float]] = {"angle": [], "moment": [], "angle_in": [], "moment_in": []}
    peaks_in_band = 0
    peaks_total = 0
    for held in level:
        train = [c for c in pool if c.label != held.label]
        tab = _table(train)
        a, m, f = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle)
        sa, sm, _ = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle,
                                  held.pressures, "static")
        la, _, _ = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle,
                                 held.pressures, "linear")
        ra, rm = _rmse(a, held.knee_angle_deg), _rmse(m, _moment(held))
        stats["angle"].append(ra)
        stats["moment"].append(rm)
        if not f & SPEED_CLAMPED:
            stats["angle_in"].append(ra)
            stats["moment_in"].append(rm)
        ref = bands[held.label]
        cells = []
        for lo, hi in ((0.0, 0.4), (0.6, 1.0)):
            sel = (held.cycle >= lo) & (held.cycle <= hi)
            i = int(np.argmax(np.where(sel, ref.knee_angle_deg, -np.inf)))
            pk, band, half = a[sel].max(), ref.knee_angle_deg[i], ref.knee_angle_sd_deg[i]
            peaks_total += 1
            ok = abs(pk - band) <= half
            peaks_in_band += int(ok)
            cells.append(f"{pk:.1f} / {band:.1f} +- {half:.1f}{'' if ok else ' (out)'}")
        rows.append(f"| {held.label} | CTW | {held.cadence_steps_per_min:.1f} | {ra:.2f} | "
                    f"{rm:.3f} | {_rmse(sa, held.knee_angle_deg):.2f} | "
                    f"{_rmse(sm, _moment(held)):.3f} | "
                    f"{_rmse(la, held.knee_angle_deg):.2f} | {cells[0]} | {cells[1]} | "
                    f"{'speed clamped' if f & SPEED_CLAMPED else ''} |")
    return rows, stats, (peaks_in_band, peaks_total)


def validate_tg(data_dir: Path) -> tuple[list[str], dict[str, float]]:
    from kneectl.analysis.normative import load_bovi, load_schwartz

    bovi = bovi_cycles(data_dir)
    level = [c for c in bovi if c.portion == "CTW"]
    rows = ["| held out | portion | cadence (steps/min) | angle RMSE time (deg) | "
            "moment RMSE time (N·m/kg) | angle RMSE static | moment RMSE static | "
            "angle RMSE linear variant | "
            "peak stance flexion pred / band (deg) | peak swing flexion pred / band (deg) | "
            "flags |", "|" + "---|" * 11]
    sd = {c.label: c for c in load_bovi(data_dir / BOVI_FILE)}
    per: list[tuple[str, str, float, float]] = []  # (evaluation, portion, angle, moment)
    r, stats, (peaks_in_band, peaks_total) = _leave_one_speed_out(level, bovi, sd, "Bovi")
    rows += r
    per += [("leave-one-speed-out (Bovi)", "CTW", a, m)
            for a, m in zip(stats["angle"], stats["moment"], strict=True)]
    sz_stats: dict[str, list[float]] = {}
    sz_peaks = (0, 0)
    cross: list[tuple[float, float]] = []
    cross_rows: list[str] = []
    if (data_dir / SCHWARTZ_FILE).exists():
        sz = schwartz_cycles(data_dir)
        sz_sd = {c.label: c for c in load_schwartz(data_dir / SCHWARTZ_FILE)}
        r, sz_stats, sz_peaks = _leave_one_speed_out(sz, sz, sz_sd, "Schwartz")
        rows += r
        per += [("leave-one-speed-out (Schwartz)", "CTW", a, m)
                for a, m in zip(sz_stats["angle"], sz_stats["moment"], strict=True)]
        cross_rows = ["| held out | table from | cadence (steps/min) | angle RMSE (deg) | "
                      "angle bias (deg) | moment RMSE (N·m/kg) | flags |",
                      "|---|---|---|---|---|---|---|"]
        for held_set, train, name in ((sz, bovi, "Bovi (adults)"),
                                      (level, sz, "Schwartz (children)")):
            tab = _table(train)
            for held in held_set:
                a, m, f = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle)
                ra, rm = _rmse(a, held.knee_angle_deg), _rmse(m, _moment(held))
                cross.append((ra, rm))
                cross_rows.append(f"| {held.label} | {name} | {held.cadence_steps_per_min:.1f} "
                                  f"| {ra:.2f} | {_bias(a, held.knee_angle_deg):+.2f} | "
                                  f"{rm:.3f} | {flag_names(f)} |")
    for held in [c for c in bovi if c.portion in ("CGU", "CGD")]:
        train = [c for c in bovi if not (c.portion == held.portion and c.label == held.label)]
        tab = _table(train)
        a, m, f = predict_cycle(tab, held.portion, held.cadence_steps_per_min, held.cycle)
        ra, rm = _rmse(a, held.knee_angle_deg), _rmse(m, _moment(held))
        per.append(("leave-one-age-group-out (Bovi)", held.portion, ra, rm))
        rows.append(f"| {held.label} (other age group's {held.portion}) | {held.portion} | "
                    f"{held.cadence_steps_per_min:.1f} | {ra:.2f} | {rm:.3f} | | | | | | "
                    f"{'speed clamped' if f & SPEED_CLAMPED else ''} |")
    trial_rows, trial, trial_per = _held_out_trials(data_dir, bovi)
    per += trial_per
    portion_rows = ["| evaluation | portion | held-out curves | angle RMSE mean (deg) | "
                    "moment RMSE mean (N·m/kg) |", "|---|---|---|---|---|"]
    keys = list(dict.fromkeys((ev, por) for ev, por, _, _ in per))
    for ev, por in keys + [("all", "all")]:
        got = [(a, m) for e, p, a, m in per if (e, p) == (ev, por) or ev == "all"]
        ms = [m for _, m in got if np.isfinite(m)]
        portion_rows.append(f"| {ev} | {por} | {len(got)} | "
                            f"{np.mean([a for a, _ in got]):.2f} | {np.mean(ms):.3f} |")
    summary = {
        "loso_angle_rmse_mean_deg": float(np.mean(stats["angle"])),
        "loso_moment_rmse_mean": float(np.mean(stats["moment"])),
        "loso_angle_rmse_inside_deg": float(np.mean(stats["angle_in"])),
        "loso_moment_rmse_inside": float(np.mean(stats["moment_in"])),
        **trial,
        "peaks_in_band": peaks_in_band, "peaks_total": peaks_total,
    }
    if sz_stats:
        summary |= {
            "schwartz_loso_angle_rmse_mean_deg": float(np.mean(sz_stats["angle"])),
            "schwartz_loso_moment_rmse_mean": float(np.mean(sz_stats["moment"])),
            "schwartz_loso_angle_rmse_inside_deg": float(np.mean(sz_stats["angle_in"])),
            "schwartz_loso_moment_rmse_inside": float(np.mean(sz_stats["moment_in"])),
            "schwartz_peaks_in_band": sz_peaks[0], "schwartz_peaks_total": sz_peaks[1],
            "cross_angle_rmse_mean_deg": float(np.mean([a for a, _ in cross])),
            "cross_moment_rmse_mean": float(np.mean([m for _, m in cross]))}
    return (portion_rows + [""] + rows + [""] + trial_rows
            + ([""] + cross_rows if cross_rows else []), summary)


def tg_markdown(data_dir: Path) -> list[str]:
    rows, st = validate_tg(data_dir)
    idc = inverse_dynamics_check(data_dir)
    return [
        "## Trajectory Generator (knee angle and moment)", "",
        "Tables built by regression (25 phases per cycle, cubic time equations, linear static "
        "characteristics on foot-model pressures, and FIG. 20-21's linear variant per binary "
        "pressure code) and evaluated on data they were not built from "
        "(see `kneectl.analysis.tg_validation`). Targets: angle RMSE <= "
        f"{ANGLE_TARGET_DEG:g} deg, moment RMSE <= {MOMENT_TARGET:g} N·m/kg.", "",
        f"- leave-one-speed-out on Bovi et al. 2011, level walking, mean over the 10 held-out "
        "curves: angle "
        f"**{st['loso_angle_rmse_mean_deg']:.2f} deg**, moment "
        f"**{st['loso_moment_rmse_mean']:.3f} N·m/kg** (speeds inside the remaining bins: "
        f"{st['loso_angle_rmse_inside_deg']:.2f} deg, {st['loso_moment_rmse_inside']:.3f})",
        *([f"- leave-one-speed-out on Schwartz et al. 2008 (children, 5 speeds; cadence from "
           "the dimensionless cadence with an assumed leg length of "
           f"{SCHWARTZ_LEG_LENGTH_M} m, which this comparison does not depend on): angle "
           f"**{st['schwartz_loso_angle_rmse_mean_deg']:.2f} deg**, moment "
           f"**{st['schwartz_loso_moment_rmse_mean']:.3f} N·m/kg** (inside the remaining "
           f"bins: {st['schwartz_loso_angle_rmse_inside_deg']:.2f} deg, "
           f"{st['schwartz_loso_moment_rmse_inside']:.3f}); peaks in band "
           f"{st['schwartz_peaks_in_band']} of {st['schwartz_peaks_total']}",
           "- across the two normative sets (a table from one predicting the other; this one "
           f"does depend on the assumed leg length): angle "
           f"{st['cross_angle_rmse_mean_deg']:.2f} deg, moment "
           f"{st['cross_moment_rmse_mean']:.3f} N·m/kg, mostly a 3-6 deg offset of the knee's "
           "zero between the two laboratories (last table)"]
          if "schwartz_loso_angle_rmse_mean_deg" in st else []),
        f"- leave-one-trial-out on the gait-lab trials (BMClab walk1, walk2, BiomecII2018_gait_n, "
        "gait-pig.c3d; "
        "table from the other trials: gait-lab data only, like the shipped table), mean over "
        f"{st['trial_cycles']:.0f} held-out cycles: angle "
        f"**{st['trial_angle_rmse_mean_deg']:.2f} deg** (worst "
        f"{st['trial_angle_rmse_worst_deg']:.2f}), moment "
        f"**{st['trial_moment_rmse_mean']:.3f} N·m/kg** over the "
        f"{st['trial_cycles_moment']:.0f} cycles with a measured stance moment (worst "
        f"{st['trial_moment_rmse_worst']:.3f})"
        + ("" if st["trial_moment_rmse_mean"] <= MOMENT_TARGET else
           " - the moment target is missed") + "; with one subject per speed bin, the "
        "table's speed axis here mostly separates subjects, and several held-out cycles need "
        "the speed clamp",
        "- the same with the Bovi normative curves added to each table: angle "
        f"{st['trial_angle_rmse_normative_mean_deg']:.2f} deg, moment "
        f"{st['trial_moment_rmse_normative_mean']:.3f} N·m/kg. The angle error is a constant "
        "offset (column 'bias'): each laboratory's marker protocol puts the knee's zero "
        "elsewhere (Bovi's curves stay above 7 deg all through stance, BMClab's come down to "
        "about 0 and gait-pig's Plug-in-Gait angle to -4..-6). The moment error is Bovi's "
        "moment, which stays near zero in terminal stance where the gait-lab trials (both "
        "BMClab inverse dynamics and Plug-in-Gait) reach -0.3 to -0.6 N·m/kg. With Bovi's "
        "knee zero aligned to the training trials' (`table build --align-knee-zero`: each "
        "source's late-stance extension matched to the first's) the angle error is "
        f"{st['trial_angle_rmse_aligned_mean_deg']:.2f} deg (last column)",
        "- the BMClab reference moment is kneectl's inverse dynamics (Table 1 body, ground "
        "reaction at the measured centre of pressure); on gait-pig it follows Plug-in-Gait's "
        "moment with correlation " + ", ".join(f"{r:.3f}" for _, r, _, _ in idc) + " (implied "
        "body mass " + ", ".join(f"{k:.0f}" for _, _, k, _ in idc) + " kg, residual "
        + ", ".join(f"{e:.1f}" for _, _, _, e in idc) + " N·m)",
        f"- peak stance / swing flexion of the Bovi leave-one-speed-out inside the held-out "
        "mean +- 1 SD: "
        f"{st['peaks_in_band']} of {st['peaks_total']}", ""] + rows + [""]
