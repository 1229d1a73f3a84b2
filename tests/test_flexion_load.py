"""The graded flexion under load (issue 21 item 4): the figure, its two faces, and the stance
envelope's pre-swing knot that stops swings started on a loaded foot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kneectl.evaluation.flexion_load import (
    FLEXED_LANDING_FLEXION_DEG,
    LOADED_SWING_FLEXION_DEG,
    FlexionUnderLoad,
    flexion_under_load,
)
from kneectl.runtime.safety import SafetyLimits, load_safety_config, stance_envelope_rad

BW = 700.0


def _stride(t0: float, swing_load_bw: float, landing_knee_deg: float) -> tuple[np.ndarray, ...]:
    """One synthetic stride at 1 kHz: stance (loaded, knee 5-15 deg), pre-swing (the load
    falls to ``swing_load_bw`` while the knee flexes to 60 deg), swing (unloaded), and a
    landing whose load rises through 0.25 body weight with the knee at
    ``landing_knee_deg``."""
    n = 1000
    t = t0 + np.arange(n) / 1000.0
    load = np.full(n, 0.8)
    knee = np.full(n, 10.0)
    # pre-swing: 500-580, load 0.8 -> swing_load_bw, knee 10 -> 35; then 580-600 the knee
    # flexes on to 60 deg on that load (the swing's start)
    load[500:580] = np.linspace(0.8, swing_load_bw, 80)
    knee[500:580] = np.linspace(10.0, 35.0, 80)
    load[580:600] = swing_load_bw
    knee[580:600] = np.linspace(35.0, 60.0, 20)
    # swing: 600-900, unloaded, the knee back to the landing angle
    load[600:900] = 0.0
    knee[600:900] = np.linspace(60.0, landing_knee_deg, 300)
    # landing: 900-1000, the load rising 0 -> 0.8, the knee extending from the landing angle
    load[900:] = np.linspace(0.0, 0.8, 100)
    knee[900:] = np.linspace(landing_knee_deg, 5.0, 100)
    return t, knee, load * BW


def test_a_swing_on_an_unloaded_foot_and_a_straight_landing_count_nothing() -> None:
    t, k, f = _stride(0.0, 0.0, 5.0)
    r = flexion_under_load(t, k, f, BW)
    assert r["loaded_swing_starts"] == 0 and r["flexed_landings"] == 0 and r["worst"] == []


def test_a_swing_on_a_tenth_of_the_body_and_a_flexed_landing_are_counted() -> None:
    t, k, f = _stride(0.0, 0.15, 45.0)
    r = flexion_under_load(t, k, f, BW)
    assert r["loaded_swing_starts"] == 1
    assert r["flexed_landings"] == 1
    kinds = {w["kind"] for w in r["worst"]}
    assert kinds == {"loaded_swing_start", "flexed_landing"}
    land = next(w for w in r["worst"] if w["kind"] == "flexed_landing")
    assert land["knee_deg"] >= FLEXED_LANDING_FLEXION_DEG and land["load_bw"] >= 0.25
    swing = next(w for w in r["worst"] if w["kind"] == "loaded_swing_start")
    assert swing["knee_deg"] >= LOADED_SWING_FLEXION_DEG and swing["load_bw"] >= 0.10
    # graded: time with the knee at 35 deg or more under 0.10-0.25 body weight is there
    assert r["time_s"]["0.10-0.25"][">=35deg"] > 0
    assert r["max_flexion_deg"]["0.10-0.25"] > 40


def test_chunked_and_whole_agree_exactly() -> None:
    parts = [_stride(i * 1.0, 0.05 * i, 10.0 * i) for i in range(6)]
    t = np.concatenate([p[0] for p in parts])
    k = np.concatenate([p[1] for p in parts])
    f = np.concatenate([p[2] for p in parts])
    k[1234] = math.nan  # a lost knee reading counts in no cell
    f[2345] = math.nan  # a lost force counts as unloaded
    whole = flexion_under_load(t, k, f, BW)
    rng = np.random.default_rng(3)
    cuts = np.sort(rng.choice(np.arange(1, t.size), 17, replace=False))
    g = FlexionUnderLoad(BW)
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size], strict=True):
        g.add(t[a:b], k[a:b], f[a:b])
    assert g.finish() == whole
    assert whole["loaded_swing_starts"] > 0 and whole["flexed_landings"] > 0


def test_a_load_dithering_about_the_threshold_is_one_landing() -> None:
    t, k, f = _stride(0.0, 0.0, 45.0)
    f[950:960] = np.where(np.arange(10) % 2, 0.26, 0.24) * BW  # 0.24/0.26 alternating
    f[960:] = np.maximum(f[960:], 0.26 * BW)
    k[950:960] = 40.0
    r = flexion_under_load(t, k, f, BW)
    assert r["flexed_landings"] == 1


def test_the_worst_events_are_bounded() -> None:
    parts = [_stride(i * 1.0, 0.2, 50.0 + i * 0.1) for i in range(40)]
    t, k, f = (np.concatenate([p[j] for p in parts]) for j in range(3))
    r = flexion_under_load(t, k, f, BW)
    assert r["flexed_landings"] == 40 and len(r["worst"]) == 5
    assert [w["knee_deg"] for w in r["worst"]] == sorted((w["knee_deg"] for w in r["worst"]),
                                                         reverse=True)


def test_the_envelope_caps_the_set_point_at_35_deg_on_a_tenth_of_the_body() -> None:
    lim = load_safety_config().limits
    top = lim.max_angle_rad
    assert stance_envelope_rad(0.1, lim, top) == pytest.approx(lim.preswing_max_flexion_rad)
    assert math.degrees(stance_envelope_rad(0.1, lim, top)) <= 35.0
    # the old envelope (linear from 15 deg at 0.3 to none at 0.05) allowed 99 deg here
    assert math.degrees(stance_envelope_rad(0.15, lim, top)) < 40.0
    assert stance_envelope_rad(0.3, lim, top) == lim.stance_max_flexion_rad
    assert stance_envelope_rad(0.05, lim, top) == top
    loads = np.linspace(0.0, 0.5, 501)
    caps = np.array([stance_envelope_rad(x, lim, top) for x in loads])
    assert (np.diff(caps) <= 1e-12).all()  # more load, never more flexion allowed


def test_the_pre_swing_knot_is_validated() -> None:
    with pytest.raises(ValueError, match="envelope_preswing_load"):
        SafetyLimits(envelope_preswing_load=0.4)
    with pytest.raises(ValueError, match="preswing_max_flexion_rad"):
        SafetyLimits(preswing_max_flexion_rad=0.1)


def test_no_swing_starts_on_a_loaded_foot_on_gaco09(shared_data: Path) -> None:
    """GaCo09_01 at its subject's 64 kg, prosthesis on the right: 4 swings started with
    0.10-0.12 body weight on the foot before the envelope's pre-swing knot; none now, and the
    swing flexion a toe needs is kept."""
    from kneectl.evaluation.closed_loop import run_closed_loop
    from kneectl.recognition.config import load_prm_config

    f = shared_data / "physionet-gaitpdb" / "GaCo09_01.txt"
    prm = load_prm_config().model_copy(update={"prosthetic_side": "right"})
    s = run_closed_loop(f, 64.0, None, prm=prm)[1]
    fl = s["flexion_under_load"]
    assert fl["loaded_swing_starts"] == 0, fl["worst"]
    assert fl["flexed_landings"] == 0, fl["worst"]
    assert not s["buckled"]
    assert s["knee_swing_peak_flexion_median_deg"] >= 55.0


def test_broken_readings_count_as_none_and_a_crossing_over_a_lost_sample_counts() -> None:
    """Red team: an infinite knee reading had made a loaded swing start at inf deg (and
    summary.json invalid JSON); a knee passing 40 deg across a lost sample was not counted."""
    t = np.arange(4) * 0.001
    f = np.full(4, 500.0)
    r = flexion_under_load(t, np.array([38.0, math.inf, 45.0, 45.0]), f, BW)
    assert r["loaded_swing_starts"] == 1 and r["worst"][0]["knee_deg"] == 45.0
    assert all(v is None or math.isfinite(v) for v in r["max_flexion_deg"].values())
    r = flexion_under_load(t, np.array([38.0, math.nan, 45.0, 45.0]), f, BW)
    assert r["loaded_swing_starts"] == 1
    r = flexion_under_load(t, np.array([38.0, 45.0, 45.0, 45.0]),
                           np.array([500.0, math.inf, -math.inf, 500.0]), BW)
    assert all(math.isfinite(w["load_bw"]) for w in r["worst"])
    # chunked across the lost sample: the same
    g = FlexionUnderLoad(BW)
    g.add(t[:2], np.array([38.0, math.nan]), f[:2])
    g.add(t[2:], np.array([45.0, 45.0]), f[2:])
    assert g.finish() == flexion_under_load(t, np.array([38.0, math.nan, 45.0, 45.0]), f, BW)
    # plain lists are arrays too
    assert flexion_under_load([0.0, 0.001], [38.0, 45.0], [500.0, 500.0],  # type: ignore[arg-type]
                              BW)["loaded_swing_starts"] == 1
