"""The report of the Popović et al. (1991) torque-limit study: ``docs/popovic1991.md``,
its Markdown tables, the study's CSV and the Fig. 3-5 analogues (PNG).

Every number in the report is computed by :mod:`kneectl.evaluation.popovic` (the simulations
and the study's derived figures) or read from ``data/popovic1991.toml``; this module only
renders them.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from kneectl._io import atomic_write_bytes
from kneectl.datasets.body_segments import deleva_body, deleva_scale, table1_equivalent_mass
from kneectl.datasets.gait_input import (
    CONTACT_N,
    FILTER_ORDER,
    FORCE_CUTOFF_HZ,
    MARKER_CUTOFF_HZ,
    DesiredMotion,
    load_bmclab_cycle,
)
from kneectl.evaluation.popovic import (
    COLUMNS,
    DRIFT_CHECK,
    HEADLINE,
    IMPEDANCE_DEFAULTS,
    REFERENCE,
    REGULATOR_H_S,
    RINGING_FACTOR,
    RISE_FACTOR,
    SHAPE_LIMITS,
    UNLIMITED_NM,
    SimResult,
    VariantSummary,
    body_mass_from_impulse,
    cached_run,
    factor_variants,
    impedance_from_trajectory,
    inverse_dynamics_energies,
    mass_scale_sweep,
    paper_binding_limit,
    required_torques,
    rise_limit,
    summarize,
    table2_comparison,
)
from kneectl.plant.model import (
    AKPModel,
    GaitInput,
    State,
    load_popovic_data,
    table1_body,
)
from kneectl.regulation.optimal_tracking import (
    double_integrator_poles,
    stable_inertia_ratio,
)


def table_csv(results: list[SimResult]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in results:
        w.writerow(r.row())
    return buf.getvalue()


def _save_cycle_figure(plt: Any, fig: Any, axes: Any, path: Path) -> Path:
    axes[-1].set_xlabel("gait cycle (%)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_figures(results: list[SimResult], out: Path, show_limits: tuple[float, ...] = (
        80, 60, 50, 40)) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for method in sorted({r.method for r in results}):
        sel = [r for lim in show_limits for r in results
               if r.method == method and r.limit_nm == lim]
        if not sel:
            continue
        m = sel[0].motion
        pct = 100 * (sel[0].t - m.t[0]) / m.period_s
        fig, axes = plt.subplots(len(sel), 1, figsize=(8, 2.2 * len(sel)), sharex=True)
        axes = np.atleast_1d(axes)
        for ax, r in zip(axes, sel, strict=True):
            ax.plot(pct[:-1], r.u[:, 0], "k-", label="knee M_K")
            ax.plot(pct[:-1], r.u[:, 1], "k--", label="hip M_H")
            ax.axhline(r.limit_nm, color="r", lw=0.5)
            ax.axhline(-r.limit_nm, color="r", lw=0.5)
            ax.set_ylabel(f"{r.limit_nm:g} N·m limit\ntorque (N·m)", fontsize=8)
        axes[0].legend(fontsize=7)
        axes[0].set_title(f"Fig. 3 analogue ({method}): driving torques, {m.source}", fontsize=9)
        written.append(_save_cycle_figure(plt, fig, axes, out / f"fig3_torques_{method}.png"))
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for j, (col, name) in enumerate(((0, "phi_S shank"), (2, "phi_T thigh"))):
            ax = axes[j]
            ax.plot(pct, np.degrees(m.cycle(m.phi_s if col == 0 else m.phi_t)), "k-", lw=2,
                    label="desired")
            for r in sel:
                ax.plot(pct, np.degrees(r.x[:, col]), lw=1, label=f"{r.limit_nm:g} N·m")
            ax.set_ylabel(f"{name} (deg)")
        axes[0].legend(fontsize=7, ncol=5)
        axes[0].set_title(f"Fig. 4 analogue ({method}): segment angles from the vertical",
                          fontsize=9)
        written.append(_save_cycle_figure(plt, fig, axes, out / f"fig4_angles_{method}.png"))
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for r in sel:
            axes[0].plot(pct[:-1], r.hip_force[:, 1], lw=1, label=f"{r.limit_nm:g} N·m")
            axes[1].plot(pct[:-1], r.hip_force[:, 0], lw=1)
        axes[0].plot(pct, -m.cycle(m.inputs[:, 3]), "k:", lw=1, label="-Y_G (ground)")
        axes[0].set_ylabel("Y_H (N)")
        axes[1].set_ylabel("X_H (N)")
        axes[0].legend(fontsize=7, ncol=5)
        axes[0].set_title(f"Fig. 5 analogue ({method}): socket force on the leg at the hip",
                          fontsize=9)
        written.append(_save_cycle_figure(plt, fig, axes, out / f"fig5_hip_forces_{method}.png"))
    return written


def _f(v: float, nd: int = 1) -> str:
    return f"{v:.{nd}f}" if math.isfinite(v) else "n/a"


def _lim(v: float) -> str:
    return "none" if v >= UNLIMITED_NM else f"{v:g}"


def table2_markdown(rows: list[dict[str, float | bool]]) -> str:
    out = ["| limit (N·m) | paper E_hip (J) | kneectl E_hip (J) | ratio | paper E_knee (J) | "
           "kneectl E_knee (J) | ratio | RMS shank / thigh (deg) | saturated samples | "
           "torque chatter (N·m/sample) |", "|" + "---|" * 10]
    for r in rows:
        lost = " (leg lost)" if r["lost"] else ""
        out.append(f"| {r['limit_nm']:g} | {r['paper_hip_j']:g} | {_f(r['kneectl_hip_j'])} | "
                   f"{_f(r['ratio_hip'], 2)} | {r['paper_knee_j']:g} | "
                   f"{_f(r['kneectl_knee_j'])} | {_f(r['ratio_knee'], 2)} | "
                   f"{_f(r['rms_shank_deg'], 2)} / {_f(r['rms_thigh_deg'], 2)}{lost} | "
                   f"{100 * r['saturated']:.1f} % | {_f(r['chatter_nm'])} |")
    return "\n".join(out)


def controllers_markdown(runs: dict[str, list[SimResult]]) -> str:
    """Per limit, each controller's energies, error, saturation and chatter on one plant."""
    names = list(runs)
    head = "| limit (N·m) | " + " | ".join(
        f"{n}: E_hip / E_knee (J) | RMS shank / thigh (deg) | sat. | chatter" for n in names)
    out = [head + " |", "|" + "---|" * (1 + 4 * len(names))]
    by = {n: {r.limit_nm: r for r in rs} for n, rs in runs.items()}
    for lim in sorted({r.limit_nm for rs in runs.values() for r in rs}):
        cells = []
        for n in names:
            r = by[n].get(lim)
            if r is None:
                cells.append("- | - | - | -")
                continue
            cells.append(f"{_f(r.energy_hip_j)} / {_f(r.energy_knee_j)} | "
                         f"{_f(r.rms_shank_deg, 2)} / {_f(r.rms_thigh_deg, 2)} | "
                         f"{100 * r.saturation_fraction:.0f} % | {_f(r.torque_chatter_nm)}")
        out.append(f"| {_lim(lim)} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def factors_markdown(rows: list[VariantSummary]) -> str:
    t = load_popovic_data().table2
    p = dict(zip(t.limit_nm, zip(t.energy_hip_j, t.energy_knee_j, strict=True), strict=True))
    top = max(p)
    lo, hi = paper_binding_limit()
    rise = rise_limit(t.limit_nm, t.energy_knee_j)
    ratio_cols = [lim for lim in (45.0, 40.0, 35.0) if lim in p]
    out = ["| variant | changes | required peak \\|M_K\\| / \\|M_H\\| (N·m) | no limit: "
           f"E_hip / E_knee (J) | {top:g} N·m: E_hip / E_knee (J) | ratio to the paper | "
           f"saturated at {top:g} | chatter at {top:g} | first saturates at | knee rises "
           f"(x{RISE_FACTOR:g}) at | "
           + " | ".join(f"E_knee({lim:g}) / E_knee({top:g})" for lim in ratio_cols) + " |",
           "|" + "---|" * (10 + len(ratio_cols))]
    out.append(f"| **paper, Table 2** | - | between {lo:g} and {hi:g} (inferred) | - | "
               f"{p[top][0]:g} / {p[top][1]:g} | 1 / 1 | none (Fig. 3) | - | "
               f"{lo:g} (energies change) | "
               f"{_lim(rise) if rise else 'never'} | "
               + " | ".join(_f(p[lim][1] / p[top][1], 2) for lim in ratio_cols) + " |")
    for s in rows:
        r80 = s.results[float(top)]
        ru = s.results[UNLIMITED_NM]
        free = ("leg lost" if ru.lost else
                f"{_f(ru.energy_hip_j)} / {_f(ru.energy_knee_j)}")
        lost80 = " (leg lost)" if r80.lost else ""
        out.append(
            f"| {s.variant.label} | {s.change} | {_f(s.peak_knee_nm)} / {_f(s.peak_hip_nm)} | "
            f"{free} | {_f(r80.energy_hip_j)} / {_f(r80.energy_knee_j)}{lost80} | "
            f"{_f(r80.energy_hip_j / p[top][0], 2)} / {_f(r80.energy_knee_j / p[top][1], 2)} | "
            f"{100 * r80.saturation_fraction:.1f} % | {_f(r80.torque_chatter_nm)} | "
            f"{_lim(s.binding_limit) if s.binding_limit else 'never'} | "
            f"{_lim(s.rise) if s.rise else 'never'} | "
            + " | ".join(_f(s.energy(lim, 1) / s.energy(top, 1), 2) for lim in ratio_cols)
            + " |")
    return "\n".join(out)


ENERGY_NAMES = {"eq17": "Eq. 17 on the samples (the paper's definition)",
                "eq17_substeps": "Eq. 17 over the plant's sub-steps (integral of |power|)",
                "positive_work": "positive work only (actuator delivering)",
                "net_work": "net work"}


def energies_markdown(cases: list[tuple[str, dict[str, tuple[float, float]]]]) -> str:
    out = ["| definition | " + " | ".join(f"{name}: E_hip / E_knee (J)" for name, _ in cases)
           + " |", "|" + "---|" * (1 + len(cases))]
    for key, label in ENERGY_NAMES.items():
        out.append(f"| {label} | " + " | ".join(
            f"{_f(v[key][0])} / {_f(v[key][1])}" for _, v in cases) + " |")
    return "\n".join(out)


def _stance_tracking(r: SimResult) -> tuple[float, float]:
    """Fig. 5: correlation of the socket's vertical force with the ground's in stance, and the
    socket force's mean change per sample (N), its smoothness."""
    st = r.motion.cycle(r.motion.inputs[:, 4])[:-1] > 0.5
    fy = r.hip_force[:, 1]
    yg = r.motion.cycle(r.motion.inputs[:, 3])[:-1]
    corr = float(np.corrcoef(fy[st], -yg[st])[0, 1])
    return corr, float(np.abs(np.diff(fy)).mean())


FIG4_TOLERANCE_DEG = 0.005
"""Fig. 4 check: an error counts as not smaller when within this of the previous limit's."""


def figures_markdown(motion: DesiredMotion, runs: dict[str, dict[float, SimResult]]) -> str:
    """The claims of Figs. 2-5 (captions; the curves are not in the OCR) beside kneectl's."""
    pf = load_popovic_data().paper
    out = ["| figure: what the paper states | paper | " + " | ".join(runs) + " |",
           "|" + "---|" * (2 + len(runs))]

    def row(claim: str, paper: str, cells: list[str]) -> None:
        out.append(f"| {claim} | {paper} | " + " | ".join(cells) + " |")

    n = len(runs)
    row("Fig. 2: gait cycle T (s)", f"{pf.cycle_s:g}", [f"{motion.period_s:.3f}"] * n)
    row("Fig. 2: step length = one stride (m)", f"{pf.stride_m:g}",
        [f"{motion.hip_travel_m:.2f}"] * n)
    row("Fig. 2: speed (m/s)", f"{pf.stride_m / pf.cycle_s:.2f}",
        [f"{motion.hip_travel_m / motion.period_s:.2f}"] * n)
    top = pf.unsaturated_limit_nm
    row(f"Fig. 3: the {top:g} N·m limit does not saturate (saturated samples)", "none",
        [f"{100 * rs[top].saturation_fraction:.1f} %" for rs in runs.values()])
    for lim in pf.fig3_limits_nm[1:]:
        row(f"Fig. 3: saturation at {lim:g} N·m (saturated samples)", "some (drawn)",
            [f"{100 * rs[lim].saturation_fraction:.1f} %" for rs in runs.values()])
    for lim in pf.fig3_limits_nm:
        row(f"Fig. 4: tracking at {lim:g} N·m, RMS shank / thigh (deg)",
            "ideal" if lim == top else "worse as the limit falls",
            [f"{_f(rs[lim].rms_shank_deg, 2)} / {_f(rs[lim].rms_thigh_deg, 2)}"
             for rs in runs.values()])
    mono = []
    for rs in runs.values():
        err = [rs[lim].rms_shank_deg + rs[lim].rms_thigh_deg for lim in pf.fig3_limits_nm]
        mono.append("yes" if all(b >= a - FIG4_TOLERANCE_DEG for a, b in zip(err, err[1:],
                                                                             strict=False))
                    else "no")
    row("Fig. 4: error grows at each smaller limit drawn", "yes", mono)
    row(f"Fig. 5: socket vs ground vertical force in stance, correlation at {top:g} N·m",
        "follows", [f"{_stance_tracking(rs[top])[0]:.3f}" for rs in runs.values()])
    row(f"Fig. 5: socket force change per sample at {top:g} N·m (N), smoothness",
        "smooth, minimal jerk", [f"{_stance_tracking(rs[top])[1]:.1f}" for rs in runs.values()])
    return "\n".join(out)


def sweep_markdown(sweep: dict[tuple[str, float], SimResult]) -> str:
    methods = list(dict.fromkeys(m for m, _ in sweep))
    scales = sorted({k for _, k in sweep})
    out = ["| plant / model mass | " + " | ".join(
        f"{m}: predicted | chatter (N·m/sample) | RMS shank (deg)" for m in methods) + " |",
        "|" + "---|" * (1 + 3 * len(methods))]
    for k in scales:
        cells = []
        for m in methods:
            r = sweep[(m, k)]
            pred = "euler" if m == "paper" else "hold"
            mod = float(np.abs(double_integrator_poles(pred, k)).max())
            verdict = "stable" if mod < 1 - 1e-9 else "marginal" if mod < 1 + 1e-9 else "unstable"
            cells.append(f"{verdict} | "
                         f"{'lost' if r.lost else _f(r.torque_chatter_nm)} | "
                         f"{'lost' if r.lost else _f(r.rms_shank_deg, 3)}")
        out.append(f"| {k:g} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _energy_drift(duration_s: float = DRIFT_CHECK[0], dt_s: float = DRIFT_CHECK[1]) -> float:
    """Relative energy drift of the unforced frictionless model (RK4)."""
    body = table1_body().model_copy(update={
        "k1_knee_stiffness_nm_per_rad": 0.0, "k2_knee_damping_nms_per_rad": 0.0,
        "k3_hip_damping_nms_per_rad": 0.0, "k4_hip_stiffness_nm_per_rad": 0.0})
    m = AKPModel(body)
    free = GaitInput(0.0, 0.0, 0.0, 0.0, 0.0)
    x: State = (0.6, 0.0, -0.4, 1.0)
    e0 = m.mechanical_energy(x)
    for _ in range(int(round(duration_s / dt_s))):
        x = m.step_rk4(x, (0.0, 0.0), free, dt_s)
    return abs(m.mechanical_energy(x) - e0) / abs(e0)


def _regulator_rows(data_dir: Path, trial: str = "walk2") -> list[str]:
    """Closed-loop knee tracking of the patent's regulators and impedance control."""
    from kneectl.evaluation.knee_tracking import track_knee
    from kneectl.regulation.pid import (
        AdaptivePIDRegulator,
        MeasuredMomentPID,
        PIDRegulator,
        adaptive_table,
        load_regulator_config,
        pid_coefficients,
    )

    d = data_dir / "bmclab-bmc-gait"
    m = load_bmclab_cycle(d / f"{trial}.trc", d / f"{trial}.forces", h_s=REGULATOR_H_S,
                          lookahead_s=0.05)
    cfg = load_regulator_config()
    lim = cfg.output_limit_nm
    model = AKPModel()
    co = pid_coefficients(cfg.pid, m.h_s)
    pid = PIDRegulator(co, -lim, lim)
    pid_ff = PIDRegulator(co, -lim, lim)
    ada = AdaptivePIDRegulator(adaptive_table(cfg), co, -lim, lim)
    mm = MeasuredMomentPID(co, cfg.device_gain, -lim, lim)
    k_imp, d_imp, n_imp = IMPEDANCE_DEFAULTS
    imp, phase = impedance_from_trajectory(m, n_imp, lim, k_imp, d_imp)
    laws = [
        ("PID (Eq. 23)", lambda k, td, th, dth, ff, mo: pid.step(td, th)),
        ("PID + TG moment feed-forward", lambda k, td, th, dth, ff, mo: pid_ff.step(td, th, ff)),
        ("adaptive PID (Eq. 24), chi = CTW", lambda k, td, th, dth, ff, mo: ada.step(td, th,
                                                                                    "CTW")),
        ("PID with measured moment (Eq. 25-27)", lambda k, td, th, dth, ff, mo: mm.step(td, th,
                                                                                        mo)),
        (f"impedance, {n_imp} phases + feed-forward", lambda k, td, th, dth, ff, mo: imp.step(
            th, dth, int(phase[k]), ff)),
    ]
    rows = ["| regulator | knee RMS error (deg) | max error (deg) | peak torque (N·m) |",
            "|---|---|---|---|"]
    for name, law in laws:
        r = track_knee(model, m, law)
        rows.append(f"| {name} | {r.rms_error_deg:.2f} | {r.max_error_deg:.2f} | "
                    f"{np.abs(r.knee_torque_flex_nm).max():.1f} |")
    return rows


def _stability_text(data_dir: Path) -> str:
    eu = np.abs(double_integrator_poles("euler", 1.0))
    ho = np.abs(double_integrator_poles("hold", 1.0))
    s = deleva_scale(data_dir)
    return (
        "For a double integrator driven through a zero-order hold, Appendix A's law as printed "
        "(Euler recursion A4: u_n moves x_{n+2} by h^2 G) has closed-loop poles of modulus "
        f"{eu.max():.3f} and {eu.min():.3f}: one sits on the unit circle at the Nyquist "
        "frequency, so any intersample mismatch excites a ringing that never decays, and the "
        "loop is stable only when the plant's inertia exceeds the model's by a factor above "
        f"{stable_inertia_ratio('euler'):.3f} (`double_integrator_poles`, "
        "`stable_inertia_ratio`). With the hold prediction (the same closed form with y = x + "
        "2hv + 2h^2 P, Q = 2h^2 G, the exact two-sample effect of a held torque) the poles have "
        f"modulus {ho.max():.3f} and the loop stays stable down to an inertia ratio of "
        f"{stable_inertia_ratio('hold'):.3f}. The de Leva body's shank-and-foot mass is "
        f"{s.shank_foot_mass:.3f} of Table 1's, its thigh mass {s.thigh_mass:.3f}: "
        + ("the shank is lighter than the tracker believes, so the printed law's ringing grows "
           "on the headline plant until the torque limits bound it."
           if s.shank_foot_mass < 1.0 else
           "the shank is not lighter than the tracker believes."))


def popovic_report(data_dir: Path) -> str:
    """The text of ``docs/popovic1991.md`` (every number computed here or read from
    ``data/popovic1991.toml``)."""
    pd = load_popovic_data()
    pf = pd.paper
    t2 = pd.table2
    top = float(max(t2.limit_nm))
    rows = [summarize(data_dir, v, c) for v, c in factor_variants()]
    by_label = {s.variant.label: s for s in rows}
    head = by_label[HEADLINE.label]
    ref = by_label[REFERENCE.label]
    hor = by_label["horizon, continuous plant, de Leva body"]
    same_body = by_label["paper, continuous plant, Table 1 body"]
    discrete = by_label["paper, discrete plant, Table 1 body"]
    end_ref = by_label["paper-hold, ground reaction at the shank end"]
    motion = cached_run(str(data_dir), HEADLINE)[1]
    first = next(iter(head.results.values()))
    tb = table1_body()
    pb = deleva_body(data_dir)
    s = deleva_scale(data_dir)
    pk_nom, ph_nom = required_torques(motion, tb)
    st = motion.cycle(motion.inputs[:, 4]) > 0.5
    cop_n = motion.cycle(motion.inputs[:, 6])[st]
    yg_max = float(motion.cycle(motion.inputs[:, 3]).max())
    lo, hi = paper_binding_limit()
    p_rise = rise_limit(t2.limit_nm, t2.energy_knee_j)
    p80 = dict(zip(t2.limit_nm, zip(t2.energy_hip_j, t2.energy_knee_j, strict=True),
                   strict=True))[top]
    sampling = [by_label[f"paper-hold, h = {ms} ms"] for ms in (1, 10, 20)]
    smooth = [v for v in rows if not v.rings(top) and not v.results[top].lost]
    k_ratios = [v.results[top].energy_knee_j / p80[1] for v in smooth]
    h_ratios = [v.results[top].energy_hip_j / p80[0] for v in smooth]
    ringing = [v.variant.label for v in rows if v.rings(top)]
    spread = [v.results[top].energy_knee_j for v in [*sampling, ref]]
    end_free = end_ref.results[UNLIMITED_NM]
    ref_free = ref.results[UNLIMITED_NM]
    closer = (abs(math.log(end_free.energy_knee_j / p80[1]))
              < abs(math.log(ref_free.energy_knee_j / p80[1])))
    fine_ratio = (ref.results[top].energy_variants()["eq17_substeps"][1]
                  / ref.results[top].energy_knee_j)
    p_rows = sorted(zip(t2.limit_nm, t2.energy_hip_j, t2.energy_knee_j, strict=True),
                    reverse=True)
    # the paper's hip energy falls from the largest limit down to its minimum
    p_fall_to = float(min(p_rows, key=lambda r: r[1])[0])
    p_hip_fall = min(r[1] for r in p_rows)
    band = [r[2] for r in p_rows if r[0] >= p_fall_to]
    p_knee_band = max(abs(e / p80[1] - 1) for e in band)
    seq = [head.energy(float(r[0]), 0) for r in p_rows if r[0] >= p_fall_to]
    head_hip_falls = all(b < a for a, b in zip(seq, seq[1:], strict=False))
    exc_k = float(np.abs(np.diff(motion.cycle(motion.phi_t - motion.phi_s))).sum())
    exc_h = float(np.abs(np.diff(motion.cycle(motion.phi_t))).sum())
    la, lb = SHAPE_LIMITS
    eq_mass = table1_equivalent_mass(data_dir)
    subject_kg = body_mass_from_impulse(motion)
    fits = ("the subject lies between them, so Table 1 is a fair body for this subject"
            if min(eq_mass) <= subject_kg <= max(eq_mass) else
            "the subject lies outside them, so Table 1's body is itself a model error here")

    def t2_ratio(lim: float) -> float:
        return dict(zip(t2.limit_nm, t2.energy_knee_j, strict=True))[lim] / p80[1]

    head_free = "loses the leg" if head.results[UNLIMITED_NM].lost else "keeps the leg"
    a1_ratio = AKPModel(pb).a1 / AKPModel(tb).a1
    b1_ratio = AKPModel(pb).b1 / AKPModel(tb).b1
    id_nom = inverse_dynamics_energies(motion, pb)
    id_end = inverse_dynamics_energies(cached_run(str(data_dir), end_ref.variant)[1], pb)
    energy_cases = [
        (f"headline at {top:g} N·m", head.results[top].energy_variants()),
        (f"reference at {top:g} N·m", ref.results[top].energy_variants()),
        ("inverse dynamics (no controller)", id_nom),
        ("inverse dynamics, shank-end ground reaction", id_end)]
    figs = {"paper (headline)": head.results, "paper-hold": ref.results,
            "horizon": hor.results}
    reg = _regulator_rows(data_dir)
    from kneectl.regulation.pid import load_regulator_config

    reg_lim = load_regulator_config().output_limit_nm
    imp_k, imp_d, imp_n = IMPEDANCE_DEFAULTS

    def _gap(a: float | None, b: float | None) -> str:
        return f"{a - b:g} N·m" if a is not None and b is not None else "(undefined)"

    def rise_txt(v: float | None) -> str:
        return f"{v:g} N·m" if v is not None else "no limit of the study"

    def bind_txt(v: VariantSummary) -> str:
        b = v.binding_limit
        return f"{b:g} N·m" if b is not None else "no limit of the study"

    head_sat80 = head.results[top].saturation_fraction
    text = f"""# Popović, Oğuztöreli & Stein (1991) in kneectl

Regenerate with `make popovic` (runs `kneectl study torque-limits --doc docs/popovic1991.md`).
Every number on this page is computed by `kneectl.evaluation.popovic` or read from
`data/popovic1991.toml` (the paper's values); `tests/test_popovic_report.py` recomputes the page
and fails when it differs from this file.

## Summary
- **kneectl's earlier flat-then-jump knee energy** ({_f(discrete.energy(top, 1))} J at {top:g}
  N·m, {_f(discrete.energy(la, 1))} J at {la:g}, {_f(discrete.energy(lb, 1))} J at {lb:g}: the row
  "paper, discrete plant, Table 1 body" below) came from a plant that was the tracker's own
  discrete model, on a gait whose knee needs at most {_f(pk_nom)} N·m: down to that limit only
  the hip ({_f(ph_nom)} N·m peak) is clipped, and below it the two-samples-ahead law, which
  cannot plan ahead, loses the leg at once. With look-ahead (the horizon tracker) the knee
  energy rises gradually instead (x{_f(hor.energy(la, 1) / hor.energy(top, 1), 2)} at {la:g},
  x{_f(hor.energy(lb, 1) / hor.energy(top, 1), 2)} at {lb:g} N·m), as the paper's does from
  {rise_txt(p_rise)} (x{_f(t2_ratio(la), 2)} at {la:g}, x{_f(t2_ratio(lb), 2)} at {lb:g}).
- **Plant not equal to the model (the headline)**: Appendix A's law as printed is marginally
  stable on any continuous plant and unstable on one lighter than its model; on the de Leva
  body it saturates on {100 * head_sat80:.1f} % of the samples at {top:g} N·m, torques ringing by
  {head.results[top].torque_chatter_nm:.1f} N·m per sample. The same closed form with a
  hold-consistent prediction (`prediction="hold"`) tracks the same plant to
  {_f(ref.results[top].rms_shank_deg, 2)} deg without saturating at {top:g} N·m.
- **Magnitude**: on the plants where nothing rings, kneectl's energies at {top:g} N·m are
  {_f(min(k_ratios), 2)}-{_f(max(k_ratios), 2)} (knee) and
  {_f(min(h_ratios), 2)}-{_f(max(h_ratios), 2)} (hip) of Table 2's. Sampling period, energy
  definition and integration do not explain it (below); the ground reaction at the shank end
  (the paper's model) raises the energies but needs torques above the limit the paper says does
  not saturate. Table 2's hip energy would need a mean hip torque at
  {100 * p80[0] / exc_h / hi:.0f} % of its own peak over a walking cycle: the paper's input (a
  cast-ankle "modified gait", not available) differs, a real difference.

## Reading the paper (OCR)
The project's copy of the paper is an OCR text: equations as LaTeX, tables as tab-separated
rows, and of the figures only their captions (no curves, no axes). How the garbled places were
read:

- **Table 2** keeps its first half (the five smallest limits) as three labelled rows, but
  prints the second half's three row labels run together on one line, the five largest limits
  at the end of that line, and then two unlabelled rows of numbers. Read as the hip row, then
  the knee row, of those limits: the order of the labels and of the first half (the two halves
  then join without a jump in either row).
  Values: `[table2]` of `data/popovic1991.toml`.
- **Table 1**: `m_τ`, `d_τ` and `J_{{C7}}` are read as m_T, d_T and J_CT (Fig. 1's
  notation); κ1..κ4 with the printed units. Values: `[body]`.
- **Eq. 1**: `cos φ̇_T` in the thigh term is read as `cos φ_T` (the kinetic energy is
  quadratic in the velocities; the shank term has `cos φ_T`).
- **Eq. 7**: `x_s` is read as x2 (B3 multiplies the shank's squared velocity) and F2's
  hip-acceleration term `sin x_1` as `sin x_3` (B4 belongs to the thigh); **Eq. 8**: κ5 as κ4
  (Table 1 has four κ).
- **Eq. A4**: `G_{{4,n}} u_{{4,n}}` is read as G4 u2 (there are two controls); **Eq. A11**:
  the `=` before the last square as `+` (A10 is a sum of squares); **A17**: `m_1` as M1;
  **A20**: `y_{{3,y}}` as y3.
- **Figs. 2-5**: only what the captions and the text state can be compared (cycle, stride,
  which limits saturate, how tracking degrades, how the socket force behaves):
  `[paper]` of `data/popovic1991.toml`, compared in the section on the figures.

## Model (`kneectl.plant.model`)
Thigh and shank-with-foot, hip motion as input, Table 1's body (`data/popovic1991.toml`; any body
is a config). Angles: segment from the downward vertical, distal end forward positive (so the
kinetic energy is exactly the paper's Eq. 1 and A1..B5 exactly Eq. 5). What differs from the
printed equations, and why:

- **Eq. 4/7 hip-acceleration and gravity terms** are printed as `-A4 xdd sin(phi) - A5 (ydd+g)
  cos(phi)`, i.e. for angles measured from the horizontal, while Eq. 1 is written for angles from
  the vertical. kneectl re-derives them from the Lagrangian of Eq. 1
  (`A4 (xdd cos phi + (ydd + g) sin phi)`); the unforced frictionless model then conserves
  energy: relative drift {_energy_drift():.1e} over {DRIFT_CHECK[0]:g} s with RK4 at
  {DRIFT_CHECK[1] * 1000:g} ms. Read literally with angles from the vertical, the printed Eq. 8
  would put a ground-reaction torque of about L_S x Y_G (up to {tb.l_shank_m * yg_max:.0f} N·m on
  this trial) on a vertical shank, far beyond every limit of Table 2: the printed equations mix
  the two conventions, and the re-derivation is the consistent reading.
- **G2 (Eq. 11)** is printed `+A2 cos(x3 - x1)/C`; solving Eq. 9 gives `-A2 cos(x3 - x1)/C`
  (the sign was lost; `tests/test_plant.py` solves Eq. 9 directly and compares).
- **Eq. 2 vs Eq. 8**: kappa1/kappa2 multiply angles/velocities in Eq. 2 and the reverse in Eq. 8;
  Table 1's units (k1 in N·m, k2 in N·m·s) agree with Eq. 2, which kneectl uses. The knee's
  passive torque also acts (reversed) on the thigh, which the printed F2 omits.
- **kappa4 (phi_T - pi/2)**: with angles from the vertical the rest angle pi/2 would be a
  horizontal thigh; kneectl uses a configurable rest angle ({tb.hip_rest_angle_rad:g} rad,
  hanging). With Table 1's kappa ({tb.k1_knee_stiffness_nm_per_rad:g}) these terms are
  negligible either way.
- **Ground reaction**: the paper applies it at the shank end (L_S = {tb.l_shank_m:g} m below the
  knee). On this trial the centre of pressure moves {100 * float(np.ptp(cop_n)):.0f} cm forward
  along the foot during stance, so a fixed point misplaces the ground reaction's lever arm by up
  to that much. kneectl applies it at the measured centre of pressure, a point fixed in the
  shank frame (`GaitInput.cop_*`); the paper's assumption remains available (NaN centre of
  pressure) and is one of the variants below.

## Input data (`kneectl.datasets.gait_input`)
BMClab `walk2` (right leg; CC BY 4.0), one cycle from the first to the second right-foot contact
on the plates: {motion.source}, T = {motion.period_s:.3f} s, stride {motion.hip_travel_m:.2f} m
(the paper's: {pf.cycle_s:g} s, {pf.stride_m:g} m). Hip = greater-trochanter marker, knee =
lateral epicondyle, ankle = lateral malleolus; markers low-passed at {MARKER_CUTOFF_HZ:g} Hz
(order-{FILTER_ORDER} zero-lag Butterworth), forces at {FORCE_CUTOFF_HZ:g} Hz, contact above
{CONTACT_N:g} N, cubic splines for derivatives. The subject's mass from the cycle's vertical
impulse is {subject_kg:.1f} kg; Table 1's thigh is Dempster's fraction of a
{eq_mass[0]:.1f} kg body and its shank-and-foot of a {eq_mass[1]:.1f} kg body: {fits}.
Inverse dynamics with Table 1's body needs a peak knee torque of {pk_nom:.1f} N·m and a peak
hip torque of {ph_nom:.1f} N·m; with the plant's (de Leva) body {head.peak_knee_nm:.1f} and
{head.peak_hip_nm:.1f} N·m.

## Table 2 beside kneectl (headline)
The tracker is the paper's method (Appendix A as printed) on Table 1's discrete model; the
plant is **not** that model: it is the continuous model (RK4, {first.substeps} sub-steps per
sample of h = {motion.h_s * 1000:.1f} ms, torques held over the sample) of a body rescaled to
de Leva's (1996, male) segment parameters relative to Dempster's (Winter), both from the BMClab
tables: thigh mass x{s.thigh_mass:.3f}, thigh centre-of-mass distance x{s.thigh_com:.3f},
thigh radius of gyration x{s.thigh_gyration:.3f}, shank-and-foot mass x{s.shank_foot_mass:.3f}
(m_T = {pb.m_thigh_kg:.2f} kg, m_S = {pb.m_shank_kg:.2f} kg against Table 1's
{tb.m_thigh_kg:g} and {tb.m_shank_kg:g}). Both joints limited to +-M; energy by Eq. 17 (knee:
beta = knee flexion; hip: beta = thigh angle, trunk vertical). Ratios are kneectl / paper.

{table2_markdown(table2_comparison(list(head.results.values())))}

At {top:g} N·m the paper's method saturates on {100 * head_sat80:.1f} % of the samples and its
torques change by {head.results[top].torque_chatter_nm:.1f} N·m per sample: on a plant that is
not its model the printed law rings at the sampling frequency up to the limits (next sections),
so its energy follows the limit rather than the gait. The same table for the **reference**
(the same plant, Appendix A's closed form with the hold prediction):

{table2_markdown(table2_comparison(list(ref.results.values())))}

The reference saturates first at {bind_txt(ref)}; its knee energy exceeds {RISE_FACTOR:g} times
its {top:g} N·m value first at {rise_txt(ref.rise)}. In the paper, the energies first change at
{lo:g} N·m (so the required peak torque lies between {lo:g} and {hi:g} N·m) and the knee energy
exceeds {RISE_FACTOR:g} times its {top:g} N·m value first at {rise_txt(p_rise)}.

## The three controllers on the headline plant
"none" = no torque limit. Chatter = mean |u(n+1) - u(n)| of the joint that changes more.

{controllers_markdown({"paper": list(head.results.values()),
                       "paper-hold": list(ref.results.values()),
                       "horizon": list(hor.results.values())})}

## Figures 2-5: what the captions state, beside kneectl
{figures_markdown(motion, figs)}

## Why the numbers differ
One factor at a time, from the headline or from the reference; Table 2's limits and no limit.
"Rises at" is the first limit, going down, at which the knee energy exceeds {RISE_FACTOR:g}
times its {top:g} N·m value.

{factors_markdown(rows)}

**Plant against model (control law).** {_stability_text(data_dir)} On the headline plant the
shank's inertia about the knee (A1) is x{a1_ratio:.3f} of the tracker's and the thigh's (B1)
x{b1_ratio:.3f}. Measured at {top:g} N·m, the torques change per sample by
{same_body.results[top].torque_chatter_nm:.1f} N·m (printed law, plant body = the tracker's),
{head.results[top].torque_chatter_nm:.1f} (printed law, de Leva body) and
{ref.results[top].torque_chatter_nm:.1f} (hold prediction), against
{head.id_change_nm:.1f} N·m for the inverse-dynamics torques. Runs whose torques change by more
than {RINGING_FACTOR:g} times that ring: {"; ".join(ringing) if ringing else "none"}. With no
limit, on Table 1's body with every mass and inertia scaled, the full model behaves as the
double-integrator analysis predicts ("predicted" = that analysis's verdict):

{sweep_markdown(mass_scale_sweep(data_dir))}

With no limit the printed law on the de Leva body {head_free}; the hold prediction tracks to
{ref_free.rms_shank_deg:.2f} / {ref_free.rms_thigh_deg:.2f} deg (shank / thigh RMS). kneectl's
earlier study used the tracker's own discrete model as the plant, where tracking is exact by
construction ({discrete.results[top].rms_shank_deg:.2f} deg at {top:g} N·m): that hid both the
ringing and the model error. This was a kneectl mistake, now fixed: the headline plant differs
from the model, and the tracker offers the hold prediction
(`PaperOptimalTracker(prediction="hold")`, the horizon tracker's sampled prediction likewise)
while the printed law stays available as the paper's method.

Could ringing explain Table 2? Clipping a ringing law by a lower limit lowers its energy: the
headline's hip energy {"falls" if head_hip_falls else "does not fall"} at every step from
{top:g} to {p_fall_to:g} N·m ({_f(head.energy(top, 0))} to {_f(head.energy(p_fall_to, 0))} J),
as the paper's hip energy falls ({p80[0]:g} to {p_hip_fall:g} J); but the headline's knee energy
falls with it ({_f(head.energy(top, 1))} to {_f(head.energy(p_fall_to, 1))} J) while the
paper's knee energy stays within {100 * p_knee_band:.0f} % of its {top:g} N·m value over the
same limits. A law ringing up to its limits on both joints does not give Table 2's knee column;
the paper's simulation most likely did not ring (its plant was probably its own discrete model,
as its Appendix suggests), so the energy gap is not explained by ringing.

**Ground reaction (model).** At the shank end, as in the paper's Eq. 2, the required peak knee
torque becomes {end_ref.peak_knee_nm:.1f} N·m and the hip's {end_ref.peak_hip_nm:.1f} N·m
(paper's Fig. 3: {pf.unsaturated_limit_nm:g} N·m does not saturate). With no limit the energies
are {_f(end_free.energy_hip_j)} / {_f(end_free.energy_knee_j)} J (hip / knee) against
{_f(ref_free.energy_hip_j)} / {_f(ref_free.energy_knee_j)} J at the centre of pressure: the knee's
is {"closer to" if closer else "no closer to"} the paper's {p80[1]:g} J. The shank end is the
paper's model, but with this trial it needs torques its Fig. 3 rules out; the lever arms of the
paper's own data were probably smaller. A real difference of model and input, kept as a variant
(`use_cop=False`).

**Sampling.** The reference's knee energy at {top:g} N·m is
{", ".join(f"{_f(v.results[top].energy_knee_j)} J at h = {v.variant.h_s * 1000:g} ms"
           for v in sampling)} and {_f(ref.results[top].energy_knee_j)} J at
{ref.variant.h_s * 1000:g} ms: a spread of {100 * (max(spread) / min(spread) - 1):.0f} %, far
from the factor between kneectl and Table 2.

**Energy definition.** Eq. 17 is explicit (|M| times |angle change| per sample, summed over one
cycle): kneectl computes exactly that. Other definitions, for scale:

{energies_markdown(energy_cases)}

Taking the integral of |power| instead of Eq. 17's samples changes the reference's knee energy
by a factor {fine_ratio:.3f};
positive and net work can only be smaller (each sums at most |M| |angle change|). Motor
(thermal) losses need a motor the paper does not give (its actuator is ideal), so they are
not computed. The paper's energies, like kneectl's, are those of one cycle (Fig. 2: one
averaged cycle).

**Trial and body: the real differences.** Across the variants that neither ring nor lose the leg
at {top:g} N·m, kneectl's knee energy is {_f(min(k_ratios), 2)} to {_f(max(k_ratios), 2)} times
the paper's and the hip's {_f(min(h_ratios), 2)} to {_f(max(h_ratios), 2)} times. The shape:
the paper's energies first change at {lo:g} N·m and its knee energy rises at
{rise_txt(p_rise)}; the reference first saturates at {bind_txt(ref)} and its knee energy rises
at {rise_txt(ref.rise)}, walk1 {bind_txt(by_label["paper-hold, walk1"])} and
{rise_txt(by_label["paper-hold, walk1"].rise)}, gait-pig.c3d
{bind_txt(by_label["paper-hold, gait-pig.c3d"])} and
{rise_txt(by_label["paper-hold, gait-pig.c3d"].rise)}. In the paper the rise comes
{_gap(lo, p_rise)} below the first binding limit, in the reference {_gap(ref.binding_limit,
ref.rise)}: in both the knee energy stays put while only the peaks are clipped and rises once
the knee's own required peak ({_f(ref.peak_knee_nm)} N·m in the reference) can no longer be
delivered. The paper's torques bind from {lo:g} N·m, above the reference's required peaks
({_f(ref.peak_knee_nm)} / {_f(ref.peak_hip_nm)} N·m knee / hip): its gait needed larger torques,
which moves its whole curve to higher limits. The paper's subject walked with an ankle cast in a
"modified gait pattern" whose recording is not available.

How large the paper's torques must have been: Table 2's {top:g} N·m energies divided by this
trial's joint excursions over the cycle (sum of |angle change|: {exc_k:.2f} rad knee,
{exc_h:.2f} rad hip) give mean torques of {p80[1] / exc_k:.1f} N·m (knee) and
{p80[0] / exc_h:.1f} N·m (hip) over the whole motion, against {ref.energy(top, 1) / exc_k:.1f}
and {ref.energy(top, 0) / exc_h:.1f} N·m in the reference (whose peaks are
{_f(ref.peak_knee_nm)} and {_f(ref.peak_hip_nm)} N·m: the hip's mean is
{100 * ref.energy(top, 0) / exc_h / ref.peak_hip_nm:.0f} % of its peak). The paper's hip mean is
{100 * p80[0] / exc_h / hi:.0f} % of the upper bound of its required peak ({hi:g} N·m): a hip
torque held near its peak for the whole cycle, which a walking hip does not do. Unless the
paper's joints moved much more than a walking leg's (or Table 2 sums more than the one cycle of
Fig. 2; the text does not say), its energies cannot come from one cycle of walking torques below the
limits. So its torques, and with them its
energies and where they rise, cannot be reproduced here: a real difference of input data, not a
kneectl mistake.

## Small board
The paper counts {pf.tracker_ops[0]} multiplications, {pf.tracker_ops[1]} additions,
{pf.tracker_ops[2]} trigonometric functions and {pf.tracker_ops[3]} input/output operations per
interval, under {pf.tracker_time_s * 1000:g} ms on a 68HC11, at an ARC period of
{pf.arc_period_s * 1000:g} ms. `PaperOptimalTracker` is that closed form (A6-A7, A17-A20) in
both predictions (the hold prediction changes one constant), O(1) per step and free of
allocation; `make bench` prints its cost per step. It stays kneectl's tracker for a small
board, with the hold prediction wherever the plant is a real leg (the printed prediction rings,
above); the receding-horizon tracker needs SciPy and a bounded least-squares solve per step (a
design-study tool).

## The patent's regulators on the model (knee tracking, control period {REGULATOR_H_S * 1000:g} ms)
The knee follows walk2's knee angle while the "amputee" (inverse-dynamics hip torque + PD)
drives the thigh; torque limit {reg_lim:g} N·m; gains in `data/regulator.toml`. In stance the
prescribed ground reaction makes the shank an inverted pendulum (up to L_S x Y_G =
{tb.l_shank_m * yg_max:.0f} N·m/rad of negative stiffness), so the PID's proportional gain must
exceed it.

{chr(10).join(reg)}

"Measured moment" is an ideal pylon load cell reading the external knee moment (ground reaction,
gravity, coupling: F1 of Eq. 9). Impedance uses a stiffness of {imp_k:g} N·m/rad, damping
{imp_d:g} N·m·s/rad and one equilibrium angle per each of {imp_n} equal parts of the cycle (the
desired knee angle's mean there, as the patent's BTW phases would hold), with the trajectory's
moment as feed-forward.
"""
    return text


def write_popovic_doc(data_dir: Path, path: Path) -> str:
    """Regenerate ``docs/popovic1991.md``."""
    text = popovic_report(data_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode())
    return text
