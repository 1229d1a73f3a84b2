"""Hardware and streaming devices: the LSL loopback and the OSL adapter offline.

The LSL tests need ``kneectl[lsl]`` (pylsl with its liblsl) and skip with the reason when it is
absent. The OSL adapter runs offline in two ways: on kneectl's stand-ins with the simulated walking
leg behind them (``--osl-offline``; no opensourceleg needed, so ``make test`` runs it), and on
opensourceleg's own offline classes (``kneectl[osl]``, which pins numpy < 2: ``make osl-test``
runs this file in its own environment; those tests skip without it).

The end-to-end runs through the CLI assert that the controller controls: no hazard, under 5 %
of the run in the safe state, the knee tracking its set point, the torque measured.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from kneectl.devices.device import RecordedInsoles
from kneectl.runtime.compose import Insoles, build_controller
from kneectl.runtime.config import LoopConfig
from kneectl.runtime.log import read_log
from kneectl.runtime.replay import replay_run
from kneectl.runtime.session import run_session


def _tolerant_safety() -> Any:
    """An overrun budget no loaded machine exhausts: these tests are about the data path."""
    from kneectl.runtime.safety import load_safety_config

    c = load_safety_config()
    return c.model_copy(update={"thresholds": c.thresholds.model_copy(
        update={"overrun_budget": 10**6})})


def _pylsl() -> Any:
    try:
        import pylsl

        pylsl.library_info()
    except Exception as exc:  # ImportError, or liblsl missing (RuntimeError)
        pytest.skip(f"pylsl/liblsl not available ({exc}): pip install 'kneectl[lsl]'")
    return pylsl


def test_lsl_loopback_loses_nothing(tmp_path: Path) -> None:
    lsl = _pylsl()
    from kneectl.devices.lsl import OUTLET_CHANNELS, LslDevice, LslInsoles
    from kneectl.devices.sim import SimulatedKnee

    tag = uuid.uuid4().hex[:8]
    ins = Insoles(None)
    n = 300  # 3 s of the bundled recording at 100 Hz
    info = lsl.StreamInfo(f"insoles-{tag}", "Pressure", 4, 100.0, lsl.cf_double64, tag)
    producer = lsl.StreamOutlet(info)
    dev = LslDevice(LslInsoles(f"insoles-{tag}", timeout_s=10.0), f"state-{tag}",
                    simulated_knee=SimulatedKnee(1000.0))
    dev.start()
    found = lsl.resolve_byprop("name", f"state-{tag}", timeout=10.0)
    assert found, "the controller's outlet is not visible on the loopback"
    consumer = lsl.StreamInlet(found[0], max_buflen=60)
    consumer.open_stream(timeout=10.0)
    time.sleep(0.3)

    def produce() -> None:
        # in bursts of 5 (as a Bluetooth insole delivers them): the device must queue them
        for k in range(0, n, 5):
            producer.push_chunk([[float(v) for v in ins.raw[j]] for j in range(k, k + 5)])
            time.sleep(0.05)

    got: list[list[float]] = []

    def consume() -> None:
        # collects while the controller runs (its outlet goes when the device stops)
        deadline = time.monotonic() + 30.0
        while len(got) < n and time.monotonic() < deadline:
            chunk, _ = consumer.pull_chunk(timeout=0.1)
            got.extend(chunk)
        consumer.close_stream()

    th = threading.Thread(target=produce)
    rx = threading.Thread(target=consume)
    ctrl, manifest = build_controller(dev, 1000.0, mass_kg=83.0, safety=_tolerant_safety())
    th.start()
    rx.start()
    s = run_session(ctrl, dev, tmp_path, manifest, 4500, True, LoopConfig())
    th.join()
    rx.join()
    tab = read_log(tmp_path)
    seq = tab.column("pressure_seq").to_numpy()
    # every sample reached the controller, in order, once, with its values
    assert np.array_equal(np.unique(seq[seq >= 0]), np.arange(n))
    first = np.flatnonzero(np.diff(seq, prepend=-1) != 0)
    p = np.column_stack([tab.column(f"pressure_{j}").to_numpy()[first] for j in range(1, 5)])
    assert np.array_equal(p[seq[first] >= 0], ins.raw[:n])
    # ... and every one of them came back out on the controller's outlet
    assert len(got) == n == dev.pushed
    out_seq = [int(g[OUTLET_CHANNELS.index("pressure_seq")]) for g in got]
    assert out_seq == list(range(n))
    assert s["frames"] == 4500 and dev.insoles.dropped == 0
    # four channels, no knee: the knee is a simulated one, and the outlet says so
    assert dev.knee_source == "simulated" and "+simulated-knee" in s["input"]
    assert all(g[OUTLET_CHANNELS.index("knee_simulated")] == 1.0 for g in got)
    assert np.all(np.isfinite(tab.column("knee_true_rad").to_numpy()))


def _publish(lsl: Any, name: str, seconds: float, stop: threading.Event) -> None:
    """The bundled recording on an LSL outlet in real time, sample by sample at 100 Hz (the
    device hands one queued sample per control period: bursts spaced near the supervisor's
    50 ms frame age would read as a stale link whenever the producer is a little late)."""
    ins = Insoles(None)
    out = lsl.StreamOutlet(lsl.StreamInfo(name, "Pressure", 4, 100.0, lsl.cf_double64, name))
    t0 = time.perf_counter()
    for k in range(int(seconds * 100)):
        while time.perf_counter() - t0 < k / 100.0:
            if stop.is_set():
                return
            time.sleep(0.001)
        out.push_sample([float(v) for v in ins.raw[k % len(ins.raw)]])
    stop.wait(30.0)


# ``kneectl run`` with the packaged configuration, except for an overrun budget no loaded
# machine exhausts (a real-time loop on a shared CI machine; the other hazards all as packaged)
_CLI_TOLERANT_OVERRUN = """
import sys
import kneectl.runtime.compose as compose
from kneectl.runtime.safety import load_safety_config

def tolerant():
    c = load_safety_config()
    return c.model_copy(update={"thresholds": c.thresholds.model_copy(
        update={"overrun_budget": 10**6})})

compose.load_safety_config = tolerant
from kneectl.cli.app import main
sys.argv = ["kneectl", *sys.argv[1:]]
main()
"""


def _controls(out: Path, duration_s: float) -> dict[str, Any]:
    """The run in ``out`` controlled the knee: no hazard, < 5 % of it in the safe state, the
    controller engaged, the knee tracking the set point and moving through swings, the
    measured torque what was commanded."""
    s = json.loads((out / "summary.json").read_text())
    assert s["duration_s"] == pytest.approx(duration_s)
    assert s["hazards_started"] == 0 and s["hazard_codes"] == [], s["faults"]
    assert s["safe_state_s"] < 0.05 * s["duration_s"], s["safe_state_s"]
    assert s["calibration"]["engaged_at_s"] is not None
    tab = read_log(out)
    t = tab.column("t").to_numpy()
    on = tab.column("engaged").to_numpy().astype(bool)
    assert on.sum() > 0.3 * t.size
    th = tab.column("knee_angle_rad").to_numpy()[on]
    sp = tab.column("setpoint_rad").to_numpy()[on]
    assert np.degrees(np.sqrt(np.mean((th - sp) ** 2))) < 5.0
    assert np.degrees(th.max()) > 40.0  # swings, not a knee held still
    # the actuator measures the torque it delivered (the previous period's command)
    tau = tab.column("torque_nm").to_numpy()
    meas = tab.column("motor_torque_nm").to_numpy()
    assert np.all(np.isfinite(meas))
    assert np.max(np.abs(meas[1:] - tau[:-1])) < 0.1
    assert np.all(np.isfinite(tab.column("knee_true_rad").to_numpy()))
    assert s["knee_source"].startswith("simulated: ")
    return s


def test_lsl_loopback_through_the_cli_controls_a_simulated_knee(tmp_path: Path) -> None:
    """``kneectl run --device lsl`` on a stream of insoles alone: the knee is the simulated
    rig driven by the commanded torque (no encoder invented), and the controller controls it.
    Real time: 12 s (5 s of online calibration, then the walk)."""
    lsl = _pylsl()
    name = f"insoles-{uuid.uuid4().hex[:8]}"
    stop = threading.Event()
    th = threading.Thread(target=_publish, args=(lsl, name, 20.0, stop), daemon=True)
    th.start()
    try:
        r = subprocess.run([sys.executable, "-c", _CLI_TOLERANT_OVERRUN, "run", "--device",
                            "lsl", "--lsl-stream", name, "--duration", "12", "--out",
                            str(tmp_path)], capture_output=True, text=True, timeout=120)
    finally:
        stop.set()
        th.join()
    assert r.returncode == 0, r.stderr
    s = _controls(tmp_path, 12.0)
    assert s["device"] == "lsl" and "+simulated-knee" in s["input"]
    assert "knee test rig" in s["simulated_leg"]


def test_osl_offline_through_the_cli_controls_the_simulated_leg(tmp_path: Path) -> None:
    """``kneectl run --device osl --osl-offline``: the OSL adapter on the stand-ins of
    opensourceleg's actuator and encoder, the simulated walking leg behind them (no
    opensourceleg needed): the torque is measured and the controller takes over."""
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", "--device", "osl",
                        "--osl-offline", "--fast", "--duration", "20", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = _controls(tmp_path, 20.0)
    assert s["device"] == "osl" and s["input"] == "osl:knee (offline, simulated plant)"
    assert "walking leg" in s["simulated_leg"] and "no stance brake" in s["simulated_leg"]
    assert replay_run(tmp_path, tmp_path / "replay")["identical"]


@pytest.mark.parametrize("flexion_sign", [1, -1])
def test_osl_offline_adapter_maps_the_actuator_convention(tmp_path: Path,
                                                          flexion_sign: int) -> None:
    """The stand-ins follow ``[osl] flexion_sign`` like the real actuator: the same run either
    way (kneectl's flexion-positive readings and torques), the actuator's own readings signed
    by its convention, its current quantized to 1 mA as opensourceleg's DephyActuator sends
    it."""
    from kneectl.devices.osl_offline import NM_PER_MILLIAMP
    from kneectl.runtime.config import OSLConfig, RuntimeConfig
    from kneectl.runtime.hardware import offline_osl_device

    rt = RuntimeConfig(osl=OSLConfig(flexion_sign=flexion_sign))
    dev = offline_osl_device(rt, 1000.0, mass_kg=83.0)
    ctrl, manifest = build_controller(dev, 1000.0, mass_kg=83.0, runtime=rt)
    seen: list[tuple[float, float, float]] = []
    real_update = dev.actuator.update

    def spy() -> None:
        real_update()
        a = dev.actuator
        seen.append((a.output_position, a.motor_current, dev.offline.true_angle_rad))

    dev.actuator.update = spy
    s = run_session(ctrl, dev, tmp_path, manifest, 12000, False, LoopConfig())
    assert s["hazards_started"] == 0 and s["safe_state_s"] == 0.0, s["faults"]
    pos, cur, true = (np.array(v) for v in zip(*seen, strict=True))
    assert np.max(np.abs(flexion_sign * pos - true)) < 1e-3
    assert np.all(cur == np.round(cur))  # whole mA
    tab = read_log(tmp_path)
    tau = tab.column("motor_torque_nm").to_numpy()
    assert np.allclose(flexion_sign * cur[1:] * NM_PER_MILLIAMP * 41.5, tau[1:], atol=1e-9)
    assert np.degrees(tab.column("knee_angle_rad").to_numpy().max()) > 40.0


def _osl() -> Any:
    try:
        import opensourceleg
        from opensourceleg.actuators.dephy import DephyActuator  # noqa: F401  (needs flexsea)
    except Exception as exc:
        pytest.skip(f"opensourceleg not available ({exc}): it pins numpy < 2; "
                    "`make osl-test` runs this in its own environment")
    return opensourceleg


def test_osl_adapter_in_offline_mode(tmp_path: Path) -> None:
    _osl()
    from kneectl.devices.osl import offline_osl

    ins = Insoles(None)
    dev = offline_osl(RecordedInsoles(ins.raw, ins.available, ins.rate_hz))
    calls: list[float] = []
    real = dev.actuator.set_output_torque

    def spy(value: float) -> None:
        calls.append(value)
        real(value)

    dev.actuator.set_output_torque = spy
    ctrl, manifest = build_controller(dev, 500.0, mass_kg=83.0, safety=_tolerant_safety())
    s = run_session(ctrl, dev, tmp_path, manifest, 1000, True, LoopConfig())
    assert s["frames"] == 1000 and s["device"] == "osl" and "offline" in s["input"]
    # the command went to opensourceleg's actuator every period (plus zero at start and stop)
    assert len(calls) == 1000 + 2 and calls[-1] == 0.0
    assert not dev.is_started
    tab = read_log(tmp_path)
    assert tab.num_rows == 1000
    # the offline leg reads 0 rad; the controller holds it there while it calibrates
    assert np.all(tab.column("knee_angle_rad").to_numpy() == 0.0)
    assert replay_run(tmp_path, tmp_path / "replay")["identical"]


def test_osl_offline_standins_have_opensourceleg_s_members() -> None:
    """Every member the adapter uses of the offline stand-ins exists on opensourceleg's
    DephyActuator and AS5048B too, so that the adapter runs on either unchanged."""
    _osl()
    from opensourceleg.actuators.dephy import DephyActuator
    from opensourceleg.sensors.encoder import AS5048B

    from kneectl.devices.osl_offline import MOTOR_COUNT_PER_REV, NM_PER_AMP, OfflineActuator

    for name in ("start", "stop", "update", "set_control_mode", "set_current_gains",
                 "set_output_torque", "motor_current", "motor_torque", "motor_position",
                 "motor_velocity", "output_position", "output_velocity", "gear_ratio", "tag",
                 "is_offline"):
        assert hasattr(OfflineActuator, name) or name in ("gear_ratio", "tag"), name
        assert hasattr(DephyActuator, name), name
    for name in ("start", "stop", "update", "position", "is_offline"):
        assert hasattr(AS5048B, name), name
    from opensourceleg.actuators.dephy import DEPHY_ACTUATOR_CONSTANTS as k

    assert (k.NM_PER_AMP, k.MOTOR_COUNT_PER_REV) == (NM_PER_AMP, MOTOR_COUNT_PER_REV)


def test_osl_fsm_for_the_benchmark() -> None:
    _osl()
    from opensourceleg.control.fsm import State, StateMachine

    fsm = StateMachine()
    a, b = State("a"), State("b")
    fsm.add_states([a, b], initial_state_name="a")
    fsm.add_transition(a, b, "go", criteria=lambda **kw: False)
    fsm.start()
    for _ in range(10):
        fsm.update()
    assert fsm.current_state.name == "a"


@pytest.mark.parametrize("extra, name", [
    (["--inject", "motor_dead@8"], "--inject"), (["--inject-nan-at", "5"], "--inject-nan-at"),
    (["--leg", "rig"], "--leg"), (["--window", "1:2"], "--window"),
    (["--nan", "error"], "--nan"), (["--time-unit", "ms"], "--time-unit"),
])
def test_hardware_path_refuses_the_options_it_would_ignore(tmp_path: Path, extra: list[str],
                                                           name: str) -> None:
    """A fault injection the OSL/LSL path does not apply would read as a fault the supervisor
    missed (red team: motor_dead@8 on --device osl --osl-offline ran to 0 hazards)."""
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", "--device", "osl",
                        "--osl-offline", "--fast", "--duration", "1", "--out", str(out),
                        *extra], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and name in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()
