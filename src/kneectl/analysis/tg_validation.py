"""Validation of the Trajectory Generator on data its table was not built from.

* leave-one-speed-out on the Bovi et al. level-walking curves (5 speed classes x 2 age groups):
  the table is built from the other nine curves and predicts the held-out one at its cadence;
  stairs (one curve per age group): leave-one-group-out;
* leave-one-trial-out on the BMClab cycles (table: Bovi + the cycles of the other BMClab trial;
  both legs of the held-out trial are left out) and the C3D trial gait-pig.c3d (table: Bovi + all
  BMClab cycles; Plug-in-Gait knee angle and moment as reference, gait events from the file);
* peak stance flexion (max over 0-40 % of the cycle) and peak swing flexion (max over 60-100 %)
  of each held-out level-walking prediction against that curve's mean +- 1 SD.

Errors: RMSE over the cycle of the knee angle (deg) and moment (N·m/kg), for the time-dependent
equations ("time") and the static characteristics on foot-model pressures ("static").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kneectl.analysis.c3d import read_c3d_trial
from kneectl.analysis.tg_data import BOVI_SOURCE, bmclab_cycles, bovi_cycles
from kneectl.trajectory.build import TrainingCycle, build_table
from kneectl.trajectory.table import SPEED_CLAMPED, CompiledTable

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


def _table(cycles: list[TrainingCycle]) -> CompiledTable:
    return CompiledTable(build_table(cycles, [BOVI_SOURCE], linear_variant=True))


def validate_tg(data_dir: Path) -> tuple[list[str], dict[str, float]]:
    bovi = bovi_cycles(data_dir)
    level = [c for c in bovi if c.portion == "CTW"]
    rows = ["| held out | portion | cadence (steps/min) | angle RMSE time (deg) | "
            "moment RMSE time (N·m/kg) | angle RMSE static | moment RMSE static | "
            "angle RMSE linear variant | "
            "peak stance flexion pred / band (deg) | peak swing flexion pred / band (deg) | "
            "flags |", "|" + "---|" * 11]
    stats: dict[str, list[float]] = {"angle": [], "moment": [], "angle_in": [], "moment_in": []}
    from kneectl.analysis.normative import load_bovi

    sd = {c.label: c for c in load_bovi(data_dir / "bovi2011-multitask-normative"
                                       / "bovi2011_mmc3.xls")}
    peaks_in_band = 0
    peaks_total = 0
    for held in level:
        train = [c for c in bovi if c.label != held.label]
        tab = _table(train)
        a, m, f = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle)
        sa, sm, _ = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle,
                                  held.pressures, "static")
        la, _, _ = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle,
                                 held.pressures, "linear")
        ra, rm = _rmse(a, held.knee_angle_deg), _rmse(m, held.knee_moment_nm_per_kg)
        stats["angle"].append(ra)
        stats["moment"].append(rm)
        if not f & SPEED_CLAMPED:
            stats["angle_in"].append(ra)
            stats["moment_in"].append(rm)
        ref = sd[held.label]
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
                    f"{_rmse(sm, held.knee_moment_nm_per_kg):.3f} | "
                    f"{_rmse(la, held.knee_angle_deg):.2f} | {cells[0]} | {cells[1]} | "
                    f"{'speed clamped' if f & SPEED_CLAMPED else ''} |")
    for held in [c for c in bovi if c.portion in ("CGU", "CGD")]:
        train = [c for c in bovi if not (c.portion == held.portion and c.label == held.label)]
        tab = _table(train)
        a, m, f = predict_cycle(tab, held.portion, held.cadence_steps_per_min, held.cycle)
        rows.append(f"| {held.label} (other age group's {held.portion}) | {held.portion} | "
                    f"{held.cadence_steps_per_min:.1f} | {_rmse(a, held.knee_angle_deg):.2f} | "
                    f"{_rmse(m, held.knee_moment_nm_per_kg):.3f} | | | | | | "
                    f"{'speed clamped' if f & SPEED_CLAMPED else ''} |")
    bmc = bmclab_cycles(data_dir)
    trial_rows = ["| held-out trial | reference | cadence | angle RMSE (deg) | angle bias (deg) "
                  "| angle RMSE without the bias | moment RMSE (N·m/kg) |",
                  "|---|---|---|---|---|---|---|"]
    trial_angle: list[float] = []
    trial_moment: list[float] = []
    for held in bmc:
        # leave the whole trial out (both legs of walk1, say), not only this cycle
        trial = held.label.rsplit(":", 1)[0]
        tab = _table(bovi + [c for c in bmc if c.label.rsplit(":", 1)[0] != trial])
        a, m, _ = predict_cycle(tab, "CTW", held.cadence_steps_per_min, held.cycle)
        ra, rm = _rmse(a, held.knee_angle_deg), _rmse(m, held.knee_moment_nm_per_kg)
        trial_angle.append(ra)
        trial_moment.append(rm)
        b = _bias(a, held.knee_angle_deg)
        trial_rows.append(f"| {held.label} | markers + inverse dynamics (Table 1 body) | "
                          f"{held.cadence_steps_per_min:.1f} | {ra:.2f} | {b:+.2f} | "
                          f"{_rmse(a - b, held.knee_angle_deg):.2f} | {rm:.3f} |")
    c3d = data_dir / "c3d-org-gait-samples" / "gait-pig.c3d"
    if c3d.exists():
        tab = _table(bovi + bmc)
        for side in ("right", "left"):
            tr = read_c3d_trial(c3d, side)
            st = tr.strikes[side]
            both = np.sort(np.concatenate((tr.strikes["left"], tr.strikes["right"])))
            cad = 60.0 / float(np.median(np.diff(both)))
            for t0, t1 in zip(st[:-1], st[1:], strict=True):
                sel = (tr.t >= t0) & (tr.t < t1)
                cyc = (tr.t[sel] - t0) / (t1 - t0)
                a, m, _ = predict_cycle(tab, "CTW", cad, cyc)
                assert tr.knee_angle_deg is not None and tr.knee_moment_nm_per_kg is not None
                meas = tr.knee_angle_deg[sel]
                ra = _rmse(a, meas)
                rm = _rmse(m, tr.knee_moment_nm_per_kg[sel])
                b = _bias(a, meas)
                trial_angle.append(ra)
                trial_moment.append(rm)
                trial_rows.append(f"| gait-pig.c3d {side} {t0:.2f}-{t1:.2f} s | Plug-in-Gait "
                                  f"angle and moment | {cad:.1f} | {ra:.2f} | {b:+.2f} | "
                                  f"{_rmse(a - b, meas):.2f} | {rm:.3f} |")
    summary = {
        "loso_angle_rmse_mean_deg": float(np.mean(stats["angle"])),
        "loso_moment_rmse_mean": float(np.mean(stats["moment"])),
        "loso_angle_rmse_inside_deg": float(np.mean(stats["angle_in"])),
        "loso_moment_rmse_inside": float(np.mean(stats["moment_in"])),
        "trial_angle_rmse_mean_deg": float(np.mean(trial_angle)),
        "trial_moment_rmse_mean": float(np.mean(trial_moment)),
        "peaks_in_band": peaks_in_band, "peaks_total": peaks_total,
    }
    return rows + [""] + trial_rows, summary


def tg_markdown(data_dir: Path) -> list[str]:
    rows, st = validate_tg(data_dir)
    return [
        "## Trajectory Generator (knee angle and moment)", "",
        "Tables built by regression (25 phases per cycle, cubic time equations, linear static "
        "characteristics on foot-model pressures, and FIG. 20-21's linear variant per binary "
        "pressure code) and evaluated on data they were not built from "
        "(see `kneectl.analysis.tg_validation`). Targets: angle RMSE <= "
        f"{ANGLE_TARGET_DEG:g} deg, moment RMSE <= {MOMENT_TARGET:g} N·m/kg.", "",
        f"- leave-one-speed-out, level walking, mean over the 10 held-out curves: angle "
        f"**{st['loso_angle_rmse_mean_deg']:.2f} deg**, moment "
        f"**{st['loso_moment_rmse_mean']:.3f} N·m/kg** (speeds inside the remaining bins: "
        f"{st['loso_angle_rmse_inside_deg']:.2f} deg, {st['loso_moment_rmse_inside']:.3f})",
        f"- held-out trials (BMClab cycles, C3D gait-pig cycles), mean: angle "
        f"**{st['trial_angle_rmse_mean_deg']:.2f} deg**, moment "
        f"**{st['trial_moment_rmse_mean']:.3f} N·m/kg** (targets missed); most of the angle "
        "error is a constant offset per subject (column 'bias': the held-out subjects flex the "
        "knee less in stance than the normative groups, and marker-based knee angles carry "
        "their own zero), the shape error left after removing it is 1.8-2.9 deg; the BMClab "
        "reference moments are inverse dynamics with the Table 1 body, not measurements",
        f"- peak stance / swing flexion inside the held-out mean +- 1 SD: "
        f"{st['peaks_in_band']} of {st['peaks_total']}", ""] + rows + [""]
