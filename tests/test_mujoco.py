"""The Open-Source Leg in MuJoCo (kneectl.devices.osl_mujoco): the walking pattern, the sensor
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

from kneectl.devices.device import Command, GaitState
from kneectl.errors import ConfigError, InputError

mujoco = pytest.importorskip("mujoco", reason="the mujoco extra is not installed "
                                              "(pip install 'kneectl[mujoco]')")
pytest.importorskip("myo_sim", reason="myo-sim (the OSL model) is not installed")

from kneectl.devices import osl_mujoco as om  # noqa: E402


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
    for text, field in (("[insoles]\nheel_site = 0.8\nmp_site = 0.7\n", "insoles.heel_site"),
                        ("[gait]\nknee_knots = [[0.9, 3.0], [0.1, 80.0]]\n", "gait.knee_knots"),
                        ("[gait]\nknee_knots = [[0.0, 3.0], [0.5, 1e6]]\n", "gait.knee_knots"),
                        ("[gait]\nsound_knee_knots = [[0.5, 3.0], [0.1, 5.0]]\n",
                         "gait.sound_knee_knots"),
                        ("[gait]\nstance_share = 0.51\nheel_rise_at = 0.55\n",
                         "gait.heel_rise_at"),
                        ("[model]\nintegrator = \"rk5\"\n", "model.integrator"),
                        ("[insoles]\nrate_hz = 7\n", "insoles.rate_hz")):
        bad.write_text(text)
        with pytest.raises(ConfigError, match=rf"mj\.toml: field '{field}'"):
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


def test_the_sound_leg_is_preloaded_in_its_stance_only(walked: om.OSLMuJoCo) -> None:
    """The servos follow the pattern solved with the sound foot's stance targets
    ``sound_stance_depth_m`` below the floor: the set points put the sound heel at least 1 cm
    into the floor in its mid stance, and equal the pattern while the sound foot swings."""
    pat = walked.pattern
    assert pat is not None
    g = walked.cfg.gait
    assert g.sound_stance_depth_m > 0
    for k in range(pat.n):
        u = (k / pat.n - 0.5) % 1.0  # the sound foot's phase (its heel strike at 0.5)
        if u >= g.stance_share + 0.02:
            assert np.abs(pat.preload[k]).max() < 1e-3, k
    k = int((0.5 + 0.3) * pat.n) % pat.n  # the sound foot's mid stance
    r = pat._residual(pat.setpoints[k], k / pat.n)  # against the floor targets
    assert r[1] < -0.01  # the sound heel's height error: below the floor
    assert abs(pat._residual(pat.table[k], k / pat.n)[1]) < 0.02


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


# -- the peer and docs/mujoco.md ---------------------------------------------------------------
DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_vendored_fsm_is_the_wheels_file() -> None:
    import hashlib

    from kneectl.evaluation.mujoco_peer import VENDOR, VENDOR_SHA256

    assert hashlib.sha256(VENDOR.read_bytes()).hexdigest() == VENDOR_SHA256
    assert VENDOR_SHA256 in (VENDOR.parent / "README.md").read_text()
    assert "Apache License" in (VENDOR.parent / "LICENSE").read_text()


def test_osl_fsm_runs_behind_the_same_device(tmp_path: Path) -> None:
    from kneectl.evaluation.mujoco_peer import STATES, run_osl_fsm

    s = run_osl_fsm(tmp_path, 2.0)
    assert s["frames"] == 2000 and s["stop_reason"] == "duration"
    assert set(s["time_in_state_s"]) == set(STATES)
    assert sum(s["time_in_state_s"].values()) == pytest.approx(2.0)
    peer = pq.read_table(tmp_path / "peer.parquet")
    assert peer.num_rows == 2000
    # its torques are the FSM's impedance law, within the OSL's peak
    assert float(np.max(np.abs(peer.column("knee_torque_nm").to_numpy()))) <= 142.3
    assert json.loads((tmp_path / "summary.json").read_text())["controller"] == "osl-fsm"


def test_cli_osl_fsm_only_on_mujoco(tmp_path: Path) -> None:
    r = _kneectl("run", "--controller", "osl-fsm", "--duration", "1", "--out",
                 str(tmp_path / "o"))
    assert r.returncode == 2 and "only with --device mujoco" in r.stderr


def test_mujoco_doc_is_rendered_from_its_results() -> None:
    from kneectl.reports.mujoco import ROWS, render

    res = json.loads((DOCS / "mujoco.json").read_text())
    assert [r["controller"] for r in res["rows"]] == list(ROWS)
    assert (DOCS / "mujoco.md").read_text(encoding="utf-8") == render(res)


def test_mujoco_doc_is_from_the_present_device_and_config() -> None:
    from kneectl.reports.mujoco import provenance

    want = json.loads((DOCS / "mujoco.json").read_text())["provenance"]
    got = provenance()
    # the device's code and configuration: regenerate docs/mujoco.md (make mujoco-doc)
    assert got["osl_mujoco.py"] == want["osl_mujoco.py"]
    assert got["mujoco.toml"] == want["mujoco.toml"]
    if got["myo-sim"] == want["myo-sim"]:
        assert got["model"] == want["model"]


def test_mujoco_doc_rows_reproduce(tmp_path: Path) -> None:
    """Re-run every row; only on the simulator build and machine that made the document
    (a contact-rich 30 s simulation is not bit-stable across CPUs and MuJoCo builds)."""
    from kneectl.reports.mujoco import DURATION_S, ROWS, provenance, row_figures, run_row

    res = json.loads((DOCS / "mujoco.json").read_text())
    p = provenance()
    if (p["machine"], p["mujoco"]) != (res["provenance"]["machine"],
                                       res["provenance"]["mujoco"]):
        pytest.skip(f"docs/mujoco.json was made on {res['provenance']['machine']} with MuJoCo "
                    f"{res['provenance']['mujoco']}; this is {p['machine']}, {p['mujoco']}")
    for name, want in zip(ROWS, res["rows"], strict=True):
        got = row_figures(name, run_row(name, tmp_path / name, DURATION_S))
        for k in want:
            if k != "compute_us_p50":
                assert got[k] == want[k], (name, k, got[k], want[k])


def _fault_kinds() -> list[tuple[str, str]]:
    from kneectl.runtime.faults import list_faults

    return [(ln.split("\t")[0], ln.split("-> ")[1].split("\t")[0]) for ln in list_faults()]


@pytest.mark.parametrize(("kind", "code"), _fault_kinds())
def test_every_fault_kind_works_on_the_mujoco_device(tmp_path: Path, kind: str,
                                                     code: str) -> None:
    from kneectl.evaluation.closed_loop import run_closed_loop
    from kneectl.runtime.faults import parse_injection

    _res, s = run_closed_loop(None, None, None, device="mujoco", duration_s=4.2, out=tmp_path,
                              injections=[parse_injection(f"{kind}@3")])
    assert s["stop_reason"] == "duration"
    assert code in s["hazard_codes"], (kind, s["hazard_codes"])
    faults = [json.loads(ln) for ln in (tmp_path / "faults.jsonl").read_text().splitlines()]
    assert any(f["code"] == code and f["t"] >= 3.0 for f in faults)


def test_a_blow_up_mujoco_resets_quietly_ends_the_run() -> None:
    """MuJoCo resets a state with huge velocities to the model's start and goes on: the device
    must not carry on from there."""
    from kneectl.errors import PlantDivergedError

    dev = om.OSLMuJoCo(1000.0)
    dev.start()
    _run(dev, 0.2, kp=2000.0)
    dev.data.qvel[:] = 1e12
    with pytest.raises(PlantDivergedError, match="bad"):
        _run(dev, 0.05, kp=2000.0)


def test_nan_ankle_torque_applies_none() -> None:
    dev = om.OSLMuJoCo(1000.0)
    dev.start()
    dev.ankle_torque_override_nm = float("nan")
    f = dev.read()
    dev.write(Command(f.t, 0.0, 0.0, 0.0, 0.0, False, GaitState()))
    assert dev.data.ctrl[dev._ankle_a] == 0.0


@pytest.mark.parametrize("args", [
    ["--rate", "0"], ["--mass", "0"], ["--inject-nan-at", "0.5"], ["--window", "0:1"],
    ["--leg", "rig"], ["--regulator", "adaptive"], ["--duration", "1e8"]])
def test_cli_osl_fsm_refuses_kneectl_options(tmp_path: Path, args: list[str]) -> None:
    r = _kneectl("run", "--device", "mujoco", "--controller", "osl-fsm", "--duration", "1",
                 "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2, r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1


def test_cli_mujoco_refuses_realtime_and_huge_durations(tmp_path: Path) -> None:
    for args in (["--realtime"], ["--duration", "1e8"]):
        r = _kneectl("run", "--device", "mujoco", "--out", str(tmp_path / "o"), *args)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr


def test_runs_in_one_folder_leave_no_stale_outputs(tmp_path: Path) -> None:
    from kneectl.evaluation.closed_loop import run_closed_loop
    from kneectl.evaluation.mujoco_peer import run_osl_fsm

    run_closed_loop(None, None, None, device="mujoco", duration_s=0.5, out=tmp_path)
    assert (tmp_path / "loop.parquet").exists()
    run_osl_fsm(tmp_path, 0.5)
    assert not (tmp_path / "loop.parquet").exists() and (tmp_path / "peer.parquet").exists()
    run_closed_loop(None, None, None, device="mujoco", duration_s=0.5, out=tmp_path)
    assert not (tmp_path / "peer.parquet").exists()


def test_cli_mujoco_run_has_pictures_or_says_why(tmp_path: Path) -> None:
    import ctypes.util

    out = tmp_path / "pic"
    r = _kneectl("run", "--device", "mujoco", "--duration", "2", "--out", str(out))
    assert r.returncode in (0, 3), r.stderr
    pictures = json.loads((out / "summary.json").read_text())["pictures"]
    if pictures == "frames.png":
        assert (out / "frames.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert "The simulated walk" in (out / "report.html").read_text()
    else:
        assert pictures.startswith("no pictures:") and "no pictures" in r.stderr
        # where Mesa's off-screen library is installed (CI installs it), there are pictures
        assert ctypes.util.find_library("OSMesa") is None, pictures


def test_no_gl_is_one_clear_note(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from kneectl.apps.mujoco_frames import render_strip
    from kneectl.evaluation.mujoco_outcomes import save_snapshots

    dev = om.OSLMuJoCo(1000.0)
    dev.start()
    _run(dev, 0.3, kp=2000.0)
    assert save_snapshots(tmp_path / "s.npz", dev, lambda t: ("x", "tab:gray"))
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    why = render_strip(tmp_path / "s.npz", tmp_path / "f.png")
    assert why is not None and why.startswith("no pictures:") and "\n" not in why
    assert not (tmp_path / "f.png").exists()


def test_cli_mujoco_checks_fault_times_before_starting_the_model(tmp_path: Path) -> None:
    r = _kneectl("run", "--device", "mujoco", "--inject", "nan@50", "--duration", "2",
                 "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "outside it" in r.stderr
