from __future__ import annotations

from pathlib import Path

import pytest

from kneectl.errors import ConfigError
from kneectl.recognition import decode_phase, encode_phase
from kneectl.recognition.phase import encode_phase_batch, load_phase_tables

# Table 14 of the patent, typed from the seed text: label, value, F_r1..F_r4.
TABLE_14 = [
    ("BTW_1", 275146604800, (8, 8, 8, 8)), ("BTW_2", 34493964416, (5, 7, 3, 7)),
    ("BTW_3", 2281717888, (1, 7, 4, 7)), ("BTW_4", 4429217920, (2, 7, 5, 7)),
    ("BTW_5", 17213489280, (4, 5, 6, 7)), ("BTW_6", 17314119808, (4, 7, 5, 7)),
    ("BTW_7", 34493988992, (5, 7, 5, 7)), ("BTW_8", 34494087296, (5, 7, 7, 7)),
    ("BTW_9", 34361868416, (5, 1, 5, 7)), ("BTW_10", 34361966720, (5, 1, 7, 7)),
    ("BTW_11", 68723802240, (6, 2, 7, 7)), ("BTW_12", 68727996544, (6, 3, 7, 7)),
    ("BTW_13", 68727867520, (6, 3, 1, 7)), ("BTW_14", 137455732864, (7, 4, 1, 7)),
    ("BTW_15", 137455734912, (7, 4, 2, 7)), ("BTW_16", 137455739008, (7, 4, 3, 7)),
    ("BTW_17", 137472512128, (7, 5, 2, 7)), ("BTW_18", 137472516224, (7, 5, 3, 7)),
    ("BTW_19", 137472524416, (7, 5, 4, 7)), ("BTW_20", 137573187712, (7, 7, 4, 7)),
    ("BTW_21", 137573204096, (7, 7, 5, 7)), ("BTW_22", 137573187586, (7, 7, 4, 1)),
    ("BTW_23", 137573203970, (7, 7, 5, 1)), ("BTW_24", 137573236740, (7, 7, 6, 2)),
    ("BTW_25", 137573236744, (7, 7, 6, 3)),
]


@pytest.mark.parametrize(("label", "value", "states"), TABLE_14)
def test_table14_encode_decode(label: str, value: int, states: tuple[int, ...]) -> None:
    assert encode_phase(states) == value, label
    assert decode_phase(value) == states, label


def test_batch_encoding_matches_scalar() -> None:
    import numpy as np

    arr = np.array([s for _, _, s in TABLE_14])
    assert encode_phase_batch(arr).tolist() == [v for _, v, _ in TABLE_14]


def test_packaged_table_is_table14() -> None:
    btw = load_phase_tables()["BTW"]
    assert {v: lab for lab, v, _ in TABLE_14} == btw


@pytest.mark.parametrize("bad", [0, 3, 1 << 40, -1, (1 << 30) | (1 << 20) | (1 << 10) | 3])
def test_decode_rejects_non_phase_words(bad: int) -> None:
    with pytest.raises(ValueError):
        decode_phase(bad)


def test_encode_rejects_bad_labels() -> None:
    with pytest.raises(ValueError):
        encode_phase((9, 0, 0, 0))
    with pytest.raises(ValueError):
        encode_phase((1, 2, 3))


def test_phase_file_value_checked(tmp_path: Path) -> None:
    p = tmp_path / "phases.toml"
    p.write_text('[[BTW]]\nlabel = "BTW_1"\nvalue = 275146604801\nstates = [8, 8, 8, 8]\n')
    with pytest.raises(ConfigError, match=r"phases.toml: field 'BTW.0.value'"):
        load_phase_tables(p)
