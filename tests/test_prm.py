"""The PRM's two faces agree exactly, and it behaves on real recordings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kneectl.analysis.pipeline import sample_path
from kneectl.recognition.config import load_prm_config
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import PhaseRecognizer, recognize_batch
from kneectl.sensing.calibration import calibrate
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import read_recording

AUX_ARGS = ("gyro_shank_sound", "gyro_thigh_prosthetic", "knee_angle", "gyro_yaw_pelvis")


def _prepare(path: Path, aux: dict[str, np.ndarray] | None = None):  # type: ignore[no-untyped-def]
    cfg = load_prm_config()
    rec = read_recording(path, nan_policy="hold")
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    if aux:
        lp.aux.update(aux)
    cal = calibrate(lp.raw, lp.available, rec.sampling_rate_hz, cfg=cfg.calibration)
    return cfg, rec, lp, cal


def assert_faces_agree(path: Path, aux: dict[str, np.ndarray] | None = None,
                       enable_experimental: bool = False) -> None:
    cfg, rec, lp, cal = _prepare(path, aux)
    if enable_experimental:
        cfg = cfg.model_copy(update={"enable_experimental": True})
    batch, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available, lp.aux)
    pr = PhaseRecognizer(cfg, cal, rec.sampling_rate_hz, lp.available, frozenset(lp.aux))
    cols = [lp.aux[k].tolist() if k in lp.aux else [math.nan] * rec.n_frames for k in AUX_ARGS]
    out = [pr.step(tuple(row), *a) for row, *a in zip(lp.raw.tolist(), *cols, strict=True)]
    assert np.array_equal(np.array([o.f for o in out]), batch.f)
    assert np.array_equal(np.array([o.states for o in out]), batch.states)
    assert np.array_equal(np.array([o.phase for o in out]), batch.phase)
    assert np.array_equal(np.array([o.portion for o in out]), batch.portion)
    assert np.array_equal(np.array([o.heel_strike for o in out]), batch.heel_strike)
    assert np.array_equal(np.array([o.toe_off for o in out]), batch.toe_off)
    assert np.array_equal(np.array([o.contact for o in out]), batch.contact)
    assert np.array_equal(np.array([o.cadence_steps_per_min for o in out]),
                          batch.cadence_steps_per_min, equal_nan=True)


def test_faces_agree_on_bundled_gaitpdb() -> None:
    assert_faces_agree(sample_path())


def test_faces_agree_on_gaitndd_fixture(gaitndd_fixture: Path) -> None:
    assert_faces_agree(gaitndd_fixture)


def test_faces_agree_with_aux_channels() -> None:
    # Real pressures with synthetic gyroscope / knee channels, to exercise every event path.
    rec = read_recording(sample_path())
    t = rec.t
    aux = {"gyro_shank_sound": 3.0 * np.sin(2 * np.pi * 0.8 * t),
           "gyro_thigh_prosthetic": 1.5 * np.sin(2 * np.pi * 0.8 * t + 1.0),
           "knee_angle": 0.6 + 0.6 * np.sin(2 * np.pi * 0.8 * t + 2.0),
           "gyro_yaw_pelvis": 0.8 * np.sin(2 * np.pi * 0.05 * t)}
    assert_faces_agree(sample_path(), aux, enable_experimental=True)


@pytest.mark.parametrize("name", ["GaCo01_01", "GaPt07_01"])
def test_faces_agree_on_shared_gaitpdb(shared_data: Path, name: str) -> None:
    assert_faces_agree(shared_data / "physionet-gaitpdb" / f"{name}.txt")


@pytest.mark.parametrize("name", ["control2", "als1"])
def test_faces_agree_on_shared_gaitndd(shared_data: Path, name: str) -> None:
    assert_faces_agree(shared_data / "physionet-gaitndd" / "raw" / f"{name}.hea")


def test_bundled_walk_is_recognized_as_walking() -> None:
    cfg, rec, lp, cal = _prepare(sample_path())
    res, report = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)
    assert res.portion[0] == Portion.STA
    walking = np.isin(res.portion, [Portion.BTW, Portion.CTW])
    assert walking[rec.t > 3.0].mean() > 0.99
    assert "PKA_SDW" in report.unavailable_events  # no knee angle in gaitpdb
    assert report.surrogates_used["STATIC_GR_leg"] == "STILL_CONTACT_leg"
    assert any(r.startswith("STA->SDW") for r in report.disabled_rules)
    # every frame has a valid phase word (four sensors)
    assert np.all(res.phase > 0)
    states = res.states
    assert set(np.unique(states[:, 0])) <= {1, 2, 3, 4, 6, 7, 8}   # Table 6 states
    assert set(np.unique(states[:, 1])) <= {1, 3, 4, 6, 7, 8}      # Table 7 states


def test_footswitch_layout_marks_missing_sensors(gaitndd_fixture: Path) -> None:
    cfg, rec, lp, cal = _prepare(gaitndd_fixture)
    res, report = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)
    assert np.all(res.states[:, 1] == -1) and np.all(res.states[:, 3] == -1)
    assert np.all(res.phase == 0)
    assert "FR_HIGH_leg_mp" in report.unavailable_events
    assert any(r.startswith("SIT->SUP") for r in report.disabled_rules)


def test_heel_strikes_match_fixture_reference(gaitndd_fixture: Path) -> None:
    cfg, rec, lp, cal = _prepare(gaitndd_fixture)
    res, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)
    det = rec.t[res.heel_strike[:, 0]]
    ref = np.loadtxt(gaitndd_fixture.with_suffix(".ts"))[:, 0]
    dt = np.array([np.min(np.abs(det - r)) for r in ref])
    assert np.all(dt < 0.05)
    assert np.median(dt) <= 0.010


def test_streaming_holds_nonfinite_samples_like_batch_hold() -> None:
    from kneectl.sensing.recording import hold_nonfinite

    cfg, rec, lp, cal = _prepare(sample_path())
    raw = lp.raw.copy()
    raw[1000, 0] = np.nan
    raw[1500:1503, 2] = np.inf
    held = raw.copy()
    for j in range(4):
        hold_nonfinite(held[:, j])
    batch, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, held, lp.available)
    pr = PhaseRecognizer(cfg, cal, rec.sampling_rate_hz, lp.available)
    out = [pr.step(tuple(r)) for r in raw.tolist()]
    assert np.array_equal(np.array([o.states for o in out]), batch.states)
    assert np.array_equal(np.array([o.portion for o in out]), batch.portion)
    faults = np.flatnonzero([o.sensor_fault for o in out])
    assert faults.tolist() == [1000, 1500, 1501, 1502]
    assert all(np.isfinite(o.f).all() for o in out)


def test_footswitch_hold_uses_the_last_valid_sample(gaitndd_fixture: Path) -> None:
    cfg, rec, lp, cal = _prepare(gaitndd_fixture)
    raw = lp.raw.copy()          # MP columns are NaN by design (no such sensor)
    raw[5000, 0] = np.nan
    pr = PhaseRecognizer(cfg, cal, rec.sampling_rate_hz, lp.available)
    out = [pr.step(tuple(r)) for r in raw.tolist()]
    assert [k for k, o in enumerate(out) if o.sensor_fault] == [5000]
    assert out[5000].f[0] == out[4999].f[0]
