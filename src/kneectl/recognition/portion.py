"""Portions of locomotion and the second-level state machine (patent block 124, FIG. 6,
Tables 15-16).

Rules live in ``kneectl/data/portions.toml``. Each frame the PRM computes a bit mask of the
events of Table 16 (:data:`EVENTS`); :class:`PortionStateMachine` fires the first rule leaving
the current portion whose required events hold. Recordings without gyroscopes or knee angle run
on what they have: an unavailable event is replaced by its pressure-only surrogate
(:data:`SURROGATES`) when kneectl defines one, skipped when the rule lists it as corroborating,
and otherwise disables the rule; :attr:`PortionStateMachine.report` lists all three.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator, model_validator

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.errors import ConfigError
from kneectl.recognition._fastpath import portion_kernel


class Portion(IntEnum):
    """Portions of locomotion (patent's list); value is kneectl's code in ``frames.parquet``."""

    STA = 0
    """Stance of feet (quiet standing)."""
    BTW = 1
    """Linear walking, beginning path."""
    CTW = 2
    """Linear walking, cyclical path."""
    ETW = 3
    """Linear walking, ending path."""
    SDW = 4
    """Sitting down."""
    SIT = 5
    """Sitting."""
    SUP = 6
    """Standing up."""
    BGU = 7
    """Going up stairs, beginning path."""
    CGU = 8
    """Going up stairs, cyclical path."""
    EGU = 9
    """Going up stairs, ending path."""
    BGD = 10
    """Going down stairs, beginning path."""
    CGD = 11
    """Going down stairs, cyclical path."""
    EGD = 12
    """Going down stairs, ending path."""
    BUW = 13
    """Upward inclined walking, beginning path."""
    CUW = 14
    """Upward inclined walking, cyclical path."""
    EUW = 15
    """Upward inclined walking, ending path."""
    BDW = 16
    """Downward inclined walking, beginning path."""
    CDW = 17
    """Downward inclined walking, cyclical path."""
    EDW = 18
    """Downward inclined walking, ending path."""
    ECW = 19
    """Curve walking path."""


WALKING_PORTIONS = frozenset(
    p for p in Portion if p not in (Portion.STA, Portion.SDW, Portion.SIT, Portion.SUP)
)

# Event name -> inputs it needs. Inputs: heel_leg, heel_prost, mp_leg, mp_prost (pressure
# sensors), gyro_leg (sound shank), gyro_prost (prosthetic thigh's rate), knee, yaw, thigh
# (the prosthetic thigh's angle). New events go at the end: the bits of the others stay.
EVENT_INPUTS: dict[str, frozenset[str]] = {
    "SWING_leg": frozenset({"heel_leg"}),
    "SWING_prost": frozenset({"heel_prost"}),
    "FR_BIN_leg_heel": frozenset({"heel_leg"}),
    "FR_BIN_leg_mp": frozenset({"mp_leg"}),
    "FR_BIN_prost_heel": frozenset({"heel_prost"}),
    "FR_BIN_prost_mp": frozenset({"mp_prost"}),
    "FR_LOW_leg_heel": frozenset({"heel_leg"}),
    "FR_LOW_leg_mp": frozenset({"mp_leg"}),
    "FR_LOW_prost_heel": frozenset({"heel_prost"}),
    "FR_LOW_prost_mp": frozenset({"mp_prost"}),
    "FR_HIGH_leg_heel": frozenset({"heel_leg"}),
    "FR_HIGH_leg_mp": frozenset({"mp_leg"}),
    "FR_HIGH_prost_heel": frozenset({"heel_prost"}),
    "FR_HIGH_prost_mp": frozenset({"mp_prost"}),
    "SUM_BIN_leg": frozenset({"heel_leg"}),
    "SUM_BIN_prost": frozenset({"heel_prost"}),
    "STA_BIN": frozenset({"heel_leg", "heel_prost"}),
    "STATIC_GR_leg": frozenset({"gyro_leg"}),
    "STATIC_GR_prost": frozenset({"gyro_prost"}),
    "GR_POS_leg": frozenset({"gyro_leg"}),
    "GR_POS_prost": frozenset({"gyro_prost"}),
    "BTW_SWING": frozenset({"gyro_leg"}),
    "PKA_SDW": frozenset({"knee"}),
    "PKA_ETW": frozenset({"knee"}),
    "PKA_STA": frozenset({"knee"}),
    "PKA_SIT": frozenset({"knee"}),
    "PKA_SUP_RAMP": frozenset({"knee"}),
    "KNEE_FLEXED_STRIKE": frozenset({"knee", "heel_prost"}),
    "KNEE_MID_STRIKE": frozenset({"knee", "heel_prost"}),
    "KNEE_EXTENDED_STRIKE": frozenset({"knee", "heel_prost"}),
    "FOREFOOT_FIRST_leg": frozenset({"heel_leg", "mp_leg"}),
    "FOREFOOT_FIRST_prost": frozenset({"heel_prost", "mp_prost"}),
    "HEEL_FAST_LOADING_prost": frozenset({"heel_prost"}),
    "TURNING": frozenset({"yaw"}),
    # pressure-only surrogates (kneectl's)
    "STILL_CONTACT_leg": frozenset({"heel_leg"}),
    "STILL_CONTACT_prost": frozenset({"heel_prost"}),
    "TYPICAL_SWING_leg": frozenset({"heel_leg"}),
    # the prosthetic thigh flexed at the prosthetic foot's landing, its largest angle over a
    # window after the strike; LOW: that window over without it (stairs up; kneectl's)
    "THIGH_FLEXED_CONTACT": frozenset({"thigh", "heel_prost"}),
    "THIGH_LOW_CONTACT": frozenset({"thigh", "heel_prost"}),
}

EVENTS: tuple[str, ...] = tuple(EVENT_INPUTS)
EVENT_BIT: dict[str, int] = {name: 1 << i for i, name in enumerate(EVENTS)}

SURROGATES: dict[str, str] = {
    "STATIC_GR_leg": "STILL_CONTACT_leg",
    "STATIC_GR_prost": "STILL_CONTACT_prost",
    "BTW_SWING": "TYPICAL_SWING_leg",
    "PKA_STA": "STA_BIN",
    "PKA_ETW": "STA_BIN",
}


class PortionRule(StrictModel):
    from_: str = Field(alias="from")
    to: str
    when: list[str] = Field(min_length=1)
    corroborating: list[str] = Field(default_factory=list)
    min_time_in_portion_s: float = Field(default=0.0, ge=0.0)
    experimental: bool = False
    curve: bool = False
    """A curve-walking rule: compiled when the PRM's ``enable_curve`` is on (not with
    ``enable_experimental``)."""

    @model_validator(mode="after")
    def _one_switch(self) -> PortionRule:
        if self.experimental and self.curve:
            raise ValueError("a rule is either experimental or curve, not both")
        return self

    @field_validator("from_", "to")
    @classmethod
    def _portion(cls, v: str) -> str:
        if v not in Portion.__members__:
            raise ValueError(f"unknown portion '{v}' (known: {', '.join(Portion.__members__)})")
        return v

    @field_validator("when", "corroborating")
    @classmethod
    def _events(cls, v: list[str]) -> list[str]:
        for e in v:
            if e.lstrip("!") not in EVENT_INPUTS:
                raise ValueError(f"unknown event '{e}'")
        return v


class PortionTable(StrictModel):
    initial: str = "STA"
    rules: list[PortionRule] = Field(min_length=1)

    @field_validator("initial")
    @classmethod
    def _initial(cls, v: str) -> str:
        if v not in Portion.__members__:
            raise ValueError(f"unknown portion '{v}'")
        return v


def load_portion_table(path: str | Path | None = None) -> PortionTable:
    p = Path(path) if path is not None else package_data_path("portions.toml")
    return _load_cached(str(p))


@lru_cache(maxsize=16)
def _load_cached(path: str) -> PortionTable:
    return load_model(PortionTable, Path(path))


@dataclass(frozen=True, slots=True)
class CompiledRule:
    source: int
    target: int
    pos: int
    neg: int
    min_frames: int
    text: str


@dataclass
class AvailabilityReport:
    """What the portion machine could use on this recording."""

    unavailable_events: list[str] = field(default_factory=list)
    surrogates_used: dict[str, str] = field(default_factory=dict)
    skipped_corroborating: list[str] = field(default_factory=list)
    disabled_rules: list[str] = field(default_factory=list)


# (id of the table, inputs, rate, flags) -> (the table, kept alive so that its id is not
# reused; the rules; the report): a batch PRM compiles the same packaged table per recording
_COMPILED: dict[tuple[int, frozenset[str], float, bool, bool],
                tuple[PortionTable, list[CompiledRule], AvailabilityReport]] = {}


def compile_rules(table: PortionTable, available_inputs: set[str], sampling_rate_hz: float,
                  enable_experimental: bool = False, enable_curve: bool = False,
                  ) -> tuple[list[CompiledRule], AvailabilityReport]:
    """Resolve each rule's events against the inputs a recording has (``experimental`` rules
    only with ``enable_experimental``, ``curve`` rules only with ``enable_curve``).

    Computed once per (table, inputs, rate, flags) and process (the table is a frozen model);
    each call returns its own lists."""
    key = (id(table), frozenset(available_inputs), float(sampling_rate_hz),
           bool(enable_experimental), bool(enable_curve))
    hit = _COMPILED.get(key)
    if hit is None or hit[0] is not table:
        rules, report = _compile_rules(table, available_inputs, sampling_rate_hz,
                                       enable_experimental, enable_curve)
        if len(_COMPILED) >= 64:
            _COMPILED.clear()
        hit = _COMPILED[key] = (table, rules, report)
    _, rules, report = hit
    return list(rules), AvailabilityReport(list(report.unavailable_events),
                                           dict(report.surrogates_used),
                                           list(report.skipped_corroborating),
                                           list(report.disabled_rules))


def _compile_rules(table: PortionTable, available_inputs: set[str], sampling_rate_hz: float,
                   enable_experimental: bool, enable_curve: bool,
                   ) -> tuple[list[CompiledRule], AvailabilityReport]:
    report = AvailabilityReport()
    unavailable = sorted(e for e, need in EVENT_INPUTS.items() if not need <= available_inputs)
    report.unavailable_events = [e for e in unavailable if e not in
                                 ("STILL_CONTACT_leg", "STILL_CONTACT_prost", "TYPICAL_SWING_leg")]
    out: list[CompiledRule] = []
    for r in table.rules:
        text = f"{r.from_}->{r.to} [{' '.join(r.when)}]"
        if (r.experimental and not enable_experimental) or (r.curve and not enable_curve):
            continue
        pos = neg = 0
        ok = True
        for group, required in ((r.when, True), (r.corroborating, False)):
            for tok in group:
                negate = tok.startswith("!")
                name = tok.lstrip("!")
                if not EVENT_INPUTS[name] <= available_inputs:
                    sur = SURROGATES.get(name)
                    if sur is not None and EVENT_INPUTS[sur] <= available_inputs:
                        report.surrogates_used[name] = sur
                        name = sur
                    elif required:
                        ok = False
                        break
                    else:
                        report.skipped_corroborating.append(f"{text}: {tok}")
                        continue
                if negate:
                    neg |= EVENT_BIT[name]
                else:
                    pos |= EVENT_BIT[name]
            if not ok:
                break
        if not ok:
            report.disabled_rules.append(text)
            continue
        if pos & neg:
            raise ConfigError(f"portions: rule {text} requires an event and its negation")
        out.append(CompiledRule(Portion[r.from_], Portion[r.to], pos, neg,
                                int(round(r.min_time_in_portion_s * sampling_rate_hz)), text))
    return out, report


class PortionStateMachine:
    """Second-level state machine over portions of locomotion.

    Parameters
    ----------
    rules : list of CompiledRule
        From :func:`compile_rules`.
    initial : Portion

    Attributes
    ----------
    portion : int
        Current portion (a :class:`Portion` value).
    frames_in_portion : int
        Frames since the portion was entered.
    """

    __slots__ = ("_by_source", "_arrays", "portion", "frames_in_portion", "_initial", "rules")

    def __init__(self, rules: list[CompiledRule], initial: Portion = Portion.STA) -> None:
        self.rules = rules
        by: list[list[tuple[int, int, int, int]]] = [[] for _ in Portion]
        for r in rules:
            by[r.source].append((r.pos, r.neg, r.min_frames, r.target))
        self._by_source = [tuple(x) for x in by]
        # the same rules as arrays, for the compiled batch form: source p's rules are rows
        # first[p]:first[p + 1]
        flat = [r for rs in by for r in rs]
        first = np.zeros(len(by) + 1, dtype=np.int64)
        first[1:] = np.cumsum([len(rs) for rs in by])
        self._arrays = (first, *(np.asarray([r[c] for r in flat], dtype=np.int64)
                                 for c in range(4)))
        self._initial = int(initial)
        self.reset()

    def reset(self) -> None:
        self.portion = self._initial
        self.frames_in_portion = 0

    def step(self, mask: int) -> int:
        self.frames_in_portion += 1
        for pos, neg, min_frames, target in self._by_source[self.portion]:
            if mask & pos == pos and not mask & neg and self.frames_in_portion >= min_frames:
                self.portion = target
                self.frames_in_portion = 0
                break
        return self.portion

    def run(self, masks: np.ndarray, compiled: bool = True) -> np.ndarray:
        """Batch form over an array of event masks; equal to repeated :meth:`step`.

        ``compiled`` (and numba installed): :meth:`step`'s loop compiled
        (:func:`~kneectl.recognition._fastpath.portion_kernel`, about 3 ns per frame on
        GaCo01_01). Otherwise it jumps from transition to transition with precomputed "next
        frame where rule r holds" arrays, so the Python work is proportional to the number of
        transitions.

        Notes
        -----
        Fast paths, kept because they are measurably needed: on GaCo01_01 :meth:`step` in a
        Python loop costs ~125 ns per frame, the jumps ~50 ns (``bench/bench_prm.py``), against
        a budget of 200 ns per frame for the whole batch PRM (5 M frames/s, issue 22).
        ``tests/test_prm.py`` ties both to :meth:`step` (the portions of both PRM faces agree
        bit for bit).
        """
        n = masks.shape[0]
        m = np.asarray(masks, dtype=np.int64)
        kernel = portion_kernel() if compiled else None
        if kernel is not None:
            out = np.empty(n, dtype=np.int8)
            kernel(np.ascontiguousarray(m), *self._arrays, self._initial, out)
            return out
        idx = np.arange(n, dtype=np.int64)
        nxt: list[np.ndarray] = []
        for r in self.rules:
            holds = ((m & r.pos) == r.pos) & ((m & r.neg) == 0)
            cand = np.where(holds, idx, n)
            nxt.append(np.append(np.minimum.accumulate(cand[::-1])[::-1], n))
        rules_by_source: list[list[int]] = [[] for _ in Portion]
        for i, r in enumerate(self.rules):
            rules_by_source[r.source].append(i)
        out = np.empty(n, dtype=np.int8)
        portion = self._initial
        k = 0          # next frame to evaluate
        entered = -1   # frame the current portion was entered (frames_in_portion = k - entered)
        while k < n:
            best_j, best_rule = n, -1
            for i in rules_by_source[portion]:
                start = max(k, entered + self.rules[i].min_frames)
                if start >= n:
                    continue
                j = int(nxt[i][start])
                if j < best_j:
                    best_j, best_rule = j, i
            out[k:best_j] = portion
            if best_rule < 0 or best_j >= n:
                break
            portion = self.rules[best_rule].target
            out[best_j] = portion
            entered = best_j
            k = best_j + 1
        return out
