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

:func:`kneectl.reports.popovic.popovic_report` renders ``docs/popovic1991.md`` from what is
computed here; the plant's body comes from :mod:`kneectl.datasets.body_segments`.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.datasets.body_segments import plant_body
from kneectl.datasets.gait_input import (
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
)
from kneectl.regulation.pid import ImpedanceController, ImpedanceParams

DEFAULT_LIMITS = (35, 40, 45, 50, 55, 60, 65, 70, 75, 80)


UNLIMITED_NM = 1e6
"""A torque limit that never binds ("no limit" columns)."""


METHODS = ("paper", "paper-hold", "horizon")


PLANTS = ("rk4", "euler")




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


SHAPE_LIMITS = (40.0, 35.0)
"""The two smallest limits of Table 2, where the report compares the shape of the knee energy."""


RISE_FACTOR = 1.10
"""A knee energy "rises" once it exceeds its value at the largest limit by this factor (fixed
before any comparison was made)."""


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


def body_mass_from_impulse(motion: DesiredMotion, g_m_s2: float = 9.81) -> float:
    """Body mass (kg) from one foot's vertical impulse over a cycle: both feet together carry
    the weight on average, so m = 2 * integral(Y_G dt) / (g T) (trapezoidal)."""
    fy = motion.cycle(motion.inputs[:, 3])
    impulse = float(np.sum(0.5 * (fy[1:] + fy[:-1])) * motion.h_s)
    return 2.0 * impulse / (g_m_s2 * motion.period_s)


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
