"""The Open-Source Leg in MuJoCo (kneectl.plant.osl_mujoco): the walking pattern, the sensor
frame, the simulator's truth, a knee that gives way dropping the body, bad configuration.

Needs the ``mujoco`` extra (mujoco + myo-sim); skips with the reason where it is missing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from kneectl.errors import ConfigError, InputError
from kneectl.plant.device import Command, GaitState

mujoco = pytest.importorskip("mujoco", reason="the mujoco extra is not installed "
                                              "(pip install 'kneectl[mujoco]')")
pytest.importorskip("myo_sim", reason="myo-sim (the OSL model) is not installed")

from kneectl.plant import osl_mujoco as om  # noqa: E402


@pytest.fixture(scope="module")
def cfg() -> om.MuJoCoConfig:
    return om.load_mujoco_config()


def _run(dev: om.OSLMuJoCo, seconds: float, kp: float | None) -> None:
    """Step the device with a PD knee on the pattern's nominal knee (None: no torque)."""
    knots = dev.cfg.gait.knee_knots
    for _ in range(int(seconds * dev.rate)):
        f = dev.read()
        target = om.knee_nominal_rad(knots, dev._phase_cycles)
        tau = 0.0 if kp is None else kp * (target - f.knee_angle_rad) \
            - 0.03 * kp * f.knee_velocity_rad_s
        dev.write(Command(f.t, tau, target, target, 0.0, False, GaitState()))


def test_knee_nominal_is_periodic_and_hits_its_knots(cfg: om.MuJoCoConfig) -> None:
    knots = cfg.gait.knee_knots
    for u, deg in knots:
        assert math.degrees(om.knee_nominal_rad(knots, u)) == pytest.approx(deg)
    assert om.knee_nominal_rad(knots, 0.3) == pytest.approx(om.knee_nominal_rad(knots, 1.3))


def test_foot_targets_stance_keeps_the_foot_on_the_floor(cfg: om.MuJoCoConfig) -> None:
    g = cfg.gait
    for u in np.linspace(0, g.stance_share, 30, endpoint=False):
        heel, toe, stance = om.foot_targets(g, float(u), 0.22, 0.2)
        assert stance
        assert min(heel[1], toe[1]) == pytest.approx(0.0, abs=1e-12)
    # in stance the contact point moves back at the pelvis's speed (the foot stays put)
    h0, _, _ = om.foot_targets(g, 0.15, 0.22, 0.2)
    h1, _, _ = om.foot_targets(g, 0.25, 0.22, 0.2)
    assert h0[0] - h1[0] == pytest.approx(0.1 * g.stride_m)
    for u in np.linspace(g.stance_share + 0.01, 0.99, 30):
        heel, toe, stance = om.foot_targets(g, float(u), 0.22, 0.2)
        assert not stance and min(heel[1], toe[1]) > 0.0


def test_bad_config_names_the_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "mj.toml"
    bad.write_text("[gait]\ncycle_s = -1\n")
    with pytest.raises(ConfigError, match=r"mj\.toml: field 'gait\.cycle_s'"):
        om.load_mujoco_config(bad)
    bad.write_text("[insoles]\nheel_site = 0.8\nmp_site = 0.7\n")
    with pytest.raises(InputError, match="heel_site"):
        om.load_mujoco_config(bad)


def test_a_model_file_that_does_not_load_is_one_input_error(tmp_path: Path) -> None:
    bad = tmp_path / "model.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(InputError, match="cannot load"):
        om.OSLMuJoCo(1000.0, model_path=bad).start()
    with pytest.raises(InputError, match="no such model"):
        om.OSLMuJoCo(1000.0, model_path=tmp_path / "absent.xml").start()


def test_rate_must_divide_the_time_step_and_the_insoles() -> None:
    with pytest.raises(InputError, match="whole number"):
        om.OSLMuJoCo(300.0)


@pytest.fixture(scope="module")
def walked() -> om.OSLMuJoCo:
    dev = om.OSLMuJoCo(1000.0)
    dev.start()
    _run(dev, 5.0, kp=2000.0)
    return dev


def test_pattern_reaches_its_targets(walked: om.OSLMuJoCo) -> None:
    assert walked.pattern is not None
    # threshold fixed before measuring: every phase's targets within 2 cm
    assert float(walked.pattern.residual_m.max()) < 0.02


def test_walk_moves_forward_and_loads_both_feet(walked: om.OSLMuJoCo) -> None:
    tr = walked.truth()
    assert set(tr) == set(om.TRUTH_COLUMNS)
    assert len(tr["t"]) == 5000
    assert tr["gait_cycles"][-1] > 2.5
    late = tr["t"] > 3.0
    bw = walked.body_weight_n
    # each foot carries at least 60 % of the body weight at some time of each late cycle
    assert tr["grf_left_n"][late].max() > 0.6 * bw
    assert tr["grf_right_n"][late].max() > 0.6 * bw
    # over the late cycles the legs carry the body (the harness's 20 % at most, on average
    # much less)
    assert np.mean(tr["grf_left_n"][late] + tr["grf_right_n"][late]) > 0.8 * bw
    assert tr["pelvis_height_m"].min() > walked.cfg.outcome.fall_height_m


