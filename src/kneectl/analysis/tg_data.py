"""Training and test data for the Trajectory Generator from the recordings in ../shared/data.

* Bovi et al. 2011 normative curves (no licence: used for validation and local tables only, never
  shipped): :func:`bovi_cycles`.
* BMClab walk1/walk2 (CC BY 4.0): one cycle per leg with two contacts on the plates; knee angle
  from markers (flexion = phi_T - phi_S), knee moment by inverse dynamics of the prosthesis model
  (Table 1 body; N·m divided by the body mass estimated from the plates), localized pressures
  from the plates' vertical force and centre of pressure (foot model): :func:`bmclab_cycles`.
  These build the default table shipped with kneectl.
* C3D trials with Plug-in-Gait outputs and gait events (gait-pig.c3d): :func:`read_c3d_trial`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.analysis.gait_input import load_bmclab_cycle
from kneectl.analysis.normative import load_bovi
from kneectl.errors import InputError
from kneectl.plant.model import AKPModel
from kneectl.trajectory.build import TrainingCycle
from kneectl.trajectory.foot_model import cycle_pressures
from kneectl.trajectory.table import Source

BOVI_FILE = "bovi2011-multitask-normative/bovi2011_mmc3.xls"
BOVI_SOURCE = Source(
    name="Bovi et al. 2011 (Gait & Posture 33:6-13), supplementary mmc3.xls",
    files=[BOVI_FILE], licence="none stated (Elsevier supplementary material): local use only",
    citation="Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M. Gait Posture 33 (2011) 6-13",
    cycles=[])
BMCLAB_SOURCE = Source(
    name="BMClab BMC repository, walk1/walk2 markers and force plates",
    files=["bmclab-bmc-gait/walk1.trc", "bmclab-bmc-gait/walk1.forces",
           "bmclab-bmc-gait/walk2.trc", "bmclab-bmc-gait/walk2.forces"],
    licence="CC BY 4.0 (Marcos Duarte / BMClab, https://github.com/BMClab/BMC)",
    citation="Duarte M. Notes on Scientific Computing for Biomechanics and Motor Control",
    cycles=[])


def bovi_cycles(data_dir: Path) -> list[TrainingCycle]:
    out = []
    for c in load_bovi(data_dir / BOVI_FILE):
        p = cycle_pressures(c.cycle, c.grf_vertical_bw, c.foot_off_fraction,
                            c.contralateral_strike_fraction)
        out.append(TrainingCycle(c.label, c.portion, c.cadence_steps_per_min, c.cycle,
                                 c.knee_angle_deg, c.knee_moment_nm_per_kg, p))
    return out


def bmclab_cycles(data_dir: Path) -> list[TrainingCycle]:
    """Cycles of the BMClab trials (each leg with two plate contacts)."""
    d = data_dir / "bmclab-bmc-gait"
    model = AKPModel()
    out = []
    for trial in ("walk1", "walk2"):
        for side in ("R", "L"):
            try:
                m = load_bmclab_cycle(d / f"{trial}.trc", d / f"{trial}.forces", side=side,
                                      h_s=0.005, lookahead_s=0.0)
            except InputError:
                continue
            n = m.n_cycle
            u1, _ = model.inverse_dynamics(m.phi_s, m.phi_t, m.dphi_s, m.dphi_t, m.ddphi_s,
                                           m.ddphi_t, m.inputs)
            cyc = (m.t[: n + 1] - m.t[0]) / m.period_s
            stance = m.inputs[: n + 1, 4]
            fz = m.inputs[: n + 1, 3]
            # body mass: over a whole stride the mean vertical ground reaction equals body
            # weight; the plates see both feet over the cycle (checked: >= 99 % of its frames)
            mass = _trial_mass_kg(d / f"{trial}.forces", float(m.t[0]), float(m.t[n]))
            mid = np.flatnonzero(stance > 0)
            foot_off = float(cyc[mid[-1]])
            cop = m.cop_foot_fraction[: n + 1] if m.cop_foot_fraction is not None else None
            p = cycle_pressures(cyc, fz / (mass * 9.81), foot_off, 0.5, cop)
            knee = np.degrees(m.phi_t[: n + 1] - m.phi_s[: n + 1])
            cadence = 120.0 / m.period_s
            out.append(TrainingCycle(f"bmclab:{trial}:{side}", "CTW", cadence, cyc, knee,
                                     u1[: n + 1] / mass, p))
    return out


def _trial_mass_kg(forces: Path, t0: float, t1: float) -> float:
    """Body mass (kg) from the mean total vertical force of all plates over [t0, t1)."""
    from kneectl.analysis.gait_input import _read_forces

    rate, data, cols = _read_forces(forces)
    t = (data[:, 0] - 1) / rate
    fy = np.sum([data[:, cols.index(c)] for c in cols if c.startswith("FY")], axis=0)
    sel = (t >= t0) & (t < t1)
    if float(np.mean(fy[sel] > 20.0)) < 0.99:
        raise InputError(f"{forces}: the plates do not cover the cycle {t0:.3f}-{t1:.3f} s "
                         "(cannot estimate the body mass)")
    return float(np.mean(fy[sel])) / 9.81


@dataclass(frozen=True)
class C3DTrial:
    path: Path
    side: str
    t: np.ndarray                  # s, frame / point rate (the clock of the EVENT times)
    rate_hz: float
    knee_angle_deg: np.ndarray | None
    knee_moment_nm_per_kg: np.ndarray | None
    strikes: dict[str, np.ndarray]  # "left"/"right" -> strike times (s)
    strike_source: str = "EVENT group"


def _plate_strikes(c: Any, labels: list[str], pts: np.ndarray, rate: float,
                   first: int) -> dict[str, list[float]]:
    """Foot strikes from force-plate contacts: onsets of |Fz| > 20 N after >= 0.1 s unloaded,
    the foot being the one whose ankle marker is nearest the contact's centre of pressure."""
    out: dict[str, list[float]] = {"left": [], "right": []}
    arate = float(c["parameters"]["ANALOG"]["RATE"]["value"][0])

    def ankle(prefix: str) -> int | None:
        for name in ("ANK", "HEE"):
            for i, lab in enumerate(labels):
                if lab.split(":")[-1] == prefix + name:
                    return i
        return None

    ia = {"right": ankle("R"), "left": ankle("L")}
    for plate in c["data"].get("platform", []):
        fz = np.abs(np.asarray(plate["force"])[2])
        cop = np.asarray(plate["center_of_pressure"])
        on = fz > 20.0
        gap = int(0.1 * arate)
        for k in np.flatnonzero(on[1:] & ~on[:-1]) + 1:
            if k >= gap and on[k - gap:k].any():
                continue
            end = k + int(np.argmax(~on[k:])) if (~on[k:]).any() else on.size - 1
            mid = (k + end) // 2
            frame = min(max(int(round(mid / arate * rate)) - first, 0), pts.shape[2] - 1)
            dist = {s: (np.hypot(*(pts[:2, i, frame] - cop[:2, mid])) if i is not None
                        else np.inf) for s, i in ia.items()}
            if np.isfinite(min(dist.values())):
                out[min(dist, key=lambda s: dist[s])].append(k / arate)
    return out


