"""The closed loop and the safety supervisor; the runtime: controller, devices, loop, log,
stops, replay."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from kneectl.devices.device import Command, DeviceWrapper, SensorFrame
from kneectl.evaluation.closed_loop import run_closed_loop
from kneectl.runtime.compose import (
    Insoles,
    build_controller,
    calibration_of,
    load_calibration,
    sim_device,
    write_calibration,
)
from kneectl.runtime.config import LoopConfig, RuntimeConfig, SimSensorConfig
from kneectl.runtime.faults import Injection
from kneectl.runtime.log import read_log
from kneectl.runtime.loop import run_loop
from kneectl.runtime.replay import replay_run
from kneectl.runtime.safety import SafetyConfig, SafetySupervisor, load_safety_config
from kneectl.runtime.session import run_session

RATE = 1000  # control periods per second (the default)
FS = 100  # the bundled recording's pressure samples per second
IDEAL = RuntimeConfig(sim=SimSensorConfig(encoder_bits=0, velocity_noise_rad_s=0.0,
                                          moment_noise_nm=0.0, force_noise_n=0.0,
                                          gyro_noise_rad_s=0.0))


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=timeout)


def _tolerant_safety() -> SafetyConfig:
    """The packaged thresholds with an overrun budget no loaded machine exhausts (for tests
    about decisions, not about the machine)."""
    c = load_safety_config()
    return c.model_copy(update={"thresholds": c.thresholds.model_copy(
        update={"overrun_budget": 10**6})})


def _safe_state_codes(summary: dict) -> set[str]:
    """Hazards that took the knee into the safe state (rejected events do not)."""
    return set(summary["hazard_codes"]) - {"implausible_event"}


def test_closed_loop_on_bundled_recording_tracks_without_faults() -> None:
    # measured: rig 0.88 deg, walking leg 1.0 deg against the set point
    for leg, rms_max in (("rig", 1.5), ("walking", 1.5)):
        res, summary = run_closed_loop(None, None, None, leg=leg)
        assert _safe_state_codes(summary) == set(), leg
        assert res.rms_error_deg < rms_max, leg
        assert not summary["buckled"] and summary["stop_reason"] == "end_of_input"
        assert res.knee_deg.max() > 40  # it walks: swing flexion is reached
        assert not res.safe_state.any()
    assert res.thigh_deg is not None and res.grf_vertical_n is not None
    # the thigh swings like a walking thigh, the foot carries the body weight in stance
    walking = res.t > 3.0
    assert 30 < np.ptp(res.thigh_deg[walking]) < 45
    assert 0.9 * 83 * 9.81 < res.grf_vertical_n.max() < 1.5 * 83 * 9.81
    assert 0.3 < np.mean(res.grf_vertical_n[walking] > 0) < 0.8  # stance share of the time


def test_injected_nan_drives_to_safe_state_is_logged_and_recovers() -> None:
    res, summary = run_closed_loop(None, 70.0, 12.0, leg="rig")
    f = [x for x in summary["faults"] if x["code"] == "sensor_nonfinite"]
    assert [x["event"] for x in f] == ["start", "end"] and f[0]["t"] == 12.0
    k = int(12.0 * 100)
    assert not res.safe_state[k - 1] and res.safe_state[k]
    # held (or extended) while the hazard lasts; normal control after 0.5 s of healthy frames
    assert not res.safe_state[k + 200:].any()


def test_permanent_fault_holds_the_walking_leg_under_load() -> None:
    res, summary = run_closed_loop(None, None, None, leg="walking",
                                   injections=[Injection("nan", 12.0, 100.0, "fr3")])
    k = int(12.0 * 100)
    assert res.safe_state[k:].all()
    # the amputee walks on with the knee locked: under body weight it never flexes past the
    # stance range, and in the air it is extended before the next landing
    bw = 83 * 9.81
    loaded = res.grf_vertical_n[k:] >= 0.5 * bw
    assert res.knee_deg[k:][loaded].max() < 25.0
    assert not summary["buckled"]


def test_walking_leg_on_whole_gaitpdb_recordings(shared_data: Path) -> None:
    # the three that buckled first without the TG's contact gate: a turn, a stop, a PD shuffle
    for name in ("GaCo02_01.txt", "GaCo06_01.txt", "GaPt07_01.txt"):
        res, summary = run_closed_loop(shared_data / "physionet-gaitpdb" / name, 70.0, None)
        assert summary["stop_reason"] == "end_of_input", name
        assert res.rms_error_deg < 2.0, name
        # measured 3-7 %: bursts at weight acceptance and pre-swing
        assert summary["knee_torque_saturated_s"] < 0.1 * summary["duration_s"], name
        # whatever the TG does, the supervisor keeps a loaded knee from folding
        assert summary["knee_max_flexion_while_flexing_under_load_deg"] < 45.0, name
        assert summary["safe_state_s"] < 0.02 * summary["duration_s"], name
        assert not summary["buckled"], name


def test_walking_leg_needs_total_foot_forces(gaitndd_fixture: Path, tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", str(gaitndd_fixture),
                        "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1 and "--leg rig" in r.stderr


def test_supervisor_trips_on_range_error_and_brakes_within_the_limit() -> None:
    sup = SafetySupervisor(load_safety_config(), 0.001)
    assert sup.check(0.0, 0.2, 0.2, 0.0, 5.0) == 5.0
    tau = sup.check(0.001, 0.2, -0.5, 1.0, 5.0)
    assert sup.safe and sup.log[0].code == "sensor_out_of_range"
    # a 0.7 rad step is also an encoder jump: the angle is dead-reckoned from the last valid
    # one (0.2 rad) and the hold damps the measured rate, within the limit
    assert [f.code for f in sup.log] == ["sensor_out_of_range", "encoder_jump"]
    assert -25.0 < tau < -15.0
    sup3 = SafetySupervisor(load_safety_config(), 0.001)
    sup3.check(0.0, 0.1, math.nan, 0.0, 1.0)
    assert sup3.log[0].code == "sensor_nonfinite" and sup3.log[0].channel == "knee_angle"


def test_run_cli_writes_outputs(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", "--out", str(tmp_path),
                        "--inject-nan-at", "20"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    faults = [json.loads(ln) for ln in (tmp_path / "faults.jsonl").read_text().splitlines()]
    nf = [f for f in faults if f["code"] == "sensor_nonfinite"]
    assert [f["event"] for f in nf] == ["start", "end"] and nf[0]["t"] == 20.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 0.4 < summary["safe_state_s"] < 2.0  # held, then recovered
    assert summary["knee_rms_error_whole_run_deg"] >= summary["knee_rms_error_deg"] * 0.5
    for name in ("loop.parquet", "loop.png"):
        assert (tmp_path / name).exists()


def test_every_regulator_walks_the_leg() -> None:
    from kneectl.errors import InputError

    rms = {}
    for reg in ("pid", "adaptive", "measured-moment", "impedance"):
        res, summary = run_closed_loop(None, None, None, leg="walking", regulator=reg)
        assert _safe_state_codes(summary) == set(), reg
        assert res.knee_deg.max() > 40, reg
        rms[reg] = res.rms_error_deg
    # the position loops track to about a degree; impedance about the trajectory is softer
    assert max(rms["pid"], rms["adaptive"], rms["measured-moment"]) < 1.5
    assert rms["pid"] < rms["impedance"] < 5.0
    with pytest.raises(InputError, match="unknown regulator"):
        run_closed_loop(None, None, None, regulator="bang-bang")
    with pytest.raises(InputError, match="unknown TG mode"):
        run_closed_loop(None, None, None, tg_mode="spline")


def test_online_calibration_holds_the_knee_then_hands_over() -> None:
    res, summary = run_closed_loop(None, None, None, leg="walking")
    cal = summary["calibration"]
    assert cal["online"] and cal["span_s"] == [0.0, 5.0]
    assert res.engaged is not None
    start = int(np.argmax(res.engaged))
    # 5 s of samples, the PRM's catch-up (one slice of a sample's work per 1 kHz period, three
    # per sample, 100 Hz samples arriving meanwhile: 500 / (1/3 - 1/10) periods, ~2.14 s),
    # then the first sample whose TG angle is within 0.05 rad of the knee's (measured: 7.13 s;
    # unsplit, one sample per period: ~0.55 s of catch-up, 5.73 s)
    assert 7.0 * FS < start < 8.5 * FS and res.engaged[start:].all()
    # bumpless: the set point starts at the knee's angle, the knee does not jump
    assert abs(res.knee_deg[start] - res.knee_deg[start - 1]) < 1.0
    # held while calibrating and until the hand-over: the foot's recorded force loads it from
    # the start (the world's force), the hold yields a little under body weight but does not
    # buckle
    assert np.ptp(res.knee_deg[:5 * FS]) < 15.0  # the person walks on from the start
    assert res.knee_deg[:start].max() < 30.0
    # the whole-recording calibration (kneectl calibrate) differs by a few per cent
    whole = calibration_of(Insoles(None))
    assert abs(cal["weight"] / whole.weight - 1) < 0.05


def test_calibration_file_round_trip_skips_the_start_up(tmp_path: Path) -> None:
    cal = calibration_of(Insoles(None))
    p = tmp_path / "calib.toml"
    write_calibration(cal, p)
    c = load_calibration(p)
    assert c.weight == cal.weight and c.zero == cal.zero  # exact (repr floats)
    res, summary = run_closed_loop(None, None, None, calibration=p, duration_s=3.0)
    assert summary["calibration"]["online"] is False
    assert res.engaged is not None and res.engaged.all()
    r = _cli("calibrate", "--out", str(tmp_path / "c2.toml"))
    assert r.returncode == 0 and (tmp_path / "c2.toml").read_text() == p.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text("weight = 'x'\n")
    r = _cli("run", "--calibration", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    assert "bad.toml" in r.stderr


def test_device_wrapper_transforms_reads_and_writes() -> None:
    ins = Insoles(None)
    dev = sim_device(ins, "rig", 70.0, RATE, IDEAL.sim)
    seen: list[float] = []

    def halve(c: Command) -> Command:
        seen.append(c.torque_nm)
        return c._replace(torque_nm=0.5 * c.torque_nm)

    def tag(f: SensorFrame) -> SensorFrame:
        return f._replace(motor_current_a=1.5)

    w = DeviceWrapper(dev, on_read=tag, on_write=halve)
    ctrl, _ = build_controller(w, RATE, feedforward=False, runtime=IDEAL)
    with w:
        assert dev.is_started
        for _ in range(10):
            f = w.read()
            assert f.motor_current_a == 1.5
            w.write(ctrl.step(f))
    assert not dev.is_started and len(seen) == 10


def test_session_stops_on_an_exception_with_everything_logged(tmp_path: Path) -> None:
    ins = Insoles(None)
    dev = sim_device(ins, "walking", 83.0, RATE)

    def boom(f: SensorFrame) -> SensorFrame:
        if f.t >= 7.0:
            raise RuntimeError("insole driver crashed")
        return f

    w = DeviceWrapper(dev, on_read=boom)
    ctrl, manifest = build_controller(w, RATE, mass_kg=83.0)
    with pytest.raises(RuntimeError, match="insole driver crashed"):
        run_session(ctrl, w, tmp_path, manifest, None, False, LoopConfig())
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["stop_reason"] == "error: RuntimeError: insole driver crashed"
    assert s["frames"] == 7 * RATE
    tab = read_log(tmp_path)
    assert tab.num_rows == 7 * RATE
    assert tab.column("t").to_numpy()[-1] == pytest.approx(7.0 - 1.0 / RATE)
    assert not dev.is_started  # the device was stopped


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_the_run_with_everything_logged(tmp_path: Path, sig: int) -> None:
    p = subprocess.Popen([sys.executable, "-m", "kneectl.cli.app", "run", "--realtime",
                          "--duration", "60", "--no-status", "--out", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "loop.arrows").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.5)
        os.kill(p.pid, sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == (130 if sig == signal.SIGINT else 143), err
    name = signal.Signals(sig).name
    assert f"stopped by {name}" in err and len(err.strip().splitlines()) == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["stop_reason"] == name and s["realtime"] is True
    assert 0 < s["frames"] < 60 * RATE
    for key in ("rate_hz", "deadline_misses", "worst_late_us", "faults"):
        assert key in s
    tab = read_log(tmp_path)
    assert tab.num_rows == s["frames"]
    t = tab.column("t").to_numpy()
    assert np.array_equal(t, np.arange(s["frames"]) / RATE)


def test_overrun_hazard_from_slow_periods_and_its_replay(tmp_path: Path) -> None:
    ins = Insoles(None)
    dev = sim_device(ins, "walking", 83.0, RATE)

    def slow(f: SensorFrame) -> SensorFrame:
        if 6.0 <= f.t < 6.05:
            time.sleep(0.004)  # 4 ms periods: above the supervisor's max_step_s
        return f

    w = DeviceWrapper(dev, on_read=slow)
    ctrl, manifest = build_controller(w, RATE, mass_kg=83.0)
    s = run_session(ctrl, w, tmp_path, manifest, 7 * RATE, True, LoopConfig())
    assert s["deadline_misses"] >= 40
    assert "loop_overrun" in s["hazard_codes"]
    tab = read_log(tmp_path)
    sup = tab.column("supervised_compute_s").to_numpy()
    assert sup.max() > 0.003  # the measured times reached the supervisor
    # the replay gives the supervisor the same times: the same decisions, bit for bit
    rep = replay_run(tmp_path, tmp_path / "replay")
    assert rep["identical"], rep


def test_replay_reproduces_every_decision_of_a_simulated_run(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    r = _cli("run", "--out", str(run_dir), "--inject-nan-at", "25", "--no-status")
    assert r.returncode == 0, r.stderr
    r = _cli("replay", str(run_dir), "--out", str(tmp_path / "again"))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "again" / "replay.json").read_text())
    assert rep["identical"] and rep["frames"] == 40 * RATE
    assert "sensor_nonfinite" in [f["code"] for f in rep["faults"]]
    # the check can fail: a changed decision is found
    import pyarrow as pa
    import pyarrow.parquet as pq

    tab = pq.read_table(run_dir / "loop.parquet")
    tq = tab.column("torque_nm").to_numpy().copy()
    tq[30000] = np.nextafter(tq[30000], np.inf)
    i = tab.column_names.index("torque_nm")
    pq.write_table(tab.set_column(i, "torque_nm", pa.array(tq)), run_dir / "loop.parquet")
    r = _cli("replay", str(run_dir), "--out", str(tmp_path / "again2"))
    assert r.returncode == 1 and "torque_nm" in r.stdout
    assert rep["prm_tables_changed"] == []
    # a run made with other PRM rule tables: the replay says which changed
    m = json.loads((run_dir / "run.json").read_text())
    assert set(m["prm_tables_sha256"]) == {"portions.toml", "sensor_states.toml", "phases.toml"}
    m["prm_tables_sha256"]["portions.toml"] = "0" * 64
    (run_dir / "run.json").write_text(json.dumps(m))
    r = _cli("replay", str(run_dir), "--out", str(tmp_path / "again3"))
    assert r.returncode == 1 and "the PRM's portions.toml changed since the run" in r.stdout


def test_replay_reproduces_a_replayed_recording(gaitndd_fixture: Path, tmp_path: Path) -> None:
    # an insole-only recording (gaitndd footswitches) open loop, at 500 Hz
    res, s = run_closed_loop(gaitndd_fixture, None, None, device="replay", rate_hz=500.0,
                             out=tmp_path / "run")
    assert s["device"] == "replay" and s["frames"] > 0 and s["rate_hz"] == 500.0
    rep = replay_run(tmp_path / "run", tmp_path / "again")
    assert rep["identical"] and rep["frames"] == s["frames"]


def test_fast_and_realtime_decide_the_same(tmp_path: Path) -> None:
    out = {}
    for rt in (False, True):
        ins = Insoles(None)
        dev = sim_device(ins, "walking", 83.0, RATE)
        # a generous overrun budget: this test is about the decisions, not the machine's load
        ctrl, m = build_controller(dev, RATE, mass_kg=83.0, safety=_tolerant_safety())
        d = tmp_path / str(rt)
        s = run_session(ctrl, dev, d, m, 6 * RATE, rt, LoopConfig())
        assert s["hazards_started"] == 0, s["faults"]
        out[rt] = read_log(d)
    for col in ("torque_nm", "setpoint_rad", "knee_angle_rad", "phase"):
        assert np.array_equal(out[False].column(col).to_numpy(),
                              out[True].column(col).to_numpy()), col


def test_loop_counts_periods_and_ends_with_the_device() -> None:
    ins = Insoles(None)
    dev = sim_device(ins, "rig", 70.0, 200.0, IDEAL.sim)
    ctrl, _ = build_controller(dev, 200.0, feedforward=False, runtime=IDEAL)
    with dev:
        st = run_loop(ctrl, dev, None, False, LoopConfig())
    assert st.frames == 40 * 200 and st.stop_reason == "end_of_input"


def test_hardware_devices_say_what_is_missing(tmp_path: Path) -> None:
    try:
        import opensourceleg  # noqa: F401
        pytest.skip("opensourceleg is installed here")
    except ImportError:
        pass
    # (--osl-offline needs no opensourceleg: it runs on kneectl's stand-ins, test_hardware.py)
    r = _cli("run", "--device", "osl", "--duration", "1", "--out", str(tmp_path))
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
    assert "opensourceleg" in r.stderr and "kneectl[osl]" in r.stderr


def test_live_status_renders_a_period() -> None:
    from rich.console import Console

    from kneectl.cli.status import _Status
    from kneectl.devices.device import GaitState
    from kneectl.runtime.loop import LoopStats

    st = _Status()
    f = SensorFrame(1.0, (1.0, 2.0, 3.0, 4.0), 100, 0.3, 0.0)
    c = Command(1.0, 12.5, 0.31, 0.33, 2.0, False, GaitState(engaged=True))
    st(f, c, LoopStats(1000.0, True, frames=1000, deadline_misses=2, worst_late_us=80.0))
    con = Console(record=True, width=160)
    con.print(st)
    text = con.export_text()
    assert "STA" in text and "17.2 deg" in text and "12.5 N·m" in text and "2" in text


@pytest.mark.parametrize("slices", [2, 3, 4, 5])
def test_split_sample_work_delays_every_decision_by_exactly_slices_minus_one_periods(
        slices: int) -> None:
    """``[control] split_sample_work``: a sample's last slice (TG and set point) runs
    ``sample_slices - 1`` control periods after its first (the supervisor's checks and the
    PRM's start); on the same inputs (the bundled sample replayed, the knee at the unsplit
    controller's set points, the whole-recording calibration: no start-up catch-up) every
    set point, TG angle and portion is the unsplit one, exactly that many periods later."""
    from kneectl.runtime.compose import Insoles, build_controller, calibration_of, replay_device
    from kneectl.runtime.config import ControlConfig, RuntimeConfig

    ins = Insoles(None)
    cal = calibration_of(ins)
    dev = replay_device(ins, 1000.0)
    c0, _ = build_controller(dev, 1000.0, mass_kg=83.0, calibration=cal)
    frames = []
    knee = 0.0  # an ideal knee: at the unsplit controller's last set point (no hazard trips)
    with dev:
        for _ in range(12000):
            f = dev.read()._replace(knee_angle_rad=knee, knee_velocity_rad_s=0.0)
            frames.append(f)
            cmd = c0.step(f)
            knee = cmd.setpoint_rad
            dev.write(cmd)
    out = {}
    for split in (False, True):
        c, _ = build_controller(dev, 1000.0, mass_kg=83.0, calibration=cal,
                                runtime=RuntimeConfig(control=ControlConfig(
                                    split_sample_work=split, sample_slices=slices)))
        assert c._split is split and c._slices == (slices if split else 1)
        rows = [c.step(f) for f in frames]
        out[split] = np.array([(r.setpoint_rad, r.tg_angle_rad, r.gait.portion, r.safe_state)
                               for r in rows], dtype=float)
    a, b = out[False], out[True]
    d = slices - 1
    assert np.ptp(a[:, 0]) > 0.3  # the set point walks (not a constant)
    assert not a[:, 3].any() and not b[:, 3].any()  # no safe state in either
    assert np.array_equal(a[:-d, :3], b[d:, :3])
    assert not np.array_equal(a[:-d, 0], a[d:, 0])  # a shift is visible
    assert not np.array_equal(a[:-(d + 1), 0], b[d + 1:, 0])  # ... of exactly d periods


@pytest.mark.parametrize("slices", [1, 2, 3, 4, 5])
def test_no_period_runs_more_than_one_slice_of_a_sample(slices: int,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The cyclic executive: with the work split, no control period - live or during the
    start-up catch-up - runs more than one slice of a sample's work (3 slices:
    PhaseRecognizer.begin, .finish or the TG; 2: the PRM's step, i.e. begin + finish, or the
    TG), and every sample gets all of its slices; unsplit, one sample's whole work per period
    at most (catch-up included)."""
    from kneectl.recognition.prm.streaming import PhaseRecognizer
    from kneectl.runtime.compose import Insoles, build_controller, replay_device
    from kneectl.runtime.config import ControlConfig, RuntimeConfig
    from kneectl.trajectory.generator import TrajectoryGenerator

    calls = {"begin": 0, "finish": 0, "tg": 0}
    begin, finish, tg = PhaseRecognizer.begin, PhaseRecognizer.finish, TrajectoryGenerator.step

    def count(name: str, fn: Any) -> Any:
        def w(*a: Any, **k: Any) -> Any:
            calls[name] += 1
            return fn(*a, **k)
        return w

    monkeypatch.setattr(PhaseRecognizer, "begin", count("begin", begin))
    monkeypatch.setattr(PhaseRecognizer, "finish", count("finish", finish))
    monkeypatch.setattr(TrajectoryGenerator, "step", count("tg", tg))
    dev = replay_device(Insoles(None), 1000.0)
    c, _ = build_controller(dev, 1000.0, mass_kg=83.0, runtime=RuntimeConfig(
        control=ControlConfig(split_sample_work=slices > 1, sample_slices=max(slices, 2))))
    worst = 0
    with dev:
        for _ in range(9000):
            before = sum(calls.values())
            dev.write(c.step(dev.read()._replace(knee_angle_rad=0.1, knee_velocity_rad_s=0.0)))
            worst = max(worst, sum(calls.values()) - before)
    assert c.engaged_at_s == c.engaged_at_s  # the catch-up ended, the controller took over
    # calls per period: 3 slices one call; 2 slices the PRM's (begin + finish) or the TG's;
    # unsplit the whole sample (begin + finish + TG)
    assert worst == {1: 3, 2: 2, 3: 1, 4: 1, 5: 1}[slices]
    assert calls["begin"] == calls["finish"] and abs(calls["tg"] - calls["begin"]) <= 1


def test_plan_run_composes_the_run_without_starting_it() -> None:
    """The runtime composes a run on a recording (mass, leg, device, controller); the
    evaluation only runs and judges it."""
    from kneectl.errors import InputError
    from kneectl.runtime.compose import plan_run

    plan = plan_run(None, None, None, max_duration_s=3.0, stance_envelope=False)
    assert plan.mass_kg == 83.0
    assert plan.extra["body_mass_source"].startswith("the bundled sample's subject")
    assert plan.extra["simulated_leg"].startswith("walking leg")
    assert plan.manifest["regulator"] == "pid" and plan.manifest["mass_kg"] == 83.0
    assert plan.controller.stance_envelope is False
    assert plan.n_periods is None and plan.insoles.duration_s <= 3.0
    with pytest.raises(InputError, match="unknown leg"):
        plan_run(None, None, None, leg="crutch")


def test_one_absurd_sample_does_not_set_the_world_force(tmp_path: Path) -> None:
    """A 1e30 glitch in a recorded total (the sound foot's) neither scales the simulated
    world's foot force to nothing (it made a whole walk weightless: no load, "no buckle") nor
    kicks the leg: the scale is the clean recording's and the world holds its last force."""
    from kneectl.resources import sample_path
    from kneectl.runtime.compose import Insoles

    a = np.loadtxt(sample_path())
    clean = Insoles(sample_path()).foot_force("right", 70.0)
    a[1000, 1] = 1e30  # a left (sound) sensor
    a[1000, 17] = a[1000, 1:9].sum()
    a[2000, 9] = 1e30  # a right (prosthetic) sensor
    a[2000, 18] = a[2000, 9:17].sum()
    p = tmp_path / "glitch.txt"
    np.savetxt(p, a, fmt="%.6g", delimiter="\t")
    glitch = Insoles(p).foot_force("right", 70.0)
    assert np.isfinite(glitch).all()
    assert glitch[2000] == glitch[1999]
    keep = np.ones(a.shape[0], dtype=bool)
    keep[[1000, 2000]] = False
    np.testing.assert_allclose(glitch[keep], clean[keep], rtol=2e-3)


def test_a_knee_held_flexed_under_the_body_is_a_buckle() -> None:
    """A knee that lands at 72 deg and is then held there by the brake under the body weight
    (red team: stress GaCo10_01 noise5; GaCo07_01 at 110 kg) flexes for only a sample or two,
    which the flexing criterion misses: the held-flexed criterion counts it; a knee that
    passes 40 deg under load only for a moment (pre-swing) does not buckle."""
    from kneectl.evaluation.closed_loop import HELD_FLEXED_S, LoopResult, tracking_summary

    n = 200
    t = np.arange(n) / 100.0
    knee = np.full(n, 10.0)
    grf = np.zeros(n)
    grf[101:160] = 0.9 * 70 * 9.81
    knee[98:100] = (40.0, 60.0)  # flexing in the air, then held at 72 deg from the landing on
    knee[100:160] = 72.0

    def summary(k: np.ndarray) -> dict[str, object]:
        z = np.zeros(n)
        res = LoopResult(t, z.astype(int), z, k, z, z.astype(bool), z, grf_vertical_n=grf)
        return tracking_summary(res, 70.0)

    s = summary(knee)
    assert s["knee_max_flexion_while_flexing_under_load_deg"] is None  # the old rule: no
    assert s["buckled"] and s["knee_held_flexed_under_load_s"] == pytest.approx(0.59)
    brief = knee.copy()
    brief[101 + int(HELD_FLEXED_S * 100) - 1:160] = 10.0  # only just shorter than the rule
    s = summary(brief)
    assert not s["buckled"] and s["knee_held_flexed_under_load_s"] < HELD_FLEXED_S


def test_log_record_packs_the_same_bytes_as_row(tmp_path: Path) -> None:
    """``RunLog.record`` (the loop's per-period call, packed with struct) writes exactly the
    values of ``row`` (the reference tuple), on the frames and commands of a real run,
    including NaN, negative, integer, enum and bool fields."""
    from kneectl.runtime.compose import Insoles, build_controller, replay_device
    from kneectl.runtime.log import _NCOL, RunLog, row

    dev = replay_device(Insoles(None), 1000.0)
    c, _ = build_controller(dev, 1000.0, mass_kg=83.0)
    log = RunLog(tmp_path, 10000, 1.0)
    ref = np.empty((9000, _NCOL))
    with dev:
        for i in range(9000):
            f = dev.read()
            cmd = c.step(f)
            dev.write(cmd)
            miss = i % 7 == 0
            kt = math.nan if i % 3 else -0.25 * i
            log.record(f, cmd, i * 1e-7, -i * 1e-8, miss, i * 1e-9, kt, 0.0)
            ref[i] = row(f, cmd, i * 1e-7, -i * 1e-8, miss, i * 1e-9, kt)
    got = log._block[:9000]
    assert got.tobytes() == ref.tobytes()
    assert c.engaged_at_s == c.engaged_at_s  # the rows cover the live controller, not only the hold
    log.close()


def test_replay_rebuilds_the_slicing_a_logged_run_had() -> None:
    """``run.json`` records ``[control]``; a run logged before ``sample_slices`` existed split
    a sample's work in two (one before ``[control]`` existed, not at all), so replaying an
    old run rebuilds that controller, not today's default."""
    from kneectl.runtime.compose import controller_from_manifest, plan_run

    m = plan_run(None, None, None, max_duration_s=3.0).manifest
    assert controller_from_manifest(m, "run.json")._slices == 3
    old = dict(m, control={"split_sample_work": True})
    assert controller_from_manifest(old, "run.json")._slices == 2
    older = {k: v for k, v in m.items() if k != "control"}
    assert controller_from_manifest(older, "run.json")._slices == 1


def test_simulated_thigh_gyro_reads_the_thigh_rate(tmp_path: Path) -> None:
    """The simulated leg's thigh IMU: its gyro is the thigh angle's rate (the TG's swing rule
    reads it) with the configured white noise, and exact with no noise."""
    for cfg, lo, hi in ((IDEAL, 0.0, 0.008), (RuntimeConfig(), 0.009, 0.014)):
        out = tmp_path / f"g{hi}"
        run_closed_loop(None, None, None, leg="walking", max_duration_s=12.0, out=out,
                        runtime=cfg)
        tab = read_log(out)
        th = tab.column("thigh_angle_rad").to_numpy()
        gy = tab.column("gyro_thigh_rad_s").to_numpy()
        assert np.isfinite(gy).all()
        rate = np.gradient(th) * RATE
        walking = slice(5 * RATE, None)
        assert np.ptp(gy[walking]) > 3.0  # it walks: the thigh swings at several rad/s
        err = gy[walking] - rate[walking]
        # the angle's central difference is itself off by ~0.005 rad/s (the thigh
        # accelerates within a period); the gyro's 0.01 rad/s noise adds to it
        assert abs(float(np.mean(err))) < 0.01
        assert lo <= float(np.std(err)) < hi


def test_gaitpdb_body_masses_from_demographics(tmp_path: Path) -> None:
    from kneectl.errors import InputError
    from kneectl.evaluation.closed_loop import gaitpdb_body_masses_kg

    (tmp_path / "demographics.txt").write_text(
        "ID\tStudy\tWeight\nGaCo07\tGa\t95\nGaPt04\tGa\tNaN\nGaPt05\tGa\t51\nshort\n")
    assert gaitpdb_body_masses_kg(tmp_path) == {"GaCo07": 95.0, "GaPt05": 51.0}
    (tmp_path / "demographics.txt").write_text("ID\tStudy\tMass\nGaCo07\tGa\t95\n")
    with pytest.raises(InputError, match="demographics.txt.*'Weight'"):
        gaitpdb_body_masses_kg(tmp_path)
    with pytest.raises(InputError, match="cannot read"):
        gaitpdb_body_masses_kg(tmp_path / "missing")


def _standing_then_sample(path: Path, standing_s: float) -> Path:
    """The bundled recording (gaitpdb, 100 Hz) after ``standing_s`` of quiet standing: every
    sensor at its mean over the recording (each foot about half the body) with 1 N of noise -
    a user who stands still when the device starts."""
    from kneectl.resources import sample_path

    rows = np.loadtxt(sample_path())
    n = int(round(standing_s * 100))
    rng = np.random.default_rng(3)
    stand = np.tile(rows[:, 1:].mean(axis=0), (n, 1))
    stand[:, :16] += rng.uniform(-1.0, 1.0, (n, 16))
    stand[:, 16] = stand[:, :8].sum(axis=1)
    stand[:, 17] = stand[:, 8:16].sum(axis=1)
    body = rows[:, 1:]
    t = np.arange(n + body.shape[0]) / 100.0
    np.savetxt(path, np.column_stack([t, np.vstack([stand, body])]), fmt="%.3f",
               delimiter="\t")
    return path


def test_calibration_refuses_standing_only_and_a_dead_sensor(tmp_path: Path) -> None:
    """The zero values need each foot in the air (FIG. 16): a window of standing only, whose
    least values are the standing load, is refused, and so is a sensor that never changes;
    the bundled recording's first window (walking) is accepted."""
    from kneectl.errors import CalibrationError
    from kneectl.sensing.calibration import calibrate

    ins = Insoles(_standing_then_sample(tmp_path / "s.txt", 8.0))
    first = ins.raw[:500]
    with pytest.raises(CalibrationError, match="left foot never unloads"):
        calibrate(first, ins.available, 100.0, source="window")
    # with given zero values (a separate zero calibration) standing is the weight calibration
    assert calibrate(first, ins.available, 100.0, zero=(0.0, 0.0, 0.0, 0.0)).weight > 0
    walk = Insoles(None).raw[:500]
    cal = calibrate(walk, (True, True, True, True), 100.0)
    assert cal.weight > 0
    dead = walk.copy()
    dead[:, 2] = 0.0  # the prosthetic heel's sensor dead
    with pytest.raises(CalibrationError, match="sensor fr3 does not change"):
        calibrate(dead, (True, True, True, True), 100.0, source="window")
    stuck = walk.copy()
    stuck[:, 3] = 150.0
    with pytest.raises(CalibrationError, match="sensor fr4 does not change"):
        calibrate(stuck, (True, True, True, True), 100.0, source="window")


def test_a_user_standing_still_at_start_up_is_calibrated_once_walking(tmp_path: Path) -> None:
    """8 s of standing before the walk: the start-up calibration refuses the windows without
    a swing and calibrates on the first with one, the controller takes the knee over after
    it, and the walk is a walk (the standing load taken for the zero had held the knee in the
    safe state for 52 of 60 s, swinging 4 deg)."""
    f = _standing_then_sample(tmp_path / "s.txt", 8.0)
    _, s = run_closed_loop(f, 83.0, None, leg="walking")
    cal = s["calibration"]
    assert cal["online"] and cal["span_s"][0] >= 5.0  # not the first (standing) window
    assert s["safe_state_s"] < 1.0 and not s["buckled"]
    assert s["knee_swing_peak_flexion_median_deg"] > 40.0


def test_the_prm_gets_the_aux_channels_a_device_declares(tmp_path: Path) -> None:
    """A device whose frames carry the sound shank's rate (``aux_channels``, the MuJoCo OSL)
    gives the controller's PRM its BTW_SWING event; the manifest keeps the channels, so the
    run replays with them; a manifest naming an unknown channel is a one-line error."""
    from kneectl.errors import InputError
    from kneectl.runtime.compose import controller_from_manifest

    class WithShank(DeviceWrapper):
        @property
        def aux_channels(self) -> frozenset[str]:
            return frozenset({"gyro_shank_sound"})

    ins = Insoles(None)
    plain = sim_device(ins, "walking", 83.0, RATE)
    ctrl, manifest = build_controller(plain, RATE, mass_kg=83.0)
    assert manifest["aux_channels"] == [] and ctrl.aux_channels == frozenset()
    dev = WithShank(sim_device(ins, "walking", 83.0, RATE))
    ctrl, manifest = build_controller(dev, RATE, mass_kg=83.0, calibration=calibration_of(ins))
    assert manifest["aux_channels"] == ["gyro_shank_sound"]
    run_session(ctrl, dev, tmp_path, manifest, 3 * RATE, False, LoopConfig())
    prm = ctrl._prm
    assert prm is not None and "BTW_SWING" not in prm.report.unavailable_events
    again = controller_from_manifest(json.loads((tmp_path / "run.json").read_text()))
    assert again.aux_channels == frozenset({"gyro_shank_sound"})
    rep = replay_run(tmp_path, tmp_path / "replay")
    assert rep["identical"], rep
    with pytest.raises(InputError, match="field 'aux_channels'"):
        controller_from_manifest({**manifest, "aux_channels": ["gyro_yaw_pelvis"]})
    with pytest.raises(ValueError, match="aux channels"):
        build_controller(type("D", (WithShank,), {"aux_channels": property(
            lambda self: frozenset({"knee_angle"}))})(plain), RATE)


def test_the_knee_angle_reaches_the_prm_only_when_prm_toml_says_so() -> None:
    """prm.toml ``knee_angle_input`` (off as shipped): the controller feeds the encoder to the
    PRM as ``knee_angle``, and the sit/stand rules that need it are compiled (issue 20)."""
    from kneectl.recognition.config import load_prm_config
    from kneectl.runtime.compose import plan_run
    from kneectl.runtime.session import run_session

    for on in (False, True):
        prm = load_prm_config().model_copy(update={"knee_angle_input": on})
        plan = plan_run(None, None, None, duration_s=12.0, prm=prm)
        ctrl = plan.controller
        with tempfile.TemporaryDirectory() as d:
            run_session(ctrl, plan.device, Path(d), plan.manifest, plan.n_periods, False,
                        plan.loop)
        rec = ctrl._prm
        assert rec is not None
        disabled = " ".join(rec.report.disabled_rules)
        assert ("STA->SDW" in disabled) is not on, disabled
        assert ("SDW->SIT" in disabled) is not on, disabled


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_the_log_is_converted_ends_the_command(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: int, code: int) -> None:
    """A SIGINT/SIGTERM after the loop, while loop.parquet is converted: the run's files are
    whole and say so (``signal_after_loop``), and the command exits as the signal says - it
    had been swallowed (exit 0, the figures drawn; red team)."""
    from kneectl.cli._guard import run_app
    from kneectl.cli.app import app
    from kneectl.runtime.log import RunLog

    close = RunLog.close

    def close_with_signal(self: RunLog) -> Path:
        os.kill(os.getpid(), sig)
        return close(self)

    monkeypatch.setattr(RunLog, "close", close_with_signal)
    out = tmp_path / "run"
    assert run_app(app, ["run", "--fast", "--duration", "3", "--out", str(out)]) == code
    s = json.loads((out / "summary.json").read_text())
    assert s["signal_after_loop"] == signal.Signals(sig).name
    assert s["stop_reason"] == "duration"
    assert (out / "loop.parquet").exists() and not (out / "report.html").exists()
