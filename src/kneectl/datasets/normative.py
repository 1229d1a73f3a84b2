"""Readers for the normative gait curves in ``../shared/data`` (Bovi et al. 2011; Schwartz et
al. 2008, see :func:`load_schwartz`).

``bovi2011_mmc3.xls``: mean ± SD over the gait cycle (101 points) per task, for two age groups.
Curve sheets hold blocks of 101 rows per variable; columns 2-28 are 9 tasks x (-SD, mean, +SD)
for the first age group, 29-55 the same for the second. The Parameters sheet lists "Young" before
"Adult", so the first block is read as Young (not verified, see the data's SOURCE.md).
Units: knee angle in degrees (flexion positive), knee moment in N·m/kg (extension positive).
The GRF sheet's labels are shifted: the block labelled "Medio/Lateral" peaks at 1.1-1.2 with the
double hump of the vertical force, the one labelled "Vertical" stays within +-0.05; and despite
the "% Body Weight" header the values are fractions of body weight. kneectl reads the block
labelled "Medio/Lateral" as the vertical GRF in body weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.errors import InputError

BOVI_TASKS = ("Natural", "XS", "S", "M", "L", "Toe", "Heel", "Ascending", "Descending")
BOVI_GROUPS = ("young", "adult")
# Level walking and the step tasks; toe- and heel-walking are not portions of the patent.
TASK_PORTION = {"Natural": "CTW", "XS": "CTW", "S": "CTW", "M": "CTW", "L": "CTW",
                "Ascending": "CGU", "Descending": "CGD"}


@dataclass(frozen=True)
class NormativeCycle:
    """One task's mean curves over a gait cycle (fraction 0..1, 101 points)."""

    source: str
    group: str
    task: str
    portion: str
    cadence_steps_per_min: float
    cycle: np.ndarray
    knee_angle_deg: np.ndarray
    knee_angle_sd_deg: np.ndarray
    knee_moment_nm_per_kg: np.ndarray
    knee_moment_sd_nm_per_kg: np.ndarray
    grf_vertical_bw: np.ndarray
    foot_off_fraction: float
    contralateral_strike_fraction: float

    @property
    def label(self) -> str:
        return f"{self.source}:{self.group}:{self.task}"


def _sheets(path: Path, *names: str) -> list[Any]:
    """The named sheets of an .xls workbook (xlrd); a one-line InputError naming the file and
    the sheet when the file or a sheet cannot be read."""
    import xlrd

    try:
        book = xlrd.open_workbook(str(path))
    except (OSError, xlrd.XLRDError) as exc:
        raise InputError(f"{path}: cannot read the workbook ({exc})") from None
    out = []
    for name in names:
        try:
            out.append(book.sheet_by_name(name))
        except xlrd.XLRDError:
            raise InputError(f"{path}: no sheet '{name}'") from None
    return out


def _block(sheet: Any, name: str) -> int:
    for r in range(sheet.nrows):
        if str(sheet.cell_value(r, 0)).strip() == name:
            return r
    raise InputError(f"sheet '{sheet.name}': no variable '{name}'")


def _curve(sheet: Any, row0: int, group: int, task: int) -> tuple[np.ndarray, np.ndarray]:
    col = 2 + 27 * group + 3 * task
    lo = np.array([sheet.cell_value(row0 + i, col) for i in range(101)], dtype=np.float64)
    mean = np.array([sheet.cell_value(row0 + i, col + 1) for i in range(101)], dtype=np.float64)
    return mean, np.asarray(mean - lo, dtype=np.float64)


def load_bovi(path: str | Path) -> list[NormativeCycle]:
    """Level-walking and step tasks of Bovi et al. 2011, both age groups."""
    p = Path(path)
    rot, mom, grf, events, params = _sheets(p, "Joint Rotations", "Joint Moments",
                                            "Ground Reaction Forces", "Cycle Events",
                                            "Parameters")
    knee_r = _block(rot, "Knee Flex/Extension")
    knee_m = _block(mom, "Knee Ext/Flexion")
    vert = _block(grf, "Medio/Lateral")  # mislabelled: it is the vertical force (see above)
    cad_row = next(r for r in range(params.nrows)
                   if str(params.cell_value(r, 0)).startswith("Cadence"))
    ev_rows = {str(events.cell_value(r, 0))[:30]: r for r in range(2, events.nrows)}
    strike_row = next(r for k, r in ev_rows.items() if "strike" in k.lower())
    foot_off_row = next(r for k, r in ev_rows.items() if k.lower().startswith("ipsilateral"))
    cycle = np.array([rot.cell_value(knee_r + i, 1) for i in range(101)], float)
    out = []
    for g, group in enumerate(BOVI_GROUPS):
        for t, task in enumerate(BOVI_TASKS):
            if task not in TASK_PORTION:
                continue
            cad = float(params.cell_value(cad_row + t, 3 + 8 * g))
            ang, ang_sd = _curve(rot, knee_r, g, t)
            m, m_sd = _curve(mom, knee_m, g, t)
            fz, _ = _curve(grf, vert, g, t)
            ev_col = 1 + 18 * g + 2 * t
            off = float(events.cell_value(foot_off_row, ev_col)) / 100.0
            strike = float(events.cell_value(strike_row, ev_col)) / 100.0
            out.append(NormativeCycle("bovi2011", group, task, TASK_PORTION[task], cad, cycle,
                                      ang, ang_sd, m, m_sd, fz, off, strike))
    return out