def read_c3d_trial(path: str | Path, side: str = "right", events: str = "auto") -> C3DTrial:
    """A C3D trial's knee angle/moment (Plug-in-Gait outputs, if any) and foot strikes.

    ``events``: ``"event"`` the EVENT group, ``"plates"`` force-plate contacts, ``"auto"`` the
    EVENT group when it has strikes of ``side``, else the plates.
    """
    try:
        import ezc3d
    except ImportError:  # pragma: no cover
        raise InputError(f"{path}: reading C3D needs 'ezc3d'") from None
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        c = ezc3d.c3d(str(p), extract_forceplat_data=True)
    except Exception as exc:
        raise InputError(f"{p}: cannot read C3D ({str(exc).splitlines()[0]})") from None
    par = c["parameters"]
    rate = float(par["POINT"]["RATE"]["value"][0])
    first = int(c["header"]["points"]["first_frame"])
    pts = c["data"]["points"]
    n = pts.shape[2]
    t = (first + np.arange(n)) / rate
    labels = [str(s) for s in par["POINT"]["LABELS"]["value"]]
    prefix = "R" if side == "right" else "L"

    def find(name: str) -> int | None:
        for i, lab in enumerate(labels):
            if lab.split(":")[-1] == f"{prefix}{name}":
                return i
        return None

    ia, im = find("KneeAngles"), find("KneeMoment")
    angle = pts[0, ia, :].astype(float) if ia is not None else None
    moment = pts[0, im, :].astype(float) / 1000.0 if im is not None else None  # N·mm/kg
    strikes: dict[str, list[float]] = {"left": [], "right": []}
    source = "EVENT group"
    if "EVENT" in par and events != "plates":
        ev = par["EVENT"]
        times = np.asarray(ev["TIMES"]["value"], float)
        times = times[1] if times.ndim == 2 else times
        for ctx, lab, tm in zip(ev["CONTEXTS"]["value"], ev["LABELS"]["value"], times,
                                strict=False):
            if str(lab).strip().lower() == "foot strike":
                strikes[str(ctx).strip().lower()].append(float(tm))
    if not strikes[side] and events != "event":
        strikes = _plate_strikes(c, labels, pts, rate, first)
        source = "force-plate contacts"
    if not strikes[side]:
        raise InputError(f"{p}: no '{side}' foot strikes (EVENT group or force plates)")
    return C3DTrial(p, side, t, rate, angle, moment,
                    {k: np.sort(np.asarray(v)) for k, v in strikes.items()}, source)
