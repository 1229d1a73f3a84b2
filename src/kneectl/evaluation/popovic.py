"""The torque-limit design study of Popović et al. (1991), Table 2 and Figs. 3-5, against the paper.

For each torque limit M (|u| <= M on both joints) the prosthesis model tracks one real gait
cycle under the paper's optimal tracking (Appendix A, ``paper``), the same closed form with a
hold-consistent prediction (``paper-hold``) or kneectl's receding-horizon tracker
(``horizon``). The tracker always inverts the discrete model (Eq. A4) of Table 1's body; the
plant it drives is, by default, *another* model: the continuous equations (RK4, ``substeps``
per sample, torques held over the sample as Eq. A2) of a body whose segment parameters follow
another anthropometric table (:func:`deleva_body`). Saturation and tracking error are thus
measured, not assumed away. ``plant="euler"`` with ``plant_body="table1"`` is the paper's own
discrete problem (plant = the tracker's model), where tracking is exact by construction.

Energy (Eq. 17): ``E_i = sum_j |M_i(t_j)| |beta_i(t_{j+1}) - beta_i(t_j)|`` with
beta_K = phi_T - phi_S (knee flexion) and beta_H = phi_T (hip flexion, trunk taken vertical);
also over the plant's sub-steps (the integral of |power|), positive work only and net work.

:func:`popovic_report` renders ``docs/popovic1991.md``; every number in it is computed here.
"""

from __future__ import annotations

import csv
import functools
import io
import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.datasets.gait_input import (
    CONTACT_N,
    FILTER_ORDER,
    FORCE_CUTOFF_HZ,
    MARKER_CUTOFF_HZ,
    DesiredMotion,
    load_bmclab_cycle,
    load_c3d_cycle,
)
from kneectl.plant.model import (
    AKPModel,
    BodyParams,
    GaitInput,
    State,
    joint_energy,
    load_popovic_data,
    table1_body,
)
from kneectl.regulation.optimal_tracking import (
    HorizonTracker,
    PaperOptimalTracker,
    double_integrator_poles,
    stable_inertia_ratio,
)
from kneectl.regulation.pid import ImpedanceController, ImpedanceParams

DEFAULT_LIMITS = (35, 40, 45, 50, 55, 60, 65, 70, 75, 80)
UNLIMITED_NM = 1e6
"""A torque limit that never binds ("no limit" columns)."""
METHODS = ("paper", "paper-hold", "horizon")
PLANTS = ("rk4", "euler")
PLANT_BODIES = ("deleva", "table1")
TRIALS = ("walk1", "walk2", "gait-pig")
LOST_DEG = 45.0
"""A run whose shank RMS error exceeds this has lost the leg (the limb tumbles)."""
DIVERGED = 1e4
"""|angle| (rad) or |velocity| (rad/s) beyond which a simulation is stopped as diverged."""
COLUMNS = ("method", "limit_nm", "rms_shank_deg", "rms_thigh_deg", "saturation_fraction",
           "energy_hip_j", "energy_knee_j", "torque_chatter_nm")


