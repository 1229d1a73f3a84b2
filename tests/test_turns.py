"""Turns on real data (issue 20, item 2): the C3D reader's ``gyro_yaw_pelvis``, the curve rules in
both PRM faces, level walking without the channel unchanged, and docs/turns.json in sync."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from kneectl.recognition.config import PRMConfig, load_prm_config
from kneectl.recognition.portion import Portion, PortionRule, compile_rules, load_portion_table
from kneectl.recognition.prm import PhaseRecognizer, recognize_batch
from kneectl.reports import turns
from kneectl.resources import sample_path
from kneectl.runtime.recognition import run_recognition
from kneectl.sensing.calibration import calibrate
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import read_recording
from tests.conftest import REPO

AUX_ARGS = ("gyro_shank_sound", "gyro_thigh_prosthetic", "knee_angle", "gyro_yaw_pelvis",
            "thigh_angle")
TURN = "biomechzoo-turning-gait/Turn_HC033A22.c3d"


def test_the_curve_rules_have_their_own_switch() -> None:
    cfg = load_prm_config()
    assert cfg.enable_curve and not cfg.enable_experimental  # the packaged prm.toml
    assert PRMConfig.model_fields["enable_curve"].default is False  # an old prm.toml: off
    table = load_portion_table()
    curve = [r for r in table.rules if r.curve]
    assert {(r.from_, r.to) for r in curve} == {("CTW", "ECW"), ("ECW", "CTW")}
    with pytest.raises(ValidationError, match="either experimental or curve"):
        PortionRule.model_validate({"from": "CTW", "to": "ECW", "when": ["TURNING"],
                                    "experimental": True, "curve": True})
    inputs = {"heel_leg", "heel_prost", "mp_leg", "mp_prost", "yaw"}
    on, _ = compile_rules(table, inputs, 100.0, enable_curve=True)
    off, _ = compile_rules(table, inputs, 100.0, enable_curve=False)
    assert {r.text for r in on} - {r.text for r in off} == {"CTW->ECW [TURNING]",
                                                            "ECW->CTW [!TURNING]"}
    # stairs and ramps stay with enable_experimental
    assert not any(Portion.BGU in (r.source, r.target) for r in on)


def test_without_the_channel_the_rules_are_disabled_and_nothing_changes() -> None:
    """A level-walking recording without gyro_yaw_pelvis: the same compiled rules and the same
    outputs, bit for bit, with the curve rules on or off."""
    table = load_portion_table()
    inputs = {"heel_leg", "heel_prost", "mp_leg", "mp_prost", "gyro_leg"}
    on, rep = compile_rules(table, inputs, 100.0, enable_curve=True)
    off, _ = compile_rules(table, inputs, 100.0, enable_curve=False)
    assert on == off
    assert "CTW->ECW [TURNING]" in rep.disabled_rules
    rec = read_recording(sample_path())
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    cfg = load_prm_config()
    cal = calibrate(lp.raw, lp.available, rec.sampling_rate_hz, cfg=cfg.calibration)
    a, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available, lp.aux)
    b, _ = recognize_batch(cfg.model_copy(update={"enable_curve": False}), cal,
                           rec.sampling_rate_hz, lp.raw, lp.available, lp.aux)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def _faces(run, aux: dict[str, np.ndarray]):  # type: ignore[no-untyped-def]
    rec, lp = run.recording, run.pressures
    batch, _ = recognize_batch(run.config, run.calibration, rec.sampling_rate_hz, lp.raw,
                               lp.available, aux)
    pr = PhaseRecognizer(run.config, run.calibration, rec.sampling_rate_hz, lp.available,
                         frozenset(aux))
    cols = [aux[k].tolist() if k in aux else [math.nan] * rec.n_frames for k in AUX_ARGS]
    por, masks = [], []
    for row, *x in zip(lp.raw.tolist(), *cols, strict=True):
        por.append(int(pr.step(tuple(row), *x).portion))
        masks.append(pr.last_event_mask)
    return batch, np.array(por), np.array(masks, dtype=np.int64)


@pytest.mark.parametrize("name", [TURN, "biomechzoo-turning-gait/Turn_HC031A23.c3d",
                                  "biomechzoo-turning-gait/Straight_HC031A06.c3d"])
def test_both_faces_agree_on_real_turns(shared_data: Path, name: str) -> None:
    run = run_recognition(shared_data / name)
    aux = run.pressures.aux
    assert "gyro_yaw_pelvis" in aux
    batch, por, masks = _faces(run, aux)
    np.testing.assert_array_equal(masks, batch.event_masks)
    np.testing.assert_array_equal(por, batch.portion)
    if name.split("/")[1].startswith("Turn"):
        assert (por == int(Portion.ECW)).any()
    else:
        assert not (por == int(Portion.ECW)).any()


def test_a_turn_trial_without_the_channel_is_read_as_before(shared_data: Path) -> None:
    run = run_recognition(shared_data / TURN)
    aux = {k: v for k, v in run.pressures.aux.items() if k != "gyro_yaw_pelvis"}
    rec, lp = run.recording, run.pressures
    a, rep = recognize_batch(run.config, run.calibration, rec.sampling_rate_hz, lp.raw,
                             lp.available, aux)
    b, _ = recognize_batch(run.config.model_copy(update={"enable_curve": False}),
                           run.calibration, rec.sampling_rate_hz, lp.raw, lp.available, aux)
    assert not (a.portion == int(Portion.ECW)).any()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    # with the channel, only the portion differs: ECW where the walk was CTW
    c = run.result
    np.testing.assert_array_equal(c.heel_strike, a.heel_strike)
    np.testing.assert_array_equal(c.cadence_steps_per_min, a.cadence_steps_per_min)
    diff = c.portion != a.portion
    assert diff.any() and set(c.portion[diff]) == {int(Portion.ECW)}
    assert set(a.portion[diff]) == {int(Portion.CTW)}


def test_the_c3d_reader_derives_the_pelvis_rate(shared_data: Path) -> None:
    rec = read_recording(shared_data / TURN)
    y = rec.channels["gyro_yaw_pelvis"]
    assert "LASI->RASI" in rec.meta["gyro_yaw_pelvis"]
    # a right turn of about 90 deg: clockwise, negative
    assert np.degrees(np.sum(y) / rec.sampling_rate_hz) == pytest.approx(-88, abs=8)
    assert y.min() < -1.0
    # another lab's naming (subject prefix, 50 Hz, ASIS missing at the ends)
    pig = read_recording(shared_data / "c3d-org-gait-samples" / "gait-pig.c3d", nan_policy="hold")
    assert "A22:LASI->A22:RASI" in pig.meta["gyro_yaw_pelvis"]
    assert np.isfinite(pig.channels["gyro_yaw_pelvis"]).all()
    assert np.abs(pig.channels["gyro_yaw_pelvis"]).max() < 0.5


def test_turns_doc_matches_a_fresh_run_and_meets_the_bars(shared_data: Path) -> None:
    res = turns.results(shared_data)
    committed = json.loads((REPO / "docs" / "turns.json").read_text())
    assert res == committed, "docs/turns.json is stale: run make turns-doc"
    assert (REPO / "docs" / "turns.md").read_text() == turns.render(committed)
    s = res["summary"]["kneectl"]
    assert s["meets_bars"]
    for r in res["rows"]:
        if r["group"] == "turn":
            assert r["kneectl"]["turning_in_curve"] >= turns.BAR_TURN
        elif r["group"] == "straight":
            assert r["kneectl"]["share_in_curve"] <= turns.BAR_STRAIGHT
        # the TG's knee is the same with the curve rules on or off (ECW -> the CTW table)
        assert r["tg"]["knee_angle_max_abs_change_curve_on_off_deg"] == 0.0


def test_turns_doc_is_rendered_from_its_json() -> None:
    committed = json.loads((REPO / "docs" / "turns.json").read_text())
    assert (REPO / "docs" / "turns.md").read_text() == turns.render(committed)
