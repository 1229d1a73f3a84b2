"""The Trajectory Generator's lookup table (patent FIG. 19, Table 17, Equations 9-19).

Indexed by the state of the whole system chi = (portion, phase, speed). Each entry holds, for the
knee angle theta (deg, flexion positive) and moment m (N·m/kg, extension positive):

* **time-dependent equations** (Eq. 16-17 with f_r replaced by time): ``y = sum_i a_i tau^i``,
  tau = time within the phase as a fraction of the phase (0..1);
* **static characteristics** (Eq. 15-17): ``y = a_0 + sum_j sum_{i=1..n} a_{j,i} x_j^i`` with
  the four localized pressures x_j (ipsilateral = prosthetic heel and MP, then contralateral heel
  and MP), each set into [0, 1] for the entry by its range there (the patent's "relative value",
  which makes the table independent of body weight).

Phases: the gait cycle of the prosthetic leg (heel strike to heel strike) in ``n_phases`` equal
parts (25 by default, the granularity of the patent's Table 14). Speed: cadence in steps/min;
between two bins the outputs of both are interpolated linearly; outside the bins the nearest bin
is used and the output is flagged (never extrapolated here; a table whose inner CV chose an
extrapolating cadence line carries two extra bins, marked ``modelled``, see ``speed_fit``).

File format (JSON, human-readable): see ``docs/trajectory.md``; validated on load.
"""

from __future__ import annotations

import bisect
import enum
import json
import math
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, model_validator

from kneectl._config import StrictModel
from kneectl.errors import ConfigError
from kneectl.recognition.portion import Portion

FORMAT = "kneectl-tg-table"
VERSION = 1

class TGFlag(enum.IntFlag):
    """The Trajectory Generator's output flags (the bit mask ``TGOutput.flags``).

    ``TGFlag(output.flags)`` decodes a mask (``SPEED_CLAMPED|NO_CADENCE``). The generator's
    per-frame code combines the plain-int aliases below (``SPEED_CLAMPED = 1``, ...): an
    operation on an ``IntFlag`` member runs Python code (about a microsecond) where one on an
    int does not, and ``flags`` stays a plain ``int`` in every output.
    """

    SPEED_CLAMPED = 1
    FALLBACK_ENTRY = 2
    NO_CADENCE = 4
    PHASE_OVERRUN = 8
    STATIC_UNAVAILABLE = 16
    NO_GAIT_EVENT = 32
    STANCE_HELD = 64
    """The prosthetic foot still loaded at the end of the table's stance."""
    SWING_EARLY = 128
    """Toe-off before the end of the table's stance: swing started there."""
    CADENCE_REJECTED = 256
    """An implausible cadence estimate, replaced by the last plausible one."""
    STRIKE_FROM_CONTACT = 512
    """The cycle started at a contact onset without a detected strike."""
    KNEE_FLOORED = 1024
    """The table's angle was below its knee floor (no hyperextension): floored."""
    STRIKE_REJECTED = 2048
    """A heel strike while the foot was loaded since the last one: dropped."""
    CADENCE_LIMITED = 4096
    """The cadence changed more than a step allows: limited."""
    STRIKE_FROM_LOAD = 8192
    """The foot took weight during the swing: the cycle started there."""
    SWING_FROM_STANDING = 16384
    """A first step taken with the prosthesis from standing (no heel strike yet): the swing
    started at its toe-off, on the clock of the table's middle cadence."""


# plain-int aliases for the per-frame code (see TGFlag)
SPEED_CLAMPED = TGFlag.SPEED_CLAMPED.value
FALLBACK_ENTRY = TGFlag.FALLBACK_ENTRY.value
NO_CADENCE = TGFlag.NO_CADENCE.value
PHASE_OVERRUN = TGFlag.PHASE_OVERRUN.value
STATIC_UNAVAILABLE = TGFlag.STATIC_UNAVAILABLE.value
NO_GAIT_EVENT = TGFlag.NO_GAIT_EVENT.value
STANCE_HELD = TGFlag.STANCE_HELD.value
SWING_EARLY = TGFlag.SWING_EARLY.value
CADENCE_REJECTED = TGFlag.CADENCE_REJECTED.value
STRIKE_FROM_CONTACT = TGFlag.STRIKE_FROM_CONTACT.value
KNEE_FLOORED = TGFlag.KNEE_FLOORED.value
STRIKE_REJECTED = TGFlag.STRIKE_REJECTED.value
CADENCE_LIMITED = TGFlag.CADENCE_LIMITED.value
STRIKE_FROM_LOAD = TGFlag.STRIKE_FROM_LOAD.value
SWING_FROM_STANDING = TGFlag.SWING_FROM_STANDING.value

