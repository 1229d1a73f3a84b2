"""The side of the body, resolved once (kneectl.sensing.side): the columns each layer uses."""

from __future__ import annotations

import doctest

import pytest

import kneectl.sensing.side as side_module
from kneectl.sensing.layouts import SENSOR_NAMES
from kneectl.sensing.side import SIDES, Side


def test_sides_name_the_columns_of_their_own_foot() -> None:
    for s in SIDES:
        heel, mp = s.sensors
        assert (SENSOR_NAMES[heel], SENSOR_NAMES[mp]) == (f"{s}_heel", f"{s}_mp")
        assert (s.heel, s.mp) == s.sensors
        assert s.other.other is s and s.other is not s
        assert set(s.sensors).isdisjoint(s.other.sensors)
    assert [s.pair_index for s in SIDES] == [0, 1]
    assert [s.prefix for s in SIDES] == ["L", "R"]
    assert Side.RIGHT == "right" and Side.parse("left") is Side.LEFT


def test_a_misspelt_side_is_refused_with_the_allowed_values() -> None:
    with pytest.raises(ValueError, match="expected 'left' or 'right', got 'rigth'"):
        Side.parse("rigth")


def test_the_module_examples_run() -> None:
    r = doctest.testmod(side_module)
    assert r.attempted > 0 and r.failed == 0


def test_every_layer_takes_the_same_columns_for_the_prosthetic_foot() -> None:
    """The supervisor, the TG and the controller ask the Side (no layer of its own mapping)."""
    from kneectl.recognition.config import load_prm_config
    from kneectl.runtime.compose import Insoles, build_controller, sim_device

    for s in SIDES:
        dev = sim_device(Insoles(None), "walking", 83.0, 1000.0)
        prm = load_prm_config().model_copy(update={"prosthetic_side": s.value})
        ctrl, _ = build_controller(dev, 1000.0, mass_kg=83.0, prm=prm)
        assert ctrl.prosthetic_side is s
        assert ctrl._tg.ipsi == s.sensors and ctrl._tg.contra == s.other.sensors
        assert ctrl.supervisor.own == s.sensors
