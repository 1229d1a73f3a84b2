from __future__ import annotations

import numpy as np
import pytest

from kneectl.recognition.states import (
    HeelState,
    MPState,
    SensorStateMachine,
    check_complete,
    load_state_tables,
)
from kneectl.sensing.preprocess import FR_BIN, FRFST_BIN, FRSEC_BIN, FRTRD_BIN, STA_BIN


def heel_expected(fr: bool, sta: bool, fst: bool, sec: bool, trd: bool) -> HeelState:
    """Table 6, written independently of the TOML file."""
    if not fr:
        return HeelState.ZERO_VALUE
    if sta:
        return HeelState.STATIC
    if fst and sec and trd:
        return HeelState.LOADING_BOTTOM
    if fst and sec:
        return HeelState.LOADING_MIDDLE
    if fst:
        return HeelState.LOADING_TOP
    if sec:
        return HeelState.UNLOADING_BOTTOM
    return HeelState.UNLOADING_TOP


def mp_expected(fr: bool, sta: bool, fst: bool, sec: bool) -> MPState:
    """Table 7."""
    if not fr:
        return MPState.ZERO_VALUE
    if sta:
        return MPState.STATIC
    if fst:
        return MPState.LOADING_BOTTOM if sec else MPState.LOADING_TOP
    return MPState.UNLOADING_BOTTOM if sec else MPState.UNLOADING_TOP


@pytest.mark.parametrize("code", range(32))
def test_tables_6_and_7(code: int) -> None:
    t = load_state_tables()
    bits = [bool(code & b) for b in (FR_BIN, STA_BIN, FRFST_BIN, FRSEC_BIN, FRTRD_BIN)]
    fr, sta, fst, sec, trd = bits
    for start in range(9):
        heel = SensorStateMachine(t.heel, initial=start)
        assert heel.step(code) == heel_expected(fr, sta, fst, sec, trd)
        mp = SensorStateMachine(t.mp, initial=start)
        assert mp.step(code) == mp_expected(fr, sta, fst, sec)


def test_tables_complete_and_state_independent() -> None:
    t = load_state_tables()
    check_complete(t.heel, "heel")
    check_complete(t.mp, "mp")
    assert SensorStateMachine(t.heel).state_independent
    codes = np.random.default_rng(1).integers(0, 32, 500)
    sm = SensorStateMachine(t.heel)
    stream = [sm.step(int(c)) for c in codes]
    assert SensorStateMachine(t.heel).run(codes).tolist() == stream


def test_labels_follow_tables_9_to_12() -> None:
    assert [s.value for s in HeelState] == list(range(9))
    assert HeelState.ZERO_VALUE == 7 and HeelState.STATIC == 8 and MPState.LOADING_TOP == 3
