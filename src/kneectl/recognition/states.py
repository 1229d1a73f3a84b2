"""Per-sensor states and their state machines (patent Tables 6, 7, 9-12; FIG. 13, 14).

The decimal labels are those of Tables 9-12 (one-hot bit position in the sensor's 10-bit part of
the phase word). Heel sensors use seven of them (Table 6), MP sensors six (Table 7). Labels 0
(``XHSBS``/``XMSBS``) and 5 (``XHUSM``/``XMUSM``) are listed in Tables 9-12 but produced by no
rule of Tables 6-7; they are kept so every label of the tables decodes.
"""

from __future__ import annotations

import json
from enum import IntEnum
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.errors import ConfigError
from kneectl.sensing.preprocess import FR_BIN, FRFST_BIN, FRSEC_BIN, FRTRD_BIN, STA_BIN


class HeelState(IntEnum):
    """States of a heel (calcaneus) sensor; value = decimal label of Tables 9 and 11."""

    BEFORE_START = 0
    """``XHSBS`` (Tables 9/11, label 0; no rule of Table 6 produces it)."""
    LOADING_BOTTOM = 1
    """``XHLSB`` Heel Loading State Bottom: loading, rising slope, concave up, jerk positive."""
    LOADING_MIDDLE = 2
    """``XHLSM`` Heel Loading State Middle: loading, concave up, third derivative negative."""
    LOADING_TOP = 3
    """``XHLST`` Heel Loading State Top: loading, concave down."""
    UNLOADING_TOP = 4
    """``XHUST`` Heel Unloading State Top: unloading, concave down."""
    UNLOADING_MIDDLE = 5
    """``XHUSM`` (Tables 9/11, label 5; no rule of Table 6 produces it)."""
    UNLOADING_BOTTOM = 6
    """``XHUSB`` Heel Unloading State Bottom: unloading, concave up."""
    ZERO_VALUE = 7
    """``XHZVS`` Heel Zero Value State: pressure below ZV_FR."""
    STATIC = 8
    """``XHSTA`` Heel STAtic state: loaded and all pressures static (STA_BIN)."""


class MPState(IntEnum):
    """States of a metatarsophalangeal (MP) sensor; value = decimal label of Tables 10 and 12."""

    BEFORE_START = 0
    """``XMSBS`` (label 0; no rule of Table 7 produces it)."""
    LOADING_BOTTOM = 1
    """``XMLSB`` MP Loading State Bottom: loading, concave up."""
    LOADING_MIDDLE = 2
    """``XMLSM`` (label 2; no rule of Table 7 produces it)."""
    LOADING_TOP = 3
    """``XMLST`` MP Loading State Top: loading, concave down."""
    UNLOADING_TOP = 4
    """``XMUST`` MP Unloading State Top: unloading, concave down."""
    UNLOADING_MIDDLE = 5
    """``XMUSM`` (label 5; no rule of Table 7 produces it)."""
    UNLOADING_BOTTOM = 6
    """``XMUSB`` MP Unloading State Bottom: unloading, concave up."""
    ZERO_VALUE = 7
    """``XMZVS`` MP Zero Value State."""
    STATIC = 8
    """``XMSTA`` MP STAtic state."""


SHORT_NAMES = {"SBS": 0, "LSB": 1, "LSM": 2, "LST": 3, "UST": 4, "USM": 5, "USB": 6,
               "ZVS": 7, "STA": 8}
EVENT_BITS = {"FR_BIN": FR_BIN, "FRfst_BIN": FRFST_BIN, "FRsec_BIN": FRSEC_BIN,
              "FRtrd_BIN": FRTRD_BIN, "STA_BIN": STA_BIN}
N_STATES = 9
N_CODES = 32


class StateRule(StrictModel):
    from_: list[str] = Field(alias="from", min_length=1)
    when: list[str] = Field(min_length=1)
    next: str

    @field_validator("from_")
    @classmethod
    def _check_from(cls, v: list[str]) -> list[str]:
        for s in v:
            if s != "any" and s not in SHORT_NAMES:
                raise ValueError(f"unknown state '{s}' (known: any, {', '.join(SHORT_NAMES)})")
        return v

    @field_validator("when")
    @classmethod
    def _check_when(cls, v: list[str]) -> list[str]:
        for e in v:
            if e.lstrip("!") not in EVENT_BITS:
                raise ValueError(f"unknown event '{e}' (known: {', '.join(EVENT_BITS)})")
        return v

    @field_validator("next")
    @classmethod
    def _check_next(cls, v: str) -> str:
        if v not in SHORT_NAMES:
            raise ValueError(f"unknown state '{v}'")
        return v


