from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kneectl.recognition.gait_events import (
    CadenceEstimator,
    ContactDetector,
    ContactParams,
    cadence_steps_per_min,
    detect_contacts,
)
from kneectl.sensing.calibration import calibrate
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import read_recording


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize(("method", "rate"), [("adaptive", 0.0), ("adaptive", 0.3),
                                              ("patent_eq6", 0.0)])
def test_detector_faces_agree(gaitndd_fixture: Path, method: str, rate: float,
                              fast: bool) -> None:
    if fast:
        pytest.importorskip("numba", reason="compiled fast path needs numba")
    rec = read_recording(gaitndd_fixture)
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    x = calibrate(lp.raw, lp.available, rec.sampling_rate_hz).normalize(lp.raw)
    p = ContactParams(method=method, rate_fraction=rate)  # type: ignore[arg-type]
    for j in (0, 2):
        det = ContactDetector(p, rec.sampling_rate_hz)
        ev = np.array([det.step(v) for v in x[:, j].tolist()])
        batch = detect_contacts(p, rec.sampling_rate_hz, x[:, j], fast=fast)
        assert np.array_equal(np.flatnonzero(ev == 1), batch.rises)
        assert np.array_equal(np.flatnonzero(ev == -1), batch.falls)
        assert batch.rises.size > (15 if method == "adaptive" else 5)


def test_detector_adapts_to_offset_and_scale() -> None:
    # One synthetic footswitch-like pattern; offset, scale and drift must not change events.
    fs = 100.0
    t = np.arange(0, 20, 1 / fs)
    base = (np.sin(2 * np.pi * t) > 0).astype(float)
    p = ContactParams()
    ref = detect_contacts(p, fs, base).rises
    for x in (3.0 * base - 1.0, 0.4 * base + 0.01 * t):
        assert np.array_equal(detect_contacts(p, fs, x).rises, ref)
    assert ref.size >= 18


def _steps(fs: float, n: int, pre_rise: float, amp: float, creep: float) -> np.ndarray:
    """Synthetic heel loading: 1 s strides, a slow linear pre-rise of ``pre_rise`` over the
    50 ms before each steep 30 ms rise to ``amp``, a baseline creeping by ``creep`` per s."""
    t = np.arange(0, n, 1 / fs)
    ph = t % 1.0
    x = np.where(ph < 0.40, 0.0, 0.0)
    x = np.where((ph >= 0.40) & (ph < 0.45), pre_rise * (ph - 0.40) / 0.05, x)
    x = np.where((ph >= 0.45) & (ph < 0.48), pre_rise + (amp - pre_rise) * (ph - 0.45) / 0.03, x)
    x = np.where((ph >= 0.48) & (ph < 0.95), amp, x)
    return x + creep * t


PRE_RISE_CASES = [(0.0, 0.5, 0.0), (0.02, 0.5, 0.0), (0.03, 0.15, 0.0), (0.0, 0.15, 0.002)]


def _strike_errors(p: ContactParams, pre_rise: float, amp: float, creep: float) -> np.ndarray:
    fs = 300.0
    r = detect_contacts(p, fs, _steps(fs, 20, pre_rise, amp, creep)).rises
    onsets = np.arange(0, 20) + 0.45
    assert r.size == onsets.size, r / fs
    return (r / fs - onsets)[1:]  # the first stride is the start-up (no range measured yet)


@pytest.mark.parametrize(("pre_rise", "amp", "creep"), PRE_RISE_CASES)
def test_loading_rate_test_rejects_slow_pre_rises(pre_rise: float, amp: float,
                                                  creep: float) -> None:
    # with the loading-rate test on, slow pre-rises, low-amplitude feet and a creeping sensor
    # give one strike per stride within 10 ms after the steep rise starts, never on the pre-rise
    dt = _strike_errors(ContactParams(rate_fraction=0.3), pre_rise, amp, creep)
    assert np.all(dt >= 0) and np.all(dt <= 0.010 + 1e-9), dt


@pytest.mark.parametrize(("pre_rise", "amp", "creep"), [
    c if c != (0.03, 0.15, 0.0) else pytest.param(*c, marks=pytest.mark.xfail(
        strict=True, reason="known gap: the shipped rate_fraction (0, the protocol's choice on "
        "the tune records) fires on a slow pre-rise of 20 % of a low step's height"))
    for c in PRE_RISE_CASES])
def test_shipped_detector_on_synthetic_steps(pre_rise: float, amp: float, creep: float) -> None:
    dt = _strike_errors(ContactParams(), pre_rise, amp, creep)
    assert np.all(dt >= 0) and np.all(dt <= 0.010 + 1e-9), dt


def test_loading_rate_test_waived_after_long_swing() -> None:
    # with a loading-rate test, a much softer gait after hard steps is still detected (the
    # softest of the last steps sets the rate; after relax_swing_s the test is waived)
    fs = 300.0
    hard = _steps(fs, 10, 0.0, 0.6, 0.0)
    soft = np.convolve(_steps(fs, 10, 0.0, 0.6, 0.0), np.ones(30) / 30, mode="same")
    x = np.concatenate((hard, soft))
    p = ContactParams(rate_fraction=0.9)
    r = detect_contacts(p, fs, x).rises
    assert np.sum(r >= hard.size) >= 8
    det = ContactDetector(p, fs)
    ev = np.array([det.step(v) for v in x.tolist()])
    assert np.array_equal(np.flatnonzero(ev == 1), r)


def test_cadence_ignores_turn_steps() -> None:
    left = np.arange(0.0, 20.0, 1.0)
    right = left + 0.5
    base, _ = cadence_steps_per_min(left, right)
    # a pivot at a turn: an extra right strike 0.15 s after a left one
    cad, _ = cadence_steps_per_min(left, np.sort(np.append(right, 10.15)))
    assert base == pytest.approx(120.0) and cad == pytest.approx(120.0)


def test_cadence_definition() -> None:
    left = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    right = np.array([0.5, 1.5, 2.5, 10.5])
    cad, n = cadence_steps_per_min(left, right)
    # alternating intervals of 0.5 s (the 7.5 s pause is left out): 120 steps/min
    assert n == 7
    assert cad == pytest.approx(120.0)


def test_streaming_cadence_equation5() -> None:
    c = CadenceEstimator(100.0)
    assert np.isnan(c.heel_strike(0, 0))
    assert c.heel_strike(50, 1) == pytest.approx(120.0)      # 50 frames = 0.5 s per step
    assert c.heel_strike(150, 1) == pytest.approx(120.0)     # same foot: a stride, two steps


def test_algorithm_classes_are_the_functions(gaitndd_fixture: Path) -> None:
    from kneectl.recognition.gait_events import AdaptiveContactDetection, StepCadence

    rec = read_recording(gaitndd_fixture)
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    fs = rec.sampling_rate_hz
    x = calibrate(lp.raw, lp.available, fs).normalize(lp.raw)
    p = ContactParams()
    left = AdaptiveContactDetection(p).detect(x[:, 0], fs)
    right = AdaptiveContactDetection().detect(x[:, 2], fs)  # default parameters = ContactParams()
    ref = detect_contacts(p, fs, x[:, 0])
    assert np.array_equal(left.rises_, ref.rises) and np.array_equal(left.falls_, ref.falls)
    assert np.array_equal(left.contact_, ref.contact)
    assert np.array_equal(left.rises_s_, ref.rises / fs)
    cad = StepCadence().estimate(left.rises_s_, right.rises_s_)
    assert (cad.cadence_steps_per_min_, cad.n_intervals_) == cadence_steps_per_min(
        left.rises_s_, right.rises_s_)
    assert cad.n_intervals_ > 10
    # Equation 5 per strike equals what the streaming estimator reports at that strike
    est = CadenceEstimator(fs)
    strikes = sorted([(int(k), 0) for k in left.rises_] + [(int(k), 1) for k in right.rises_])
    per_strike = [est.heel_strike(k, foot) for k, foot in strikes]
    streamed = np.array(per_strike[1:])
    ok = ~np.isnan(cad.step_cadence_steps_per_min_)
    assert ok.sum() > 10
    np.testing.assert_allclose(cad.step_cadence_steps_per_min_[ok], streamed[ok], rtol=1e-12)


def test_step_cadence_docstring_example() -> None:
    from kneectl.recognition.gait_events import AdaptiveContactDetection, StepCadence

    assert StepCadence().estimate([0.0, 1.0, 2.0], [0.5, 1.5, 2.5]).cadence_steps_per_min_ == 120.0
    steps = np.tile(np.r_[np.zeros(60), np.ones(60)], 5)
    det = AdaptiveContactDetection().detect(steps, 100.0)
    assert det.rises_.tolist() == [60, 180, 300, 420, 540]
    assert det.falls_.tolist()[:2] == [120, 240]


def test_cadence_ignores_strikes_closer_than_a_step() -> None:
    """Two strikes 0.04 s apart (one contact seen twice: a held NaN burst on a force plate)
    are no step: the recording's cadence was 1500 steps/min; real steps still count."""
    from kneectl.recognition.gait_events import MIN_STEP_S, cadence_steps_per_min

    cad, n = cadence_steps_per_min(np.array([0.96]), np.array([1.00]))
    assert n == 0 and np.isnan(cad)
    cad, n = cadence_steps_per_min(np.array([0.0, 1.2]), np.array([0.6, 1.8]))
    assert n == 3 and cad == pytest.approx(100.0)
    edge = MIN_STEP_S + 1e-9  # a step of exactly the shortest still counts
    assert cadence_steps_per_min(np.array([0.0]), np.array([edge]))[1] == 1