# Schwartz et al. 2008 -------------------------------------------------------------------------
SCHWARTZ_SPEEDS = ("Very Slow", "Slow", "Free", "Fast", "Very Fast")
# Leg length (m) that turns the workbook's dimensionless cadence into steps/min. The workbook
# holds no anthropometrics; 0.74 m is the leg length (about 0.53 x stature) of a 10-year-old of
# about 1.40 m, the middle of the study's 4-17-year-olds. An assumption, stated in every use:
# the five speeds keep their ratios whatever the value, so a leave-one-speed-out on Schwartz
# alone does not depend on it; comparisons with other data sets do (cadence ~ L^-1/2).
SCHWARTZ_LEG_LENGTH_M = 0.74


def load_schwartz(path: str | Path, leg_length_m: float = SCHWARTZ_LEG_LENGTH_M,
                  ) -> list[NormativeCycle]:
    """The five walking speeds of Schwartz et al. 2008 (typically developing children).

    Sheets as described in the data's SOURCE.md: per variable 51 rows (0, 0.02, ... 1.00 of the
    cycle), columns 2-16 = 5 speeds x (-1 SD, mean, +1 SD). Knee angle: "Knee Flex/Extension"
    (deg, flexion positive); knee moment: the *first* block labelled "Knee Ext/Flexion" (the
    second, with the same label, changes little with speed and is read as the frontal-plane
    moment), N·m/kg, extension positive; vertical GRF in body weights (the "% Body Weight"
    header notwithstanding: stance values are 0.6-1.3). Cadence (steps/min) = the ANOVA sheet's
    dimensionless cadence (Hof: steps/s over sqrt(g / L)) x sqrt(g / ``leg_length_m``) x 60.
    """
    p = Path(path)
    if not leg_length_m > 0:
        raise InputError(f"{p}: leg length must be > 0 m, got {leg_length_m}")
    rot, mom, grf, events, anova = _sheets(p, "Joint Rotations", "Joint Moments",
                                           "Ground Reaction Forces", "Cycle Events", "ANOVA")
    knee_r = _block(rot, "Knee Flex/Extension")
    knee_m = _block(mom, "Knee Ext/Flexion")
    vert = _block(grf, "Vertical")
    r_cad = _block(anova, "Dimensionless Cadence")
    cadence_hat = {}
    for r in range(r_cad, r_cad + len(SCHWARTZ_SPEEDS)):
        cadence_hat[str(anova.cell_value(r, 1)).strip()] = float(anova.cell_value(r, 3))
    ev = {str(events.cell_value(r, 0)).split("[")[0].strip().lower(): r
          for r in range(2, events.nrows)}

    def curve(sheet: Any, row0: int, s: int) -> tuple[np.ndarray, np.ndarray]:
        col = 2 + 3 * s
        lo = np.array([sheet.cell_value(row0 + i, col) for i in range(51)], dtype=np.float64)
        mean = np.array([sheet.cell_value(row0 + i, col + 1) for i in range(51)],
                        dtype=np.float64)
        return mean, np.asarray(mean - lo, dtype=np.float64)

    cycle = np.array([rot.cell_value(knee_r + i, 1) for i in range(51)], dtype=np.float64)
    scale = np.sqrt(9.81 / leg_length_m) * 60.0
    out = []
    for s, speed in enumerate(SCHWARTZ_SPEEDS):
        if speed not in cadence_hat:
            raise InputError(f"{p}: sheet 'ANOVA': no dimensionless cadence for '{speed}'")
        ang, ang_sd = curve(rot, knee_r, s)
        m, m_sd = curve(mom, knee_m, s)
        fz, _ = curve(grf, vert, s)
        off = float(events.cell_value(ev["ipsilateral foot off"], 1 + 2 * s))
        strike = float(events.cell_value(ev["opposite foot contact"], 1 + 2 * s))
        out.append(NormativeCycle("schwartz2008", "children", speed, "CTW",
                                  cadence_hat[speed] * scale, cycle, ang, ang_sd, m, m_sd, fz,
                                  off, strike))
    return out


def bovi_thigh_at_strike(path: str | Path) -> list[tuple[str, str, float, float]]:
    """Bovi et al. 2011's thigh segment angle (``Thigh Flex/Extension``: from the laboratory's
    vertical, flexion positive, deg) at 0 % of the cycle, the foot strike: ``(group, task, mean,
    SD)`` for every task (:data:`BOVI_TASKS`) of both age groups."""
    (rot,) = _sheets(Path(path), "Joint Rotations")
    row = _block(rot, "Thigh Flex/Extension")
    out = []
    for g, group in enumerate(BOVI_GROUPS):
        for t, task in enumerate(BOVI_TASKS):
            mean, sd = _curve(rot, row, g, t)
            out.append((group, task, float(mean[0]), float(sd[0])))
    return out