FLAG_NAMES = {int(f): str(f.name).lower() for f in TGFlag}


def flag_names(flags: int) -> str:
    """``"speed_clamped|no_cadence"`` for a mask (lower-case :class:`TGFlag` names, bit order)."""
    return "|".join(name for bit, name in FLAG_NAMES.items() if flags & bit)


class Source(StrictModel):
    name: str
    files: list[str]
    licence: str
    citation: str
    cycles: list[str]
    knee_offset_deg: float = 0.0  # added to its knee angles by ``--align-knee-zero``


class StaticFit(StrictModel):
    angle: list[float]
    moment: list[float]
    pmin: list[float] = Field(min_length=4, max_length=4)
    pmax: list[float] = Field(min_length=4, max_length=4)


class TimeFit(StrictModel):
    angle: list[float] = Field(min_length=1)
    moment: list[float] = Field(min_length=1)


class Entry(StrictModel):
    portion: str
    phase: int = Field(ge=0)
    speed_steps_per_min: float = Field(gt=0)
    time: TimeFit
    static: StaticFit | None = None
    n_samples: int = Field(ge=0)
    n_cycles: int = Field(ge=0)
    rmse_angle_deg: float
    rmse_moment_nm_per_kg: float
    static_rmse_angle_deg: float | None = None
    static_rmse_moment_nm_per_kg: float | None = None
    by_code: dict[str, StaticFit] | None = None
    """FIG. 20-21 linear variant: linear static characteristics per binary-formatted pressure
    code (bit j set when pressure j >= the table's ``binary_threshold_bw``; key = the code in
    decimal)."""
    fallback: str | None = None
    modelled: str | None = None
    """Set for an entry that no recording measured at its speed: how it was modelled (the
    speed model of the table's ``speed_model``); None for an entry fitted to measured cycles."""


class SpeedModelInfo(StrictModel):
    """How the modelled entries were made (see :mod:`kneectl.trajectory.build`)."""

    name: str
    citation: str
    measured_speed_steps_per_min: float = Field(gt=0)
    modelled_speeds_steps_per_min: list[float]
    leg_length_m: float = Field(gt=0)
    description: str


class SpeedFitInfo(StrictModel):
    """The cadence model the inner cross-validation chose for one portion and quantity
    (:func:`kneectl.trajectory.build.fit_speed_dimension`)."""

    portion: str
    quantity: Literal["angle", "moment"]
    chosen: str
    inner_folds: int = Field(ge=0)
    grouping: str
    """What an inner fold leaves out: 'subject' or 'speed bin' ('none': too few folds)."""
    scores: dict[str, float]
    """Every eligible candidate's inner-CV score (mean over the inner folds of the held-out
    group's RMSE; deg or N·m/kg)."""


class Fallback(StrictModel):
    portion: str
    phase: int | None = None  # None: same phase; an int: hold that phase (tau = 0)


class TableFile(StrictModel):
    format: Literal["kneectl-tg-table"]
    version: int
    created_by: str
    sources: list[Source]
    units: dict[str, str]
    n_phases: int = Field(ge=1)
    order_time: int = Field(ge=0)
    order_static: int = Field(ge=1)
    ridge: float = Field(ge=0)
    binary_threshold_bw: float = 0.02
    body_weight_normalization: str
    portion_fallbacks: dict[str, Fallback]
    entries: list[Entry] = Field(min_length=1)
    knee_floor_deg: float | None = None
    """The least knee angle (deg) the table commands, in its own zero: 0 = no hyperextension.
    None: no floor (tables written before the floor existed)."""
    speed_model: SpeedModelInfo | None = None
    speed_fit: list[SpeedFitInfo] | None = None
    """How the speed dimension was regressed (None: per-bin fits, no choice recorded)."""

    @model_validator(mode="after")
    def _check(self) -> TableFile:
        if self.version != VERSION:
            raise ValueError(f"table version {self.version} not supported (need {VERSION})")
        for i, e in enumerate(self.entries):
            if e.phase >= self.n_phases:
                raise ValueError(f"entries.{i}.phase {e.phase} >= n_phases {self.n_phases}")
            k_time = self.order_time + 1
            if len(e.time.angle) != k_time or len(e.time.moment) != k_time:
                raise ValueError(f"entries.{i}.time: need {self.order_time + 1} coefficients")
            if e.static is not None:
                k = 1 + 4 * self.order_static
                if len(e.static.angle) != k or len(e.static.moment) != k:
                    raise ValueError(f"entries.{i}.static: need {k} coefficients")
            for code, fit in (e.by_code or {}).items():
                if not code.isdigit() or not 0 <= int(code) < 16:
                    raise ValueError(f"entries.{i}.by_code: key '{code}' is not a 4-bit code")
                if len(fit.angle) != 5 or len(fit.moment) != 5:
                    raise ValueError(f"entries.{i}.by_code.{code}: need 5 coefficients")
        return self