def test_sensor_frame_is_finite_and_quantized(walked: om.OSLMuJoCo) -> None:
    f = walked.read()
    assert len(f.pressures) == 4 and all(p >= 0 and p == round(p) for p in f.pressures)
    q = 2 * math.pi / (1 << walked.cfg.sensors.encoder_bits)
    assert f.knee_angle_rad / q == pytest.approx(round(f.knee_angle_rad / q), abs=1e-9)
    for v in (f.knee_velocity_rad_s, f.thigh_angle_rad, f.gyro_thigh_rad_s):
        assert math.isfinite(v)


def test_the_prosthetic_foot_load_answers_the_knee(walked: om.OSLMuJoCo) -> None:
    """The foot force is a consequence of the knee, not replayed: a knee held at 35 deg of
    flexion takes less of the body's weight than one on the nominal curve (measured: 0.67
    against 1.43 body weights at the peak). The guided human then leans on the sound leg;
    the pelvis hardly drops: a known limit of this human side)."""
    dev = om.OSLMuJoCo(1000.0)
    dev.start()
    for _ in range(4000):
        f = dev.read()
        tau = 2000.0 * (0.6 - f.knee_angle_rad) - 60.0 * f.knee_velocity_rad_s
        dev.write(Command(f.t, tau, 0.6, 0.6, 0.0, False, GaitState()))
    bw = dev.body_weight_n
    flexed = dev.truth()
    nominal = walked.truth()
    peak_flexed = flexed["grf_right_n"][flexed["t"] > 2.5].max() / bw
    peak_nominal = nominal["grf_right_n"][nominal["t"] > 2.5].max() / bw
    assert peak_flexed < 0.8 * peak_nominal


def test_non_finite_torque_applies_none_and_actuator_fault_scales(cfg: om.MuJoCoConfig) -> None:
    dev = om.OSLMuJoCo(1000.0)
    dev.start()
    f = dev.read()
    dev.write(Command(f.t, float("nan"), 0.0, 0.0, 0.0, False, GaitState()))
    assert dev.applied_knee_nm == 0.0
    dev.actuator_gain = lambda t: 0.5
    dev.write(Command(f.t, 40.0, 0.0, 0.0, 0.0, False, GaitState()))
    assert dev.applied_knee_nm == pytest.approx(20.0)
    dev.write(Command(f.t, 1e6, 0.0, 0.0, 0.0, False, GaitState()))
    assert dev.applied_knee_nm == pytest.approx(dev._knee_peak)   # the motor's limit


def test_same_seed_same_run() -> None:
    a, b = om.OSLMuJoCo(1000.0, seed=3), om.OSLMuJoCo(1000.0, seed=3)
    a.start()
    b.start()
    _run(a, 0.8, kp=2000.0)
    _run(b, 0.8, kp=2000.0)
    assert a.read() == b.read()


# -- the outcomes and the CLI ------------------------------------------------------------------
def test_onsets_merge_short_breaks_and_skip_the_unseen_first() -> None:
    from kneectl.evaluation.mujoco_outcomes import onsets

    t = np.arange(0, 3, 0.01)
    on = np.zeros(t.size, dtype=bool)
    on[:20] = True          # on from the start: its onset is not seen
    on[50:100] = True       # a contact ...
    on[103:130] = True      # ... broken for 30 ms: the same contact
    on[200:250] = True      # the next one, 0.7 s later
    assert np.allclose(onsets(t, on), [0.5, 2.0])
    assert onsets(t, np.zeros(0, dtype=bool)).size == 0


def _kneectl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=600)


def test_cli_run_on_the_mujoco_device_writes_outcomes(tmp_path: Path) -> None:
    out = tmp_path / "mj"
    r = _kneectl("run", "--device", "mujoco", "--duration", "4", "--out", str(out))
    # 3: the knee buckled (the run's outputs are written first); both are outcomes
    assert r.returncode in (0, 3), r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["device"] == "mujoco-osl" and s["frames"] == 4000
    for k in ("fell", "pelvis_min_height_m", "strides", "buckled", "strikes"):
        assert k in s
    st = s["strikes"]["prosthetic"]
    assert set(st) == {"prm", "raw_threshold"}
    assert st["prm"]["reference"] >= 1
    truth = pq.read_table(out / "truth.parquet")
    assert truth.num_rows == 4000 and set(truth.column_names) == set(om.TRUTH_COLUMNS)
    assert "mujoco: fell" in r.stdout


@pytest.mark.parametrize("args", [
    ["some.csv"], ["--mass", "80"], ["--leg", "rig"], ["--inject-nan-at", "1"],
    ["--side", "left"]])
def test_cli_mujoco_refuses_what_does_not_apply(tmp_path: Path, args: list[str]) -> None:
    r = _kneectl("run", "--device", "mujoco", "--duration", "1", "--out", str(tmp_path / "o"),
                 *args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr
