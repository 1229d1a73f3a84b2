"""Training and test data for the Trajectory Generator from the recordings in ../shared/data.

* Bovi et al. 2011 normative curves (no licence: used for validation and local tables only, never
  shipped): :func:`bovi_cycles`.
* BMClab walk1/walk2 (CC BY 4.0): one cycle per leg with two contacts on the plates; knee angle
  from markers (flexion = phi_T - phi_S), knee moment by inverse dynamics of the prosthesis model
  (Table 1 body; N·m divided by the body mass estimated from the plates), localized pressures
  from the plates' vertical force and centre of pressure (foot model): :func:`bmclab_cycles`.
  BMClab's single-limb class trials BiomecII2018_gait_d/_n (CC BY 4.0; ``_d`` ends before its
  second heel strike, so only ``_n`` gives a cycle): one cycle each, knee
  angle from the femoral head, epicondyles and malleoli, moment by the same inverse dynamics
  (mass from the stance impulse), the contralateral foot's pressures modelled half a cycle
  later (see :func:`kneectl.datasets.gait_input.load_bmclab_limb_cycle`).
  These build the default table shipped with kneectl.
* Schwartz et al. 2008 speed curves (children, no licence: local use only): :func:`schwartz_cycles`.
* C3D trials with Plug-in-Gait outputs and gait events (gait-pig.c3d, C3D.ORG sample: no licence
  stated, local tables and validation only): one cycle per pair of consecutive foot strikes of
  each side, knee angle and moment from the file; the moment only for cycles whose stance is on
  a force plate (elsewhere Plug-in-Gait's moment lacks the ground reaction), no pressures (the
  feet leave the plates): :func:`c3d_cycles`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kneectl.datasets.gait_input import (
    DesiredMotion,
    load_bmclab_cycle,
    load_bmclab_limb_cycle,
    read_cortex_forces,
)
from kneectl.datasets.normative import (
    SCHWARTZ_LEG_LENGTH_M,
    NormativeCycle,
    load_bovi,
    load_schwartz,
)
from kneectl.errors import InputError
from kneectl.plant.model import AKPModel
from kneectl.plant.thigh import ThighTemplate
from kneectl.trajectory.build import SpeedModel, TrainingCycle
from kneectl.trajectory.foot_model import cycle_pressures
from kneectl.trajectory.table import Source

BOVI_FILE = "bovi2011-multitask-normative/bovi2011_mmc3.xls"
BOVI_SOURCE = Source(
    name="Bovi et al. 2011 (Gait & Posture 33:6-13), supplementary mmc3.xls",
    files=[BOVI_FILE], licence="none stated (Elsevier supplementary material): local use only",
    citation="Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M. Gait Posture 33 (2011) 6-13",
    cycles=[])
BMCLAB_LIMB_FILES = ("BiomecII2018_gait_d.txt", "BiomecII2018_gait_n.txt")
BMCLAB_SOURCE = Source(
    name="BMClab BMC repository, walk1/walk2 markers and force plates, and the single-limb "
         "class trial BiomecII2018_gait_n (landmarks and one force plate; BiomecII2018_gait_d "
         "ends before its second heel strike)",
    files=["bmclab-bmc-gait/walk1.trc", "bmclab-bmc-gait/walk1.forces",
           "bmclab-bmc-gait/walk2.trc", "bmclab-bmc-gait/walk2.forces"]
    + [f"bmclab-bmc-gait/{f}" for f in BMCLAB_LIMB_FILES],
    licence="CC BY 4.0 (Marcos Duarte / BMClab, https://github.com/BMClab/BMC)",
    citation="Duarte M. Notes on Scientific Computing for Biomechanics and Motor Control",
    cycles=[])
SCHWARTZ_FILE = "schwartz2008-speed-normative/Schwartz2008.xls"
SCHWARTZ_SOURCE = Source(
    name="Schwartz et al. 2008 (J Biomech 41:1639-1650), electronic addendum Schwartz.xls; "
         f"cadence from the dimensionless cadence with an assumed leg length of "
         f"{SCHWARTZ_LEG_LENGTH_M} m",
    files=[SCHWARTZ_FILE], licence="none stated (Elsevier supplementary material): local use only",
    citation="Schwartz MH, Rozumalski A, Trost JP. J Biomech 41 (2008) 1639-1650", cycles=[])
C3D_FILE = "c3d-org-gait-samples/gait-pig.c3d"
C3D_SOURCE = Source(
    name="C3D.ORG sample gait-pig.c3d (Vicon Plug-in-Gait angles and moments, EVENT group)",
    files=[C3D_FILE], licence="none stated (C3D.ORG public sample file): local use only",
    citation="C3D.ORG sample files, https://www.c3d.org", cycles=[])


def c3d_cycles(path: Path) -> list[TrainingCycle]:
    """Level-walking cycles of a Plug-in-Gait C3D trial, both sides (see the module docstring).

    Cadence (steps/min): 60 over the median interval between consecutive strikes of either
    foot. Samples where the file's angle is missing (NaN gaps) are dropped.
    """
    from kneectl.datasets.c3d import read_c3d_trial

    out = []
    for side in ("right", "left"):
        tr = read_c3d_trial(path, side)
        if tr.knee_angle_deg is None:
            raise InputError(f"{path}: no Plug-in-Gait knee angle for the {side} side")
        both = np.sort(np.concatenate((tr.strikes["left"], tr.strikes["right"])))
        if both.size < 2:
            raise InputError(f"{path}: fewer than two foot strikes in the trial")
        cadence = 60.0 / float(np.median(np.diff(both)))
        valid = tr.moment_reference_valid()
        st = tr.strikes[side]
        offs = (tr.data.event_times(side, "off") if tr.data is not None
                else np.empty(0))
        for t0, t1 in zip(st[:-1], st[1:], strict=True):
            sel = (tr.t >= t0) & (tr.t < t1)
            ok = sel & np.isfinite(tr.knee_angle_deg)
            if ok.sum() < 10:
                continue
            cyc = (tr.t[ok] - t0) / (t1 - t0)
            moment = None
            if (tr.knee_moment_nm_per_kg is not None and valid[ok].all()
                    and np.isfinite(tr.knee_moment_nm_per_kg[ok]).all()):
                moment = tr.knee_moment_nm_per_kg[ok]
            off = offs[(offs > t0) & (offs < t1)]  # the file's Foot Off event of this stride
            out.append(TrainingCycle(f"{path.name}:{side}:{t0:.2f}-{t1:.2f}s", "CTW", cadence,
                                     cyc, tr.knee_angle_deg[ok], moment, None,
                                     float((off[0] - t0) / (t1 - t0)) if off.size else None))
    return out


def _normative_training(curves: list[NormativeCycle]) -> list[TrainingCycle]:
    out = []
    for c in curves:
        p = cycle_pressures(c.cycle, c.grf_vertical_bw, c.foot_off_fraction,
                            c.contralateral_strike_fraction)
        out.append(TrainingCycle(c.label, c.portion, c.cadence_steps_per_min, c.cycle,
                                 c.knee_angle_deg, c.knee_moment_nm_per_kg, p))
    return out


def bovi_cycles(data_dir: Path) -> list[TrainingCycle]:
    return _normative_training(load_bovi(data_dir / BOVI_FILE))


def schwartz_cycles(data_dir: Path,
                    leg_length_m: float = SCHWARTZ_LEG_LENGTH_M) -> list[TrainingCycle]:
    """Schwartz et al. 2008, five speeds; cadence from the dimensionless cadence and an assumed
    leg length (see :data:`kneectl.datasets.normative.SCHWARTZ_LEG_LENGTH_M`)."""
    return _normative_training(load_schwartz(data_dir / SCHWARTZ_FILE, leg_length_m))


@dataclass(frozen=True)
class _BmclabCycle:
    label: str
    motion: DesiredMotion
    body_mass_kg: float
    foot_off_fraction: float


def _bmclab_motions(d: Path) -> list[_BmclabCycle]:
    """The BMClab cycles the default table and the thigh template are built from: each leg of
    walk1/walk2 with two plate contacts, and the single-limb class trials with a whole cycle
    (``_d`` ends before its second heel strike)."""
    out = []
    for trial in ("walk1", "walk2"):
        for side in ("R", "L"):
            try:
                m = load_bmclab_cycle(d / f"{trial}.trc", d / f"{trial}.forces", side=side,
                                      h_s=0.005, lookahead_s=0.0)
            except InputError:
                continue
            n = m.n_cycle
            # body mass: over a whole stride the mean vertical ground reaction equals body
            # weight; the plates see both feet over the cycle (checked: >= 99 % of its frames)
            mass = _trial_mass_kg(d / f"{trial}.forces", float(m.t[0]), float(m.t[n]))
            cyc = (m.t[: n + 1] - m.t[0]) / m.period_s
            foot_off = float(cyc[np.flatnonzero(m.inputs[: n + 1, 4] > 0)[-1]])
            out.append(_BmclabCycle(f"bmclab:{trial}:{side}", m, mass, foot_off))
    for name in BMCLAB_LIMB_FILES:
        f = d / name
        if not f.exists():
            continue
        try:
            lc = load_bmclab_limb_cycle(f)
        except InputError:
            continue  # _d ends before its second heel strike: no complete cycle
        out.append(_BmclabCycle(f"bmclab:{f.stem}:limb", lc.motion, lc.body_mass_kg,
                                lc.foot_off_fraction))
    return out


def bmclab_cycles(data_dir: Path) -> list[TrainingCycle]:
    """Training cycles of the BMClab trials (see :func:`_bmclab_motions`)."""
    model = AKPModel()
    out = []
    for bc in _bmclab_motions(data_dir / "bmclab-bmc-gait"):
        m = bc.motion
        n = m.n_cycle
        u1, _ = model.inverse_dynamics(m.phi_s, m.phi_t, m.dphi_s, m.dphi_t, m.ddphi_s,
                                       m.ddphi_t, m.inputs)
        cyc = (m.t[: n + 1] - m.t[0]) / m.period_s
        fz = m.inputs[: n + 1, 3]
        cop = m.cop_foot_fraction[: n + 1] if m.cop_foot_fraction is not None else None
        # the contralateral foot repeats the curves half a cycle later (for the single-limb
        # trials a model: symmetric gait)
        p = cycle_pressures(cyc, fz / (bc.body_mass_kg * 9.81), bc.foot_off_fraction, 0.5, cop)
        knee = np.degrees(m.phi_t[: n + 1] - m.phi_s[: n + 1])
        # toe-off: the first frame without contact after the strike (bc.foot_off_fraction is
        # the last contact frame, which for walk1/walk2 is the next strike's: 1.0)
        free = np.flatnonzero(m.inputs[: n + 1, 4] == 0)
        out.append(TrainingCycle(bc.label, "CTW", 120.0 / m.period_s, cyc, knee,
                                 u1[: n + 1] / bc.body_mass_kg, p,
                                 float(cyc[free[0]]) if free.size else None))
    return out


def _trial_mass_kg(forces: Path, t0: float, t1: float) -> float:
    """Body mass (kg) from the mean total vertical force of all plates over [t0, t1)."""
    rate, data, cols = read_cortex_forces(forces)
    t = (data[:, 0] - 1) / rate
    fy = np.sum([data[:, cols.index(c)] for c in cols if c.startswith("FY")], axis=0)
    sel = (t >= t0) & (t < t1)
    if float(np.mean(fy[sel] > 20.0)) < 0.99:
        raise InputError(f"{forces}: the plates do not cover the cycle {t0:.3f}-{t1:.3f} s "
                         "(cannot estimate the body mass)")
    return float(np.mean(fy[sel])) / 9.81


def bmclab_thigh_template(data_dir: Path, harmonics: int = 6, created_by: str = "kneectl",
                          ) -> ThighTemplate:
    """The walking-leg simulation's thigh template from the BMClab cycles of the default table.

    Each cycle's thigh angle phi_T (rad, hip joint to knee from the downward vertical) is
    resampled on 200 points of the cycle, the cycles are averaged, and a Fourier series of
    ``harmonics`` harmonics is fitted by least squares (numpy).
    """
    d = data_dir / "bmclab-bmc-gait"
    cycles = _bmclab_motions(d)
    if not cycles:
        raise InputError(f"{d}: no BMClab cycle to build the thigh template from")
    grid = np.arange(200) / 200.0
    rows = [np.interp(grid, np.linspace(0.0, 1.0, bc.motion.n_cycle + 1),
                      bc.motion.phi_t[: bc.motion.n_cycle + 1]) for bc in cycles]
    labels = [bc.label for bc in cycles]
    y = np.mean(rows, axis=0)
    cols = [np.ones_like(grid)]
    for h in range(1, harmonics + 1):
        cols += [np.cos(2 * np.pi * h * grid), np.sin(2 * np.pi * h * grid)]
    a = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    rmse = float(np.sqrt(np.mean((a @ coef - y) ** 2)))
    return ThighTemplate(
        format="kneectl-thigh-template", version=1, created_by=created_by,
        source=BMCLAB_SOURCE.name + "; thigh = hip joint (GTR marker, or femoral head) to knee",
        licence=BMCLAB_SOURCE.licence, cycles=labels, a0_rad=float(coef[0]),
        cos_rad=[float(v) for v in coef[1::2]], sin_rad=[float(v) for v in coef[2::2]],
        fit_rmse_rad=rmse)


# WBDS cadence-speed table (CC BY 4.0) -------------------------------------------------------
WBDS_FILE = "wbds-cadence-speed/H2A_stats_input_51subs.csv"
WBDS_CITATION = ("Fukuchi CA, Fukuchi RK, Duarte M. PeerJ 6:e4640 (2018), "
                 "doi:10.7717/peerj.4640; table H2A_stats_input_51subs.csv of BMClab/datasets "
                 "(CC BY 4.0)")


@dataclass(frozen=True)
class WbdsCadence:
    """The WBDS treadmill cadences: per speed level V1-V6 (40-115 % of the comfortable speed)
    the mean cadence (steps/min) of the 51 adults, and their mean leg length (m)."""

    levels: tuple[str, ...]
    cadence_steps_per_min: tuple[float, ...]
    leg_length_m: float
    n_subjects: int


def load_wbds(data_dir: Path) -> WbdsCadence:
    import csv

    p = data_dir / WBDS_FILE
    try:
        rows = list(csv.DictReader(p.open(newline="")))
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        by: dict[str, list[float]] = {}
        legs: dict[str, float] = {}
        for r in rows:
            by.setdefault(r["SpeedCat"], []).append(float(r["Cadence"]))
            legs[r["Subject"]] = float(r["LegLength"])
    except (KeyError, ValueError) as exc:
        raise InputError(f"{p}: column or value not readable ({exc})") from None
    levels = tuple(sorted(by))
    return WbdsCadence(levels, tuple(float(np.mean(by[k])) for k in levels),
                       float(np.mean(list(legs.values()))), len(legs))


# the modelled cadences of the extended default table: WBDS's mean cadences at its speed levels
# within the range, and the range's ends
MODELLED_RANGE_STEPS_PER_MIN = (84.0, 126.0)


def wbds_model_cadences(wbds: WbdsCadence, measured: tuple[float, float]) -> list[float]:
    """WBDS's speed-level mean cadences inside the modelled range but outside the measured
    cadences' span, and the range's ends (steps/min, rounded to 0.1)."""
    lo, hi = MODELLED_RANGE_STEPS_PER_MIN
    out = {lo, hi}
    out |= {round(c, 1) for c in wbds.cadence_steps_per_min
            if lo < c < hi and not measured[0] - 3.0 <= c <= measured[1] + 3.0}
    return sorted(c for c in out if not measured[0] <= c <= measured[1])


SPEED_MODEL_CITATIONS = {
    "schwartz": "Schwartz MH, Rozumalski A, Trost JP. The effect of walking speed on the gait of "
                "typically developing children. J Biomech 41 (2008) 1639-1650 (speed-stratified "
                "means of the electronic addendum; per-point slopes computed by kneectl)",
    "bovi": "Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M. A multiple-task gait analysis "
            "approach. Gait Posture 33 (2011) 6-13 (speed-stratified means of mmc3.xls; "
            "per-point slopes computed by kneectl)",
}


def speed_model(data_dir: Path, name: str = "schwartz",
                adult_leg_length_m: float | None = None) -> SpeedModel:
    """The per-point speed model from the level-walking means of Schwartz et al. 2008 (five
    speeds; dimensionless cadence from the workbook, i.e. independent of the assumed leg
    length) or Bovi et al. 2011 (five speeds x two age groups; dimensionless cadence with
    ``adult_leg_length_m``, default the WBDS adults' mean)."""
    from kneectl.trajectory.build import dimensionless_cadence, fit_speed_model

    if name == "schwartz":
        cs = schwartz_cycles(data_dir)
        x = [dimensionless_cadence(c.cadence_steps_per_min, SCHWARTZ_LEG_LENGTH_M) for c in cs]
    elif name == "bovi":
        cs = [c for c in bovi_cycles(data_dir) if c.portion == "CTW"]
        leg = adult_leg_length_m or load_wbds(data_dir).leg_length_m
        x = [dimensionless_cadence(c.cadence_steps_per_min, leg) for c in cs]
    else:
        raise InputError(f"unknown speed model '{name}' (known: schwartz, bovi)")
    return fit_speed_model(cs, x, name, SPEED_MODEL_CITATIONS[name])


# biomechZoo sample study (MIT) ------------------------------------------------------------
BIOMECHZOO_DIR = "biomechzoo-turning-gait"
BIOMECHZOO_CITATION = ("Dixon PC et al. biomechZoo. Comput Methods Programs Biomed 140 (2017) "
                       "1-10; sample study C3D files, MIT licence (McGill MOTION Lab)")


def biomechzoo_cycles(data_dir: Path, conditions: tuple[str, ...] = ("Straight",),
                      ) -> list[TrainingCycle]:
    """The complete gait cycles of the biomechZoo trials of ``conditions`` ("Straight",
    "Turn"; children, Plug-in-Gait knee angle; both sides), in session order: by subject, then
    by the trial's number (each subject's Straight trial was recorded before its Turn trial).
    Moments are left out (None): the files label them N·mm and the per-kilogram scaling was
    not checked."""
    for cond in conditions:
        if cond not in ("Straight", "Turn"):
            raise ValueError(f"biomechzoo_cycles: unknown condition '{cond}' (Straight, Turn)")
    files = [f for cond in conditions
             for f in (data_dir / BIOMECHZOO_DIR).glob(f"{cond}_*.c3d")]
    out = []
    for f in sorted(files, key=lambda f: f.stem.split("_", 1)[1]):
        out += [dataclasses.replace(c, knee_moment_nm_per_kg=None) for c in c3d_cycles(f)]
    return out


def c3d_standing_knee_deg(path: Path, side: str) -> float:
    """Mean Plug-in-Gait knee flexion (deg) of a quiet-standing (Static) C3D trial."""
    import ezc3d

    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:
        raise InputError(f"{path}: cannot read C3D ({str(exc).splitlines()[0]})") from None
    labels = [str(s).split(":")[-1] for s in c["parameters"]["POINT"]["LABELS"]["value"]]
    name = ("R" if side == "right" else "L") + "KneeAngles"
    if name not in labels:
        raise InputError(f"{path}: no {name}")
    a = np.asarray(c["data"]["points"][0, labels.index(name), :], float)
    if not np.isfinite(a).any():
        raise InputError(f"{path}: {name} has no finite sample")
    return float(np.nanmean(a))


def subject_of(label: str) -> str:
    """The person a cycle comes from (folds leave whole subjects out): BMClab walk1 and walk2
    are one pilot subject's trials (counted as one subject: the files do not say otherwise);
    biomechZoo by its subject code; gait-pig and every other file by its file."""
    if label.startswith("bmclab:walk"):
        return "bmclab:pilot"
    if label.startswith("bmclab:"):
        return label.rsplit(":", 1)[0]
    f = label.split(":")[0]
    if f.startswith(("Straight_", "Turn_", "Static_")):
        return f.split("_", 1)[1][:6]
    return f