def load_table(path: str | Path) -> TableFile:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read table ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{p}: not valid JSON ({exc})") from None
    try:
        return TableFile.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(x) for x in err["loc"]) or "<root>"
        raise ConfigError(f"{p}: field '{field}': {err['msg']}") from None


def table_json(table: TableFile) -> str:
    """The table's file content (JSON, one space of indent: readable and diff-able)."""
    data = table.model_dump()
    if data.get("speed_fit") is None:  # tables without a recorded choice keep their old form
        data.pop("speed_fit", None)
    return json.dumps(data, indent=1) + "\n"



def _horner(c: list[float], x: float) -> float:
    y = 0.0
    for a in reversed(c):
        y = y * x + a
    return y


# pmin, 1/span (0 where the span is 0: that input is constant in the entry), angle and moment
# coefficients, order
_Static = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...], int]


def _compile_static(st: StaticFit, order: int) -> _Static:
    spans = [hi - lo for lo, hi in zip(st.pmin, st.pmax, strict=True)]
    return (tuple(st.pmin), tuple(1.0 / d if d > 0 else 0.0 for d in spans),
            tuple(st.angle), tuple(st.moment), order)


def _portion(name: str) -> Portion:
    try:
        return Portion[name]
    except KeyError:
        raise ConfigError(f"unknown portion '{name}' (one of {', '.join(Portion.__members__)})"
                          ) from None


