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
@pytest.mark.parametrize("method", ["adaptive", "patent_eq6"])
def test_detector_faces_agree(gaitndd_fixture: Path, method: str, fast: bool) -> None:
    if fast:
        pytest.importorskip("numba", reason="compiled fast path needs numba")
    rec = read_recording(gaitndd_fixture)
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    x = calibrate(lp.raw, lp.available, rec.sampling_rate_hz).normalize(lp.raw)
    p = ContactParams(method=method)  # type: ignore[arg-type]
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
