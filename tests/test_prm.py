"""The PRM's two faces agree exactly, and it behaves on real recordings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kneectl.recognition.config import load_prm_config
from kneectl.recognition.portion import Portion
from kneectl.recognition.prm import PhaseRecognizer, recognize_batch
from kneectl.resources import sample_path
from kneectl.sensing.calibration import calibrate
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.sources import read_recording

AUX_ARGS = ("gyro_shank_sound", "gyro_thigh_prosthetic", "knee_angle", "gyro_yaw_pelvis",
            "thigh_angle")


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
    out = []
    masks = []
    for row, *a in zip(lp.raw.tolist(), *cols, strict=True):
        out.append(pr.step(tuple(row), *a))
        masks.append(pr.last_event_mask)
    assert np.array_equal(np.array(masks, dtype=np.int64), batch.event_masks)
    assert np.array_equal(np.array([o.f for o in out]), batch.f)
    assert np.array_equal(np.array([o.states for o in out]), batch.states)
    assert np.array_equal(np.array([o.phase for o in out]), batch.phase)
    assert np.array_equal(np.array([o.portion for o in out]), batch.portion)
    assert all(type(o.portion) is Portion for o in out)  # the enum, end to end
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
           "gyro_yaw_pelvis": 0.8 * np.sin(2 * np.pi * 0.05 * t),
           "thigh_angle": 0.5 + 0.4 * np.sin(2 * np.pi * 0.07 * t)}
    assert_faces_agree(sample_path(), aux, enable_experimental=True)
    # the stairs-up event from the thigh at the strike is reached, and the rules it feeds
    cfg, rec, lp, cal = _prepare(sample_path(), aux)
    cfg = cfg.model_copy(update={"enable_experimental": True})
    batch, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available, lp.aux)
    from kneectl.recognition.portion import EVENT_BIT

    flexed = (batch.event_masks & EVENT_BIT["THIGH_FLEXED_CONTACT"]) != 0
    assert 0.05 < flexed.mean() < 0.95
    assert {Portion.BGU, Portion.CGU} <= set(batch.portion.tolist())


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
    from kneectl.evaluation.events import match_events

    cfg, rec, lp, cal = _prepare(gaitndd_fixture)
    res, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)
    det = rec.t[res.heel_strike[:, 0]]
    ref = np.loadtxt(gaitndd_fixture.with_suffix(".ts"))[:, 0]
    m = match_events(det, ref, 0.05)
    # misses AND extra detections: firing on every frame, or twice per step, fails
    assert m.fn == 0 and m.fp == 0, m.as_dict()
    assert m.median_abs_dt_s <= 0.010 + 1e-9
    assert np.all(m.dt_s > 0)  # causal: never before the reference (it is at the onset)
    # and one toe-off per stride between strikes
    assert abs(int(res.toe_off[:, 0].sum()) - det.size) <= 1


def test_matching_counts_extra_detections() -> None:
    from kneectl.evaluation.events import match_events, pool

    ref = np.arange(1.0, 11.0)
    every_frame = np.arange(0.0, 12.0, 0.01)
    m = match_events(every_frame, ref, 0.05)
    assert m.recall == 1.0 and m.precision < 0.02
    m2 = match_events(np.concatenate((ref + 0.01, ref + 0.03)), ref, 0.05)
    assert m2.tp == 10 and m2.fp == 10 and np.allclose(m2.dt_s, 0.01)
    m3 = match_events(ref[::2] - 0.02, ref, 0.05)
    assert (m3.tp, m3.fn, m3.fp) == (5, 5, 0) and m3.precision == 1.0
    p = pool([m2, m3])
    assert (p.n_reference, p.tp, p.fp) == (20, 15, 10)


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


def _with_nan_at_frame0(tmp_path: Path) -> Path:
    lines = sample_path().read_text().splitlines()
    parts = lines[0].split("\t")
    parts[1] = "nan"          # left sensor 1 (the heel) at frame 0
    lines[0] = "\t".join(parts)
    parts = lines[2000].split("\t")
    parts[9] = "inf"          # and a right sensor mid-walk
    lines[2000] = "\t".join(parts)
    p = tmp_path / "GaCo01_nan.txt"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_recognize_holds_nonfinite_by_default_and_says_so(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    src = _with_nan_at_frame0(tmp_path)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "recognize", str(src), "--out",
                        str(out), "--no-plot"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "2 non-finite sample(s) held" in r.stderr and "frame 0" in r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["repaired_samples"] == 2
    assert s["nonfinite_samples"]["policy"] == "hold" and s["nonfinite_samples"]["held"] == 2
    assert "frame 0" in s["nonfinite_samples"]["first"]
    # the held recording gives the same strikes as the clean one, give or take the held frames
    clean = tmp_path / "clean"
    r0 = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "recognize", "--out",
                         str(clean), "--no-plot"], capture_output=True, text=True, timeout=300)
    assert r0.returncode == 0 and "non-finite" not in r0.stderr
    s0 = json.loads((clean / "summary.json").read_text())
    assert s0["nonfinite_samples"] == {"policy": "hold", "held": 0}
    assert abs(s["strides"]["left"]["heel_strikes"] - s0["strides"]["left"]["heel_strikes"]) <= 1

    strict = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "recognize", str(src),
                             "--out", str(tmp_path / "strict"), "--nan", "error", "--no-plot"],
                            capture_output=True, text=True, timeout=300)
    assert strict.returncode != 0
    assert "non-finite sample at frame 0" in strict.stderr
    assert "Traceback" not in strict.stderr


def test_streaming_survives_nonfinite_frame0() -> None:
    cfg, rec, lp, cal = _prepare(sample_path())
    raw = lp.raw.copy()
    raw[0, :] = np.nan
    pr = PhaseRecognizer(cfg, cal, rec.sampling_rate_hz, lp.available)
    out = [pr.step(tuple(r)) for r in raw.tolist()]
    assert out[0].sensor_fault and not any(o.sensor_fault for o in out[1:])
    assert all(np.isfinite(o.f).all() for o in out)
    ref = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)[0]
    hs = np.array([o.heel_strike for o in out])
    # after the start-up the strikes are those of the clean recording
    assert np.array_equal(hs[500:], ref.heel_strike[500:])


def test_one_absurd_sample_does_not_blind_the_recognition(tmp_path: Path) -> None:
    """A single 1e9 N glitch on a heel sensor used to set the contact detector's loading range
    for the rest of the recording (no strike of that foot after it); it is held, counted and
    warned about, and the strikes are those of the clean recording."""
    from kneectl.apps.recognize import summary
    from kneectl.resources import sample_path
    from kneectl.runtime.recognition import run_recognition

    rows = np.loadtxt(sample_path())
    clean = run_recognition(sample_path())
    rows[2000, 1] = 1e9  # the left foot's first sensor at 20 s
    f = tmp_path / "spike.txt"
    np.savetxt(f, rows, fmt="%.6g", delimiter="\t")
    run = run_recognition(f)
    assert run.implausible_held == 1 and "frame 2000" in run.implausible_first
    for a, b in zip(run.heel_strike_times, clean.heel_strike_times, strict=True):
        assert np.array_equal(a, b)
    s = summary(run)
    assert s["implausible_samples"]["held"] == 1
    assert any("implausible" in w for w in s["warnings"])


def test_batch_faces_on_no_frames_return_empty_results() -> None:
    """Zero frames are a (degenerate) recording, not an IndexError: the pre-processor and the
    batch PRM return arrays of length 0 with the shapes of a longer run."""
    from kneectl.sensing.calibration import Calibration
    from kneectl.sensing.preprocess import preprocess_batch

    cfg = load_prm_config()
    for compiled in (True, False):
        feats = preprocess_batch(cfg.preprocess, 100.0, np.zeros((0, 4)), compiled=compiled)
        assert feats.f.shape == feats.d3.shape == feats.codes.shape == (0, 4)
    cal = Calibration(zero=(0.0,) * 4, weight=1.0, method="walking_mean", span_s=(0.0, 1.0),
                      rejected_frames=0)
    res, _ = recognize_batch(cfg, cal, 100.0, np.zeros((0, 4)))
    one, _ = recognize_batch(cfg, cal, 100.0, np.ones((1, 4)))
    for name in ("portion", "heel_strike", "toe_off", "contact", "cadence_steps_per_min",
                 "phase"):
        a, b = np.asarray(getattr(res, name)), np.asarray(getattr(one, name))
        assert a.shape == (0, *b.shape[1:]) and a.dtype == b.dtype, name


def test_portion_machine_batch_paths_are_its_step() -> None:
    """The portion machine's compiled batch form (numba) and its transition-jumping form give
    :meth:`step`'s portions, on the event masks of a real walk with every rule on (curve and
    experimental, aux channels synthetic) and on random masks over the same rules."""
    from kneectl.recognition.portion import PortionStateMachine
    from kneectl.recognition.prm.plan import Plan

    cfg, rec, lp, cal = _prepare(sample_path())
    t = rec.t
    aux = {"gyro_shank_sound": 3.0 * np.sin(2 * np.pi * 0.8 * t),
           "gyro_thigh_prosthetic": 1.5 * np.sin(2 * np.pi * 0.8 * t + 1.0),
           "knee_angle": 0.6 + 0.6 * np.sin(2 * np.pi * 0.8 * t + 2.0),
           "gyro_yaw_pelvis": 0.8 * np.sin(2 * np.pi * 0.05 * t)}
    cfg = cfg.model_copy(update={"enable_experimental": True, "enable_curve": True})
    batch, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available, aux)
    plan = Plan(cfg, cal, rec.sampling_rate_hz, lp.available, frozenset(aux), None, None)
    assert len(plan.rules) > 10
    rng = np.random.default_rng(7)
    # random masks: each rule's events together with a chance of 0.3 per frame
    rule_of = rng.integers(0, len(plan.rules), 20000)
    rand = np.array([plan.rules[i].pos for i in rule_of], dtype=np.int64)
    rand[rng.random(20000) < 0.5] = 0
    visited = set()
    for masks in (batch.event_masks, rand):
        sm = PortionStateMachine(plan.rules, plan.initial_portion)
        ref = np.array([sm.step(int(m)) for m in masks], dtype=np.int8)
        visited |= set(ref.tolist())
        for compiled in (True, False):
            got = PortionStateMachine(plan.rules, plan.initial_portion).run(masks, compiled)
            assert got.dtype == np.int8 and np.array_equal(got, ref), compiled
    assert len(visited) >= 6  # the random masks walk through many portions


def test_held_values_compiled_and_numpy_agree() -> None:
    """The batch PRM's held values (a value decided at an event frame, held until the next):
    the compiled copy loop equals the NumPy running-maximum form, with repeated frames (the
    last counts), events at the first and the last frame, and none."""
    from kneectl.recognition.prm.batch import _held

    rng = np.random.default_rng(3)
    n = 500
    cases = [np.sort(rng.choice(n, 40, replace=False)), np.array([0, 0, 7, 7, 7, n - 1]),
             np.array([n - 1]), np.array([], dtype=np.int64), np.array([3, 3])]
    for frames in cases:
        frames = frames.astype(np.int64)
        for values, fill in ((rng.normal(size=frames.size), np.nan),
                             (rng.integers(0, 9, frames.size), 0),
                             (rng.random(frames.size) > 0.5, False)):
            a = _held(n, frames, values, fill, compiled=True)
            b = _held(n, frames, values, fill, compiled=False)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (frames, values)


def test_faces_agree_on_non_finite_raw_samples() -> None:
    """Non-finite raw pressures given to the PRM itself (not through a reader's hold): both
    faces hold each sensor's last finite sample (its calibrated zero before any), so +-inf and
    NaN anywhere, frame 0 included, give the same outputs (the batch face made inf a huge
    finite value and NaN zero)."""
    cfg, rec, lp, cal = _prepare(sample_path())
    raw = lp.raw.copy()
    raw[0, 2] = np.inf
    raw[100, 0] = -np.inf
    raw[200, 1] = np.nan
    raw[500:550, 3] = np.nan
    raw[900, :] = np.inf
    batch, _ = recognize_batch(cfg, cal, rec.sampling_rate_hz, raw, lp.available)
    pr = PhaseRecognizer(cfg, cal, rec.sampling_rate_hz, lp.available, frozenset())
    out = [pr.step(tuple(r)) for r in raw.tolist()]
    assert np.array_equal(np.array([o.f for o in out]), batch.f)
    assert np.array_equal(np.array([o.portion for o in out]), batch.portion)
    assert np.array_equal(np.array([o.heel_strike for o in out]), batch.heel_strike)
    assert np.array_equal(np.array([o.cadence_steps_per_min for o in out]),
                          batch.cadence_steps_per_min, equal_nan=True)
    assert np.isfinite(batch.f).all()