class CompiledTable:
    """A table ready for O(1) evaluation: per (portion, phase) the sorted speeds and the
    coefficient lists as plain Python floats."""

    def __init__(self, table: TableFile, knee_offset_deg: float = 0.0) -> None:
        """``knee_offset_deg``: the user's knee offset (deg, :mod:`kneectl.trajectory.knee_zero`),
        added to every angle after the table's floor: the table's zero moved to the user's."""
        self.table = table
        self.knee_offset_deg = float(knee_offset_deg)
        self.knee_floor_deg = (-math.inf if table.knee_floor_deg is None
                               else float(table.knee_floor_deg))
        self.n_phases = table.n_phases
        self.order_static = table.order_static
        # the file names portions; from here on they are Portion members (an IntEnum: the
        # PRM's integer portion code finds the same cells)
        cells: dict[tuple[Portion, int], list[Entry]] = {}
        for e in table.entries:
            cells.setdefault((_portion(e.portion), e.phase), []).append(e)
        self.cells: dict[tuple[Portion, int], tuple[list[float], list[Entry]]] = {}
        for key, es in cells.items():
            es.sort(key=lambda e: e.speed_steps_per_min)
            self.cells[key] = ([e.speed_steps_per_min for e in es], es)
        # in the order of their names (the last-resort cell is the first of them)
        self.portions = sorted({k[0] for k in self.cells}, key=lambda p: p.name)
        self.fallbacks: dict[Portion, tuple[Portion, int | None]] = {
            _portion(name): (_portion(fb.portion), fb.phase)
            for name, fb in table.portion_fallbacks.items()}
        self.binary_threshold = table.binary_threshold_bw
        # static fits as plain tuples for the hot path (pydantic attribute access per frame
        # costs more than the arithmetic): per entry id, its fit and, for the linear variant,
        # code -> fit (order 1)
        self._static: dict[int, _Static] = {
            id(e): _compile_static(e.static, table.order_static)
            for e in table.entries if e.static is not None}
        self._codes: dict[int, dict[int, _Static]] = {
            id(e): {int(k): _compile_static(v, 1) for k, v in e.by_code.items()}
            for e in table.entries if e.by_code}

    def resolve(self, portion: Portion, phase: int) -> tuple[Portion, int, float | None, int]:
        """(portion, phase, forced tau or None, flags) actually used for a requested cell."""
        if (portion, phase) in self.cells:
            return portion, phase, None, 0
        fb = self.fallbacks.get(portion)
        if fb is not None:
            fb_portion, fb_phase = fb
            ph = phase if fb_phase is None else fb_phase
            if (fb_portion, ph) in self.cells:
                return fb_portion, ph, (None if fb_phase is None else 0.0), FALLBACK_ENTRY
        if not isinstance(portion, int):  # checked off the hot path: a name would land here
            raise TypeError(f"portion must be a Portion (or its integer code), not {portion!r}")
        # last resort: the first portion of the table, same phase
        return self.portions[0], phase, None, FALLBACK_ENTRY

    def evaluate(self, portion: Portion, phase: int, tau: float, cadence: float,
                 pressures: tuple[float, float, float, float] | None = None,
                 mode: str = "time") -> tuple[float, float, int]:
        """(knee angle deg, knee moment N·m/kg, flags) for one frame: the table's angle,
        floored at its ``knee_floor_deg`` (flag ``knee_floored``), plus the user's offset.

        ``portion`` is a :class:`~kneectl.recognition.portion.Portion` (or the PRM's integer
        code of one, which is equal to it).
        """
        por, ph, forced_tau, flags = self.resolve(portion, phase)
        if forced_tau is not None:
            tau = forced_tau
        speeds, entries = self.cells[(por, ph)]
        if entries[0].fallback is not None or entries[-1].fallback is not None:
            flags |= FALLBACK_ENTRY
        if cadence != cadence:  # NaN: no cadence yet -> the middle bin
            flags |= NO_CADENCE
            cadence = speeds[len(speeds) // 2]
        if cadence <= speeds[0] or cadence >= speeds[-1] or len(speeds) == 1:
            if cadence < speeds[0] or cadence > speeds[-1]:
                flags |= SPEED_CLAMPED
            e = entries[0] if cadence <= speeds[0] else entries[-1]
            a, m, f = self._entry(e, tau, pressures, mode)
            if a < self.knee_floor_deg:
                a = self.knee_floor_deg
                f |= KNEE_FLOORED
            return a + self.knee_offset_deg, m, flags | f
        i = bisect.bisect_right(speeds, cadence)
        lo, hi = entries[i - 1], entries[i]
        w = (cadence - speeds[i - 1]) / (speeds[i] - speeds[i - 1])
        a0, m0, f0 = self._entry(lo, tau, pressures, mode)
        a1, m1, f1 = self._entry(hi, tau, pressures, mode)
        a = a0 + w * (a1 - a0)
        if a < self.knee_floor_deg:
            a = self.knee_floor_deg
            flags |= KNEE_FLOORED
        return a + self.knee_offset_deg, m0 + w * (m1 - m0), flags | f0 | f1

    def _entry(self, e: Entry, tau: float, pressures: tuple[float, float, float, float] | None,
               mode: str) -> tuple[float, float, int]:
        if mode in ("static", "linear"):
            st = self._static.get(id(e))
            if st is None or pressures is None:
                return _horner(e.time.angle, tau), _horner(e.time.moment, tau), STATIC_UNAVAILABLE
            if mode == "linear":
                thr = self.binary_threshold
                code = ((pressures[0] >= thr) | (pressures[1] >= thr) << 1
                        | (pressures[2] >= thr) << 2 | (pressures[3] >= thr) << 3)
                fit = self._codes.get(id(e), {}).get(code)
                if fit is not None:
                    st = fit
            pmin, inv_span, ca, cm, n = st
            ya = ca[0]
            ym = cm[0]
            for j in range(4):
                inv = inv_span[j]
                x = (pressures[j] - pmin[j]) * inv if inv else 0.0
                x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
                if n == 1:
                    ya += ca[1 + j] * x
                    ym += cm[1 + j] * x
                    continue
                p = 1.0
                for i in range(n):
                    p *= x
                    ya += ca[1 + j * n + i] * p
                    ym += cm[1 + j * n + i] * p
            return ya, ym, 0
        return _horner(e.time.angle, tau), _horner(e.time.moment, tau), 0