@dataclass
class SimResult:
    """One closed-loop cycle: states at the samples (``x``) and at the plant's sub-steps
    (``x_fine``), torques held over each sample (``u``), socket force at the hip."""

    method: str
    limit_nm: float
    t: np.ndarray
    x: np.ndarray          # (N + 1, 4) phi_S, dphi_S, phi_T, dphi_T
    u: np.ndarray          # (N, 2) knee, hip torque (N·m)
    hip_force: np.ndarray  # (N, 2) socket force on the leg, x and y (N)
    motion: DesiredMotion
    x_fine: np.ndarray     # (N * substeps + 1, 4)
    substeps: int

    @property
    def rms_shank_deg(self) -> float:
        z = self.motion.cycle(self.motion.phi_s)
        return float(np.degrees(np.sqrt(np.mean((self.x[:, 0] - z) ** 2))))

    @property
    def rms_thigh_deg(self) -> float:
        z = self.motion.cycle(self.motion.phi_t)
        return float(np.degrees(np.sqrt(np.mean((self.x[:, 2] - z) ** 2))))

    @property
    def lost(self) -> bool:
        return not self.rms_shank_deg <= LOST_DEG

    @property
    def saturation_fraction(self) -> float:
        """Fraction of samples at which either torque sits on the limit."""
        sat = np.abs(self.u) >= self.limit_nm * (1 - 1e-9)
        return float(np.mean(sat.any(axis=1)))

    @property
    def torque_chatter_nm(self) -> float:
        """Mean |u_{n+1} - u_n| (N·m per sample), the larger of the two joints: a smooth
        torque changes by ~1 N·m per 5 ms sample; a law ringing at the sampling rate by tens."""
        return float(np.abs(np.diff(self.u, axis=0)).mean(axis=0).max())

    def _angles(self, fine: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = self.x_fine if fine else self.x
        u = np.repeat(self.u, self.substeps, axis=0) if fine else self.u
        return u, x[:, 2] - x[:, 0], x[:, 2]

    @property
    def energy_knee_j(self) -> float:
        u, knee, _ = self._angles(False)
        return joint_energy(u[:, 0], knee)

    @property
    def energy_hip_j(self) -> float:
        u, _, hip = self._angles(False)
        return joint_energy(u[:, 1], hip)

    def energy_variants(self) -> dict[str, tuple[float, float]]:
        """(hip, knee) energies (J) by definition: Eq. 17 on the samples, Eq. 17 over the
        plant's sub-steps (-> the integral of |power|), positive work and net work done by the
        actuators (knee power = -M_K d(beta_K)/dt: M_K extends, beta_K is flexion)."""
        out: dict[str, tuple[float, float]] = {}
        for name, fine in (("eq17", False), ("eq17_substeps", True)):
            u, knee, hip = self._angles(fine)
            out[name] = (joint_energy(u[:, 1], hip), joint_energy(u[:, 0], knee))
        u, knee, hip = self._angles(True)
        wk = -u[:, 0] * np.diff(knee)
        wh = u[:, 1] * np.diff(hip)
        out["positive_work"] = (float(np.sum(np.maximum(wh, 0))), float(np.sum(np.maximum(wk, 0))))
        out["net_work"] = (float(np.sum(wh)), float(np.sum(wk)))
        return out

    def row(self) -> dict[str, float | str]:
        return {"method": self.method, "limit_nm": self.limit_nm,
                "rms_shank_deg": round(self.rms_shank_deg, 4),
                "rms_thigh_deg": round(self.rms_thigh_deg, 4),
                "saturation_fraction": round(self.saturation_fraction, 4),
                "energy_hip_j": round(self.energy_hip_j, 3),
                "energy_knee_j": round(self.energy_knee_j, 3),
                "torque_chatter_nm": round(self.torque_chatter_nm, 3)}


def simulate(model: AKPModel, motion: DesiredMotion, method: str, limit_nm: float,
             substeps: int = 4, horizon: int = 40, plant: str = "rk4",
             plant_model: AKPModel | None = None) -> SimResult:
    """Closed-loop tracking of ``motion`` under torque limits +-``limit_nm``.

    ``model`` is what the tracker inverts; ``plant_model`` (default: ``model``) is the body the
    plant integrates, by ``plant`` = ``"rk4"`` (continuous, ``substeps`` RK4 steps per sample)
    or ``"euler"`` (one explicit Euler step: the discrete model of Eq. A4).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method '{method}' ({', '.join(METHODS)})")
    if plant not in PLANTS:
        raise ValueError(f"unknown plant '{plant}' ({', '.join(PLANTS)})")
    pm = plant_model or model
    h = motion.h_s
    n = motion.n_cycle
    last = motion.t.size - 1  # targets beyond the cycle come from the recording after it
    inputs = [GaitInput(*row) for row in motion.inputs.tolist()]
    z = np.column_stack((motion.phi_s, motion.dphi_s, motion.phi_t, motion.dphi_t))
    x: State = (float(z[0, 0]), float(z[0, 1]), float(z[0, 2]), float(z[0, 3]))
    sub = substeps if plant == "rk4" else 1
    xs = np.empty((n + 1, 4))
    xf = np.empty((n * sub + 1, 4))
    us = np.empty((n, 2))
    hf = np.empty((n, 2))
    xs[0] = xf[0] = x
    paper = PaperOptimalTracker(h, -limit_nm, limit_nm,
                                prediction="hold" if method == "paper-hold" else "euler")
    hor = HorizonTracker(h, -limit_nm, limit_nm, horizon=horizon)
    dt = h / sub
    for k in range(n):
        inp = inputs[k]
        a = model.affine_terms(x, inp)
        if method == "horizon":
            idx = [min(k + j, last) for j in range(horizon)]
            terms = [a] + [model.affine_terms((float(z[i, 0]), float(z[i, 1]), float(z[i, 2]),
                                               float(z[i, 3])), inputs[i]) for i in idx[1:]]
            nxt = [min(k + 1 + j, last) for j in range(horizon)]
            u = hor.step(x, terms, z[nxt, 0], z[nxt, 2])  # type: ignore[arg-type]
        else:
            j = min(k + 2, last)
            u = paper.step(x, a, float(z[j, 0]), float(z[j, 2]))
        us[k] = u
        dx = pm.derivative(x, u, inp)
        hf[k] = pm.hip_force(x, (dx[1], dx[3]), inp)
        diverged = False
        for i in range(sub):
            try:
                x = (pm.step_rk4(x, u, inp, dt) if plant == "rk4"
                     else pm.step_euler(x, u, inp, dt))
            except (ValueError, OverflowError):  # math domain error on an infinite angle
                diverged = True
            if diverged or not max(abs(v) for v in x) < DIVERGED:
                diverged = True
                break
            xf[k * sub + 1 + i] = x
        if diverged:  # the leg is lost for good: stop here
            xs[k + 1:] = xf[k * sub + 1:] = us[k:] = hf[k:] = math.nan
            break
        xs[k + 1] = x
    return SimResult(method, float(limit_nm), motion.cycle(motion.t), xs, us, hf, motion, xf,
                     sub)


def _read_bsp(path: Path) -> dict[str, dict[str, float]]:
    """A body-segment-parameter table (tab-separated, header row, one segment per row)."""
    from kneectl.errors import InputError

    try:
        lines = [ln.split("\t") for ln in path.read_text().splitlines() if ln.strip()]
        head = [c.strip() for c in lines[0]]
        return {r[0].strip(): {h: float(v) for h, v in zip(head[2:], r[2:], strict=True)}
                for r in lines[1:]}
    except (OSError, ValueError, IndexError) as exc:
        raise InputError(f"{path}: cannot read the segment table ({exc})") from None


@dataclass(frozen=True)
class BodyScale:
    """Ratios of de Leva's (1996, male) to Dempster's (via Winter) segment parameters."""

    thigh_mass: float
    thigh_com: float
    thigh_gyration: float
    shank_foot_mass: float


def deleva_scale(data_dir: Path) -> BodyScale:
    """Segment-parameter ratios de Leva (1996) / Dempster (Winter) from the BMClab tables:
    thigh mass, centre-of-mass distance and radius of gyration; shank + foot mass."""
    from kneectl.errors import InputError

    d = data_dir / "bmclab-bmc-gait"
    dem = _read_bsp(d / "BSP_DempsterWinter.txt")
    lev = _read_bsp(d / "BSPmale_ZdeLeva.txt")
    try:
        return BodyScale(
            thigh_mass=lev["Thigh"]["Mass"] / dem["Thigh"]["Mass"],
            thigh_com=lev["Thigh"]["CM Long"] / dem["Thigh"]["CM prox"],
            thigh_gyration=lev["Thigh"]["Rg Sag"] / dem["Thigh"]["Rg CM"],
            shank_foot_mass=(lev["Shank"]["Mass"] + lev["Foot"]["Mass"])
            / dem["Foot leg"]["Mass"])
    except KeyError as exc:
        raise InputError(f"{d}: segment tables lack {exc}") from None


def deleva_body(data_dir: Path, body: BodyParams | None = None) -> BodyParams:
    """Table 1's body with its thigh and shank-foot rescaled by :func:`deleva_scale`: the body a
    tracker built on one anthropometric table meets when the leg follows another (segment
    inertia about the centre of mass scales with mass x radius of gyration squared)."""
    b = body or table1_body()
    s = deleva_scale(data_dir)
    return b.model_copy(update={
        "m_thigh_kg": b.m_thigh_kg * s.thigh_mass,
        "d_thigh_m": b.d_thigh_m * s.thigh_com,
        "j_thigh_kgm2": b.j_thigh_kgm2 * s.thigh_mass * s.thigh_gyration ** 2,
        "m_shank_kg": b.m_shank_kg * s.shank_foot_mass,
        "j_shank_kgm2": b.j_shank_kgm2 * s.shank_foot_mass})


def plant_body(data_dir: Path, name: str) -> BodyParams:
    from kneectl.errors import InputError

    if name == "table1":
        return table1_body()
    if name == "deleva":
        return deleva_body(data_dir)
    raise InputError(f"unknown plant body '{name}' (known: {', '.join(PLANT_BODIES)})")


# The study's inputs on a grid of this step (rad, rad/s, rad/s², N, m: far below anything the
# figures resolve). The paper's method saturating on a continuous plant is chaotic: a
# last-bit difference in its inputs - the marker angles' arctan2 is vectorized differently on
# CPUs with and without AVX-512 - changed its saturated share at 80 N·m from 68.9 % to 72.8 %,
# and docs/popovic1991.md could not be reproduced on another machine. On the grid, such
# differences round away (``tests/test_popovic_report.py`` moves every input by one ulp).
INPUT_GRID = 1e-5


def quantize_motion(motion: DesiredMotion, step: float = INPUT_GRID) -> DesiredMotion:
    """``motion`` with every array but the sample times rounded to multiples of ``step``
    (NaN stays NaN)."""
    def q(a: Any) -> Any:
        return np.round(np.asarray(a, dtype=np.float64) / step) * step if a is not None else a

    return replace(motion, phi_s=q(motion.phi_s), phi_t=q(motion.phi_t),
                   dphi_s=q(motion.dphi_s), dphi_t=q(motion.dphi_t),
                   ddphi_s=q(motion.ddphi_s), ddphi_t=q(motion.ddphi_t),
                   inputs=q(motion.inputs), cop_foot_fraction=q(motion.cop_foot_fraction))


def load_trial(data_dir: Path, trial: str, h_s: float = 0.005,
               use_cop: bool = True) -> DesiredMotion:
    """The desired motion and inputs of a named trial (see :func:`run_study`), on the
    :data:`INPUT_GRID` (:func:`quantize_motion`)."""
    from kneectl.errors import InputError

    if trial == "gait-pig":
        return quantize_motion(load_c3d_cycle(
            data_dir / "c3d-org-gait-samples" / "gait-pig.c3d", "right", h_s=h_s,
            use_cop=use_cop, lookahead_s=0.1))
    if trial not in ("walk1", "walk2"):
        raise InputError(f"unknown trial '{trial}' (known: {', '.join(TRIALS)})")
    d = data_dir / "bmclab-bmc-gait"
    return quantize_motion(load_bmclab_cycle(d / f"{trial}.trc", d / f"{trial}.forces",
                                             h_s=h_s, use_cop=use_cop, lookahead_s=0.3))


def run_study(data_dir: Path, limits: Sequence[float] = DEFAULT_LIMITS,
              methods: Sequence[str] = METHODS, trial: str = "walk2", h_s: float = 0.005,
              plant: str = "rk4", body: str = "deleva", use_cop: bool = True,
              progress: Callable[[str], None] | None = None,
              ) -> tuple[list[SimResult], DesiredMotion, float]:
    """Run every (method, limit) pair; returns the results, the input motion and the time (s).

    ``trial``: ``walk1`` / ``walk2`` (BMClab, right leg) or ``gait-pig`` (C3D.ORG sample,
    right leg, Plug-in-Gait joint centres). The tracker inverts Table 1's discrete model; the
    plant is ``plant`` (``rk4`` continuous, ``euler`` = the tracker's discrete model) of the
    body ``body`` (``deleva``: :func:`deleva_body`; ``table1``: the tracker's own).
    ``use_cop``: the ground reaction acts at the measured centre of pressure (else at the shank
    end, the paper's Eq. 2). ``progress`` is called before each simulation (its name).
    """
    motion = load_trial(data_dir, trial, h_s, use_cop)
    model = AKPModel()
    pm = AKPModel(plant_body(data_dir, body))
    t0 = time.perf_counter()
    results = []
    for m in methods:
        for lim in limits:
            if progress is not None:
                progress(f"{m} at {lim:g} N·m")
            results.append(simulate(model, motion, m, lim, plant=plant, plant_model=pm))
    return results, motion, time.perf_counter() - t0


@dataclass(frozen=True)
class Variant:
    """One configuration of the study (see :func:`factor_variants`)."""

    label: str
    method: str = "paper"
    trial: str = "walk2"
    use_cop: bool = True
    h_s: float = 0.005
    plant: str = "rk4"
    body: str = "deleva"


HEADLINE = Variant("headline: the paper's method, continuous plant, de Leva body")
STUDY_LIMITS = (*DEFAULT_LIMITS, UNLIMITED_NM)


@functools.cache
def cached_run(data_dir: str, variant: Variant, limits: tuple[float, ...] = STUDY_LIMITS,
               ) -> tuple[list[SimResult], DesiredMotion]:
    """:func:`run_study` of one variant, memoized in the process (the report and the tests
    share it)."""
    res, motion, _ = run_study(Path(data_dir), limits, (variant.method,), variant.trial,
                               variant.h_s, variant.plant, variant.body, variant.use_cop)
    return res, motion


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


SHAPE_LIMITS = (40.0, 35.0)
"""The two smallest limits of Table 2, where the report compares the shape of the knee energy."""
RISE_FACTOR = 1.10
"""A knee energy "rises" once it exceeds its value at the largest limit by this factor (fixed
before any comparison was made)."""


def _f(v: float, nd: int = 1) -> str:
    return f"{v:.{nd}f}" if math.isfinite(v) else "n/a"


def _lim(v: float) -> str:
    return "none" if v >= UNLIMITED_NM else f"{v:g}"


def rise_limit(limits: Sequence[float], energies: Sequence[float],
               factor: float = RISE_FACTOR) -> float | None:
    """Going down from the largest limit, the first limit at which the energy exceeds
    ``factor`` times its value at the largest limit (None if it never does)."""
    pairs = sorted(zip(limits, energies, strict=True), reverse=True)
    top = pairs[0][1]
    return next((lim for lim, e in pairs if not e <= factor * top), None)


def paper_binding_limit() -> tuple[float, float]:
    """From Table 2: (largest limit whose energies differ from the largest limit's, the next
    larger limit): the paper's required peak torque lies between them."""
    t = load_popovic_data().table2
    rows = sorted(zip(t.limit_nm, t.energy_hip_j, t.energy_knee_j, strict=True), reverse=True)
    top = rows[0]
    for (lim, eh, ek), (above, _, _) in zip(rows[1:], rows, strict=False):
        if eh != top[1] or ek != top[2]:
            return lim, above
    return rows[-1][0], rows[-1][0]


def table2_comparison(results: Sequence[SimResult]) -> list[dict[str, float | bool]]:
    """Table 2 beside kneectl's energies, one row per Table 2 limit (data; rendered by
    :func:`table2_markdown`). Ratios are kneectl / paper."""
    t = load_popovic_data().table2
    by = {r.limit_nm: r for r in results}
    rows: list[dict[str, float | bool]] = []
    for lim, eh, ek in zip(t.limit_nm, t.energy_hip_j, t.energy_knee_j, strict=True):
        r = by.get(float(lim))
        if r is None:
            continue
        rows.append({"limit_nm": float(lim), "paper_hip_j": eh, "kneectl_hip_j": r.energy_hip_j,
                     "ratio_hip": r.energy_hip_j / eh, "paper_knee_j": ek,
                     "kneectl_knee_j": r.energy_knee_j, "ratio_knee": r.energy_knee_j / ek,
                     "rms_shank_deg": r.rms_shank_deg, "rms_thigh_deg": r.rms_thigh_deg,
                     "saturated": r.saturation_fraction, "chatter_nm": r.torque_chatter_nm,
                     "lost": r.lost})
    return rows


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


def body_mass_from_impulse(motion: DesiredMotion, g_m_s2: float = 9.81) -> float:
    """Body mass (kg) from one foot's vertical impulse over a cycle: both feet together carry
    the weight on average, so m = 2 * integral(Y_G dt) / (g T) (trapezoidal)."""
    fy = motion.cycle(motion.inputs[:, 3])
    impulse = float(np.sum(0.5 * (fy[1:] + fy[:-1])) * motion.h_s)
    return 2.0 * impulse / (g_m_s2 * motion.period_s)


def table1_equivalent_mass(data_dir: Path) -> tuple[float, float]:
    """Body masses (kg) for which Table 1's thigh and shank-and-foot are Dempster's fractions."""
    dem = _read_bsp(data_dir / "bmclab-bmc-gait" / "BSP_DempsterWinter.txt")
    b = table1_body()
    return b.m_thigh_kg / dem["Thigh"]["Mass"], b.m_shank_kg / dem["Foot leg"]["Mass"]


def required_torques(motion: DesiredMotion, body: BodyParams) -> tuple[float, float]:
    """Peak |M_K|, |M_H| (N·m) over the cycle by inverse dynamics of the desired motion."""
    u1, u2 = AKPModel(body).inverse_dynamics(motion.phi_s, motion.phi_t, motion.dphi_s,
                                             motion.dphi_t, motion.ddphi_s, motion.ddphi_t,
                                             motion.inputs)
    c = slice(0, motion.n_cycle + 1)
    return float(np.abs(u1[c]).max()), float(np.abs(u2[c]).max())


def inverse_dynamics_energies(motion: DesiredMotion, body: BodyParams
                              ) -> dict[str, tuple[float, float]]:
    """(hip, knee) energies (J) of the desired motion with its inverse-dynamics torques (no
    controller, no limit), by the definitions of :meth:`SimResult.energy_variants` (samples)."""
    u1, u2 = AKPModel(body).inverse_dynamics(motion.phi_s, motion.phi_t, motion.dphi_s,
                                             motion.dphi_t, motion.ddphi_s, motion.ddphi_t,
                                             motion.inputs)
    c = slice(0, motion.n_cycle + 1)
    knee = motion.cycle(motion.phi_t - motion.phi_s)
    hip = motion.cycle(motion.phi_t)
    wk = -u1[c][:-1] * np.diff(knee)
    wh = u2[c][:-1] * np.diff(hip)
    e17 = (joint_energy(u2[c], hip), joint_energy(u1[c], knee))
    return {"eq17": e17, "eq17_substeps": (math.nan, math.nan),
            "positive_work": (float(np.sum(np.maximum(wh, 0))), float(np.sum(np.maximum(wk, 0)))),
            "net_work": (float(np.sum(wh)), float(np.sum(wk)))}


REFERENCE = Variant("paper-hold, continuous plant, de Leva body", method="paper-hold")


def factor_variants() -> list[tuple[Variant, str]]:
    """The study's variants, each changing one factor from the headline or from the
    reference (the hold-prediction run, which does not ring), with what it changes."""
    return [
        (HEADLINE, "the headline"),
        (Variant("paper, continuous plant, Table 1 body", body="table1"),
         "plant body = the tracker's (only the continuous-vs-discrete error remains)"),
        (Variant("paper, discrete plant, Table 1 body", plant="euler", body="table1"),
         "plant = the tracker's own discrete model (kneectl's earlier study)"),
        (REFERENCE, "the reference: the headline with the hold prediction"),
        (Variant("horizon, continuous plant, de Leva body", method="horizon"),
         "receding-horizon tracker instead of the two-samples-ahead law"),
        (replace(REFERENCE, label="paper-hold, ground reaction at the shank end",
                 use_cop=False), "ground reaction at the shank end (the paper's Eq. 2)"),
        (replace(HEADLINE, label="paper, ground reaction at the shank end", use_cop=False),
         "the paper's method and ground-reaction model together"),
        (replace(REFERENCE, label="paper-hold, h = 1 ms", h_s=0.001), "sampling period"),
        (replace(REFERENCE, label="paper-hold, h = 10 ms", h_s=0.010), "sampling period"),
        (replace(REFERENCE, label="paper-hold, h = 20 ms", h_s=0.020),
         "sampling period = the paper's ARC period"),
        (replace(REFERENCE, label="paper-hold, walk1", trial="walk1"), "another subject"),
        (replace(REFERENCE, label="paper-hold, gait-pig.c3d", trial="gait-pig"),
         "another subject and lab"),
    ]


RINGING_FACTOR = 3.0
"""A run "rings" when its torques change per sample by more than this many times the
inverse-dynamics torques of the same motion do (fixed before any comparison was made)."""


@dataclass(frozen=True)
class VariantSummary:
    variant: Variant
    change: str
    peak_knee_nm: float
    peak_hip_nm: float
    id_change_nm: float
    """Mean |change per sample| of the inverse-dynamics torques (the larger joint's), N·m."""
    results: dict[float, SimResult]

    def rings(self, lim: float) -> bool:
        return not self.results[lim].torque_chatter_nm <= RINGING_FACTOR * self.id_change_nm

    def energy(self, lim: float, joint: int) -> float:
        r = self.results[lim]
        return r.energy_hip_j if joint == 0 else r.energy_knee_j

    @property
    def binding_limit(self) -> float | None:
        """Largest limit (below none) with any saturated sample."""
        sat = [lim for lim, r in self.results.items()
               if lim < UNLIMITED_NM and r.saturation_fraction > 0]
        return max(sat) if sat else None

    @property
    def rise(self) -> float | None:
        lims = [lim for lim in self.results if lim < UNLIMITED_NM]
        return rise_limit(lims, [self.energy(lim, 1) for lim in lims])


def summarize(data_dir: Path, variant: Variant, change: str) -> VariantSummary:
    res, motion = cached_run(str(data_dir), variant)
    body = plant_body(data_dir, variant.body)
    pk, ph = required_torques(motion, body)
    u1, u2 = AKPModel(body).inverse_dynamics(motion.phi_s, motion.phi_t, motion.dphi_s,
                                             motion.dphi_t, motion.ddphi_s, motion.ddphi_t,
                                             motion.inputs)
    c = slice(0, motion.n_cycle)
    change_nm = max(float(np.abs(np.diff(u1[c])).mean()), float(np.abs(np.diff(u2[c])).mean()))
    return VariantSummary(variant, change, pk, ph, change_nm, {r.limit_nm: r for r in res})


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


DRIFT_CHECK = (10.0, 0.001)
"""Duration and RK4 step (s) of the energy-conservation check in the report."""
REGULATOR_H_S = 0.001
"""Control period (s) of the patent-regulator rows of the report."""


MASS_SCALES = (0.45, 0.55, 0.9, 0.97, 1.0, 1.03, 1.1, 1.5, 2.0)
"""Plant/model mass-and-inertia ratios of the stability sweep (:func:`mass_scale_sweep`)."""


def mass_scale_sweep(data_dir: Path, scales: Sequence[float] = MASS_SCALES,
                     methods: Sequence[str] = ("paper", "paper-hold"),
                     ) -> dict[tuple[str, float], SimResult]:
    """The double-integrator stability bounds checked on the full model: walk2, no torque
    limit, the plant = Table 1's body with every segment mass and inertia times ``scale``."""
    motion = cached_run(str(data_dir), HEADLINE)[1]
    b = table1_body()
    model = AKPModel(b)
    out = {}
    for k in scales:
        pm = AKPModel(b.model_copy(update={
            "m_shank_kg": b.m_shank_kg * k, "m_thigh_kg": b.m_thigh_kg * k,
            "j_shank_kgm2": b.j_shank_kgm2 * k, "j_thigh_kgm2": b.j_thigh_kgm2 * k}))
        for m in methods:
            out[(m, k)] = simulate(model, motion, m, UNLIMITED_NM, plant="rk4", plant_model=pm)
    return out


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


IMPEDANCE_DEFAULTS = (600.0, 12.0, 25)
"""Stiffness (N·m/rad), damping (N·m·s/rad) and phases of the impedance row of the report."""


def impedance_from_trajectory(motion: DesiredMotion, n_phases: int, limit_nm: float,
                              stiffness_nm_per_rad: float = IMPEDANCE_DEFAULTS[0],
                              damping_nms_per_rad: float = IMPEDANCE_DEFAULTS[1],
                              ) -> tuple[ImpedanceController, np.ndarray]:
    """Per-phase impedance whose equilibrium angles are the mean desired knee flexion of each of
    ``n_phases`` equal parts of the cycle; returns the controller and the phase of each sample."""
    n = motion.n_cycle
    theta = motion.cycle(motion.phi_t - motion.phi_s)
    bounds = [int(i * n / n_phases) for i in range(n_phases)] + [n + 1]
    table: dict[Hashable, ImpedanceParams] = {
        i: ImpedanceParams(stiffness_nm_per_rad=stiffness_nm_per_rad,
                           damping_nms_per_rad=damping_nms_per_rad,
                           equilibrium_rad=float(theta[bounds[i]:bounds[i + 1]].mean()))
        for i in range(n_phases)}
    ctrl = ImpedanceController(table, table[0], -limit_nm, limit_nm)
    phase = np.searchsorted(np.asarray(bounds), np.arange(n + 1), side="right") - 1
    return ctrl, phase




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
    path.write_text(text)
    return text