class SensorStateTables(StrictModel):
    heel: list[StateRule] = Field(min_length=1)
    mp: list[StateRule] = Field(min_length=1)


def load_state_tables(path: str | Path | None = None) -> SensorStateTables:
    p = Path(path) if path is not None else package_data_path("sensor_states.toml")
    return _load_cached(str(p))


@lru_cache(maxsize=16)
def _load_cached(path: str) -> SensorStateTables:
    return load_model(SensorStateTables, Path(path))


# rules list id -> (the list, kept alive so that its id is not reused; its JSON): the packaged
# tables are loaded once (_load_cached), and their lists are frozen models' fields (a list
# changed in place after a machine was built on it would keep its first key: build tables
# as new lists, as the loaders do)
_KEYS: dict[int, tuple[list[StateRule], str]] = {}


def _rules_key(rules: list[StateRule]) -> str:
    """The rules as JSON (the compiled table's cache key), computed once per rules list."""
    hit = _KEYS.get(id(rules))
    if hit is not None and hit[0] is rules:
        return hit[1]
    key = json.dumps([r.model_dump(by_alias=True) for r in rules])
    if len(_KEYS) >= 64:
        _KEYS.clear()
    _KEYS[id(rules)] = (rules, key)
    return key


@lru_cache(maxsize=64)
def _compile(rules_json: str) -> tuple[tuple[int, ...], bool]:
    """Transition table ``next[state * 32 + code]`` and whether it is state independent (the
    next state depends on the events only, so the batch form is one vectorized lookup)."""
    rules = [StateRule.model_validate(r) for r in json.loads(rules_json)]
    table = []
    for s in range(N_STATES):
        for code in range(N_CODES):
            nxt = s
            for r in rules:
                if "any" not in r.from_ and s not in [SHORT_NAMES[x] for x in r.from_]:
                    continue
                if all(_holds(e, code) for e in r.when):
                    nxt = SHORT_NAMES[r.next]
                    break
            table.append(nxt)
    independent = all(table[s * N_CODES + c] == table[c]
                      for s in range(N_STATES) for c in range(N_CODES))
    return tuple(table), independent


class SensorStateMachine:
    """A first-level state machine of the PRM, compiled from its rule table.

    The rules are compiled into a transition table ``next[state * 32 + code]`` over the nine
    labels and the 32 combinations of the five binary events, so one step is one lookup.

    Parameters
    ----------
    rules : list of StateRule
        Rows of Table 6 (heel) or Table 7 (MP).
    initial : int
        Decimal label of the initial state (default ZVS = 7).
    """

    __slots__ = ("table", "state", "_initial", "state_independent")

    def __init__(self, rules: list[StateRule], initial: int = 7) -> None:
        key = _rules_key(rules)
        self.table: tuple[int, ...]
        self.table, self.state_independent = _compile(key)
        self._initial = initial
        self.state = initial

    def reset(self) -> None:
        self.state = self._initial

    def step(self, code: int) -> int:
        self.state = s = self.table[self.state * N_CODES + code]
        return s

    def run(self, codes: np.ndarray) -> np.ndarray:
        """Batch form over an array of event codes; same result as repeated :meth:`step`."""
        tbl = np.asarray(self.table, dtype=np.int8)
        if self.state_independent:
            return tbl[np.asarray(codes, dtype=np.int64)]
        out = np.empty(codes.shape[0], dtype=np.int8)
        s = self._initial
        for k, c in enumerate(codes.tolist()):
            s = self.table[s * N_CODES + c]
            out[k] = s
        return out


def _holds(event: str, code: int) -> bool:
    neg = event.startswith("!")
    bit = EVENT_BITS[event.lstrip("!")]
    val = bool(code & bit)
    return not val if neg else val


def check_complete(rules: list[StateRule], source: str) -> None:
    """Every event combination must lead somewhere from ``any`` state (tables are total)."""
    for code in range(N_CODES):
        if not any("any" in r.from_ and all(_holds(e, code) for e in r.when) for r in rules):
            raise ConfigError(f"{source}: no rule covers event code {code:05b}")
