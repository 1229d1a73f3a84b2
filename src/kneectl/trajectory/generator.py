"""The Trajectory Generator at run time (patent FIG. 18, blocks 400-408).

Streaming, O(1) per frame: from the PRM's portion, the prosthetic side's heel strikes and the
cadence (Eq. 5, steps/min), it locates the frame in the prosthetic leg's gait cycle - the time
since its last heel strike over the stride time expected at that cadence (120 / cadence s) -
hence the phase (1 of ``n_phases``) and the time within it, and evaluates the lookup table for
the knee angle (deg) and moment (N·m/kg; N·m given the body mass).

The batch form :func:`generate_batch` loops over :meth:`TrajectoryGenerator.step`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from kneectl.recognition.portion import Portion
from kneectl.trajectory.table import NO_GAIT_EVENT, PHASE_OVERRUN, CompiledTable

PORTION_NAMES = tuple(p.name for p in Portion)


class TGOutput(NamedTuple):
    """One frame of the TG: knee angle (deg), moment (N·m/kg), phase index, table flags."""

    knee_angle_deg: float
    knee_moment_nm_per_kg: float
    phase: int
    cycle_fraction: float
    flags: int


class TrajectoryGenerator:
    """Streaming TG.

    Parameters
    ----------
    table : CompiledTable
    sampling_rate_hz : float
    prosthetic_side : {"left", "right"}
        Which foot's pressures are ipsilateral.
    mode : {"time", "static", "linear"}
        Time-dependent equations, static characteristics, or the FIG. 20-21 linear variant
        (static characteristics per binary pressure code); without pressures or fits these fall
        back to the time equations, flagged.
    """

    __slots__ = ("table", "fs", "mode", "ipsi", "contra", "_since", "n_phases")

    def __init__(self, table: CompiledTable, sampling_rate_hz: float,
                 prosthetic_side: str = "right", mode: str = "time") -> None:
        if mode not in ("time", "static", "linear"):
            raise ValueError(f"mode must be 'time', 'static' or 'linear', got '{mode}'")
        self.table = table
        self.fs = float(sampling_rate_hz)
        self.mode = mode
        self.n_phases = table.n_phases
        self.ipsi = (2, 3) if prosthetic_side == "right" else (0, 1)
        self.contra = (0, 1) if prosthetic_side == "right" else (2, 3)
        self.reset()

    def reset(self) -> None:
        self._since = -1  # frames since the last prosthetic heel strike (-1: none yet)

    def step(self, portion: int, heel_strike_prosthetic: bool, cadence_steps_per_min: float,
             pressures: tuple[float, float, float, float] | None = None) -> TGOutput:
        if heel_strike_prosthetic:
            self._since = 0
        elif self._since >= 0:
            self._since += 1
        flags = 0
        if self._since < 0:
            frac = 0.0
            flags |= NO_GAIT_EVENT
        else:
            cad = cadence_steps_per_min
            stride_frames = 120.0 * self.fs / cad if cad == cad and cad > 0 else math.inf
            frac = self._since / stride_frames
            if frac >= 1.0:
                frac = 1.0 - 1e-9
                flags |= PHASE_OVERRUN
        pos = frac * self.n_phases
        phase = int(pos)
        tau = pos - phase
        p = None
        if pressures is not None:
            i, c = self.ipsi, self.contra
            p = (pressures[i[0]], pressures[i[1]], pressures[c[0]], pressures[c[1]])
        a, m, f = self.table.evaluate(PORTION_NAMES[portion], phase, tau,
                                      cadence_steps_per_min, p, self.mode)
        return TGOutput(a, m, phase, frac, flags | f)


def generate_batch(table: CompiledTable, sampling_rate_hz: float, portion: np.ndarray,
                   heel_strike_prosthetic: np.ndarray, cadence: np.ndarray,
                   pressures: np.ndarray | None = None, prosthetic_side: str = "right",
                   mode: str = "time") -> dict[str, np.ndarray]:
    """The TG over whole arrays (a loop over :meth:`TrajectoryGenerator.step`)."""
    tg = TrajectoryGenerator(table, sampling_rate_hz, prosthetic_side, mode)
    n = portion.shape[0]
    out: dict[str, np.ndarray] = {
           "knee_angle_deg": np.empty(n), "knee_moment_nm_per_kg": np.empty(n),
           "phase": np.empty(n, dtype=np.int16), "cycle_fraction": np.empty(n),
           "flags": np.empty(n, dtype=np.int32)}
    por = portion.tolist()
    hs = heel_strike_prosthetic.tolist()
    cad = cadence.tolist()
    pr = pressures.tolist() if pressures is not None else None
    for k in range(n):
        o = tg.step(por[k], hs[k], cad[k], None if pr is None else pr[k])
        out["knee_angle_deg"][k] = o.knee_angle_deg
        out["knee_moment_nm_per_kg"][k] = o.knee_moment_nm_per_kg
        out["phase"][k] = o.phase
        out["cycle_fraction"][k] = o.cycle_fraction
        out["flags"][k] = o.flags
    return out
