"""The peer's controller on the same physics: the OSL community's 4-state impedance FSM
(MyoSuite's ``MyoOSLController``, vendored unmodified: ``kneectl/_vendor/myosuite``) on the
MuJoCo Open-Source Leg, same model, same human side, same seed as kneectl's runs
(``kneectl run --device mujoco --controller osl-fsm``).

Per control period the FSM gets the sensor dictionary it asks for, from the device's sensor
frame (``knee_angle`` the encoder's, ``knee_vel`` the rate, ``load`` the prosthetic foot's
axial force, N) and the ankle joint (``ankle_angle``, ``ankle_vel``); its knee torque is the
device's command and its ankle torque replaces the device's own ankle impedance. Its stance
onsets (``l_swing`` -> ``e_stance``) are scored against the simulator's contact onsets as the
PRM's heel strikes are. The outputs: ``summary.json`` (the same outcome fields as a kneectl
run: :mod:`kneectl.evaluation.mujoco_outcomes`), ``truth.parquet`` and ``peer.parquet``
(per period: t, knee angle, knee and ankle torque, the FSM's state, its compute time).
"""

from __future__ import annotations

import importlib.util
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.devices.device import Command, GaitState, SensorFrame
from kneectl.errors import InputError
from kneectl.evaluation.events import match_events
from kneectl.evaluation.mujoco_outcomes import (
    STRIKE_TOLERANCE_S,
    body_outcomes,
    onsets,
    save_snapshots,
    score,
)

PEER_OUTPUTS = ("summary.json", "truth.parquet", "peer.parquet", "report.html",
                "snapshots.npz", "frames.png")
MAX_DURATION_S = 3600.0  # the runs keep the simulator's truth in memory (~56 kB/s)


def check_mujoco_duration(duration_s: float) -> None:
    """A run length the MuJoCo device takes (s): positive, at most an hour."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"--duration: need a positive number, got {duration_s}")
    if duration_s > MAX_DURATION_S:
        raise InputError(f"--duration: at most {MAX_DURATION_S:g} s on the MuJoCo device (the "
                         f"simulator's truth is kept in memory), got {duration_s:g}")


VENDOR = Path(__file__).resolve().parents[1] / "_vendor" / "myosuite" / "myoosl_control.py"
VENDOR_SHA256 = "53e9856ec2e6ed443418bbf77b2d7ba8efd59bba659d0eb5b8a55bfcf656d15b"
STATES = ("e_stance", "l_stance", "e_swing", "l_swing")


def load_myoosl_controller() -> Any:
    """The vendored ``MyoOSLController`` class (the file loaded by its path)."""
    if not VENDOR.is_file():
        raise InputError(f"{VENDOR}: the vendored OSL FSM is missing (a broken install?)")
    spec = importlib.util.spec_from_file_location("kneectl_vendor_myoosl_control", VENDOR)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.MyoOSLController


# a torque law: (the frame, the device) -> (knee torque N·m, ankle torque N·m or None for the
# device's own ankle impedance, the law's state code)
TorqueLaw = Callable[[SensorFrame, Any], tuple[float, float | None, int]]


def osl_fsm_law(mass_kg: float) -> tuple[TorqueLaw, tuple[str, ...]]:
    """The vendored FSM, started in early stance with its default parameters."""
    fsm = load_myoosl_controller()(mass_kg, init_state="e_stance")
    fsm.start()
    code = {s: i for i, s in enumerate(STATES)}

    def law(f: SensorFrame, dev: Any) -> tuple[float, float | None, int]:
        fsm.update({"knee_angle": f.knee_angle_rad, "knee_vel": f.knee_velocity_rad_s,
                    "load": f.grf_vertical_n, "ankle_angle": dev.ankle_angle_rad,
                    "ankle_vel": dev.ankle_velocity_rad_s})
        tq = fsm.get_osl_torque()
        return float(tq["knee"]), float(tq["ankle"]), code[fsm.STATE_MACHINE.current_state.name]

    return law, STATES


def locked_knee_law(angle_rad: float = math.radians(5.0), stiffness_nm_per_rad: float = 300.0,
                    damping_nms_per_rad: float = 10.0) -> TorqueLaw:
    """The trivial method: a knee held near extension by a stiff spring all the time (a
    locked knee; no sensing), the device's own ankle."""

    def law(f: SensorFrame, dev: Any) -> tuple[float, float | None, int]:
        return (stiffness_nm_per_rad * (angle_rad - f.knee_angle_rad)
                - damping_nms_per_rad * f.knee_velocity_rad_s, None, 0)

    return law


def run_law(out: Path, make_law: Callable[[Any], TorqueLaw], name: str,
            states: tuple[str, ...] = (),
            duration_s: float = 30.0, rate_hz: float = 1000.0, seed: int | None = None,
            description: str = "", terrain: str | None = None) -> dict[str, Any]:
    """Run a torque law (``make_law(device)``, once the device has started) on the MuJoCo OSL
    for ``duration_s``; outputs into ``out``; returns the summary (also ``out/summary.json``).
    ``states``: the names of the law's state codes (its stance onsets, the last state -> the
    first, are scored as strikes); ``terrain``: what the human walks on (None: level)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from kneectl._io import clear_outputs, new_run_id
    from kneectl.devices.osl_mujoco import OSLMuJoCo, mujoco_config_for
    from kneectl.errors import PlantDivergedError
    from kneectl.runtime.loop import StopRequest
    from kneectl.runtime.session import OUTPUTS, stop_on_signals

    check_mujoco_duration(duration_s)
    mj_cfg = mujoco_config_for(terrain)
    out.mkdir(parents=True, exist_ok=True)
    clear_outputs(out, (*OUTPUTS, *PEER_OUTPUTS))  # no file of an earlier run stays beside these
    ident = new_run_id()
    dev = OSLMuJoCo(rate_hz, cfg=mj_cfg, seed=seed)
    cfg = dev.cfg
    dev.start()
    law = make_law(dev)
    n = int(round(duration_s * rate_hz))
    t = np.empty(n)
    knee = np.empty(n)
    knee_tau = np.empty(n)
    ankle_tau = np.empty(n)
    state = np.empty(n, dtype=np.int8)
    compute_us = np.empty(n)
    stop_reason = "duration"
    detail = ""
    k = 0
    wall0 = time.perf_counter()
    stop = StopRequest()
    with stop_on_signals(stop):
        try:
            while k < n and not stop.reason:
                f = dev.read()
                c0 = time.perf_counter()
                tk, ta, st = law(f, dev)
                compute_us[k] = (time.perf_counter() - c0) * 1e6
                dev.ankle_torque_override_nm = ta
                dev.write(Command(f.t, tk, math.nan, math.nan, 0.0, False, GaitState()))
                t[k], knee[k], knee_tau[k] = f.t, f.knee_angle_rad, tk
                ankle_tau[k] = math.nan if ta is None else ta
                state[k] = st
                k += 1
        except PlantDivergedError as exc:  # the simulation blew up: its message, outputs kept
            stop_reason, detail = "plant_diverged", str(exc)
    if stop.reason:
        stop_reason = stop.reason
    wall = time.perf_counter() - wall0
    pq.write_table(pa.table({"t": t[:k], "knee_angle_rad": knee[:k],
                             "knee_torque_nm": knee_tau[:k], "ankle_torque_nm": ankle_tau[:k],
                             "state": state[:k], "compute_us": compute_us[:k]}),
                   out / "peer.parquet")
    truth = dev.truth()
    skip = cfg.gait.stand_s + cfg.gait.ramp_s
    ref = onsets(truth["t"], truth["grf_right_n"] > cfg.outcome.contact_force_n)
    summary: dict[str, Any] = {
        **ident,
        "controller": name, "description": description, "device": dev.tag,
        "terrain": cfg.terrain.kind,
        "input": dev.source, "rate_hz": rate_hz, "frames": k,
        "duration_s": round(k / rate_hz, 3), "stop_reason": stop_reason,
        "stop_detail": detail, "wall_s": round(wall, 3),
        "compute_us_p50": round(float(np.percentile(compute_us[:k], 50)), 2) if k else None,
        "compute_us_p99": round(float(np.percentile(compute_us[:k], 99)), 2) if k else None,
        **body_outcomes(truth, out, dev.body_weight_n, cfg.outcome.fall_height_m,
                        cfg.outcome.contact_force_n, skip),
    }
    if states:
        summary["time_in_state_s"] = {s: round(float(np.sum(state[:k] == i)) / rate_hz, 3)
                                      for i, s in enumerate(states)}
        last, first = len(states) - 1, 0
        on = t[1:k][(state[1:k] == first) & (state[:k - 1] == last)] if k > 1 \
            else np.zeros(0)
        summary["strikes"] = {
            "tolerance_s": STRIKE_TOLERANCE_S, "scored_from_s": skip,
            "prosthetic": {"stance_onsets": score(match_events(
                on[on >= skip - STRIKE_TOLERANCE_S], ref[ref >= skip], STRIKE_TOLERANCE_S,
                "mujoco", "prosthetic"))}}
    if states:
        def label_at(x: float) -> tuple[str, str]:
            i = int(np.clip(np.searchsorted(t[:k], x) - 1, 0, max(k - 1, 0)))
            nm = states[int(state[i])] if k else ""
            return nm, "tab:blue" if "stance" in nm else "tab:green"
    else:
        def label_at(x: float) -> tuple[str, str]:
            return name, "tab:gray"
    save_snapshots(out / "snapshots.npz", dev, label_at)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def run_osl_fsm(out: Path, duration_s: float = 30.0, rate_hz: float = 1000.0,
                seed: int | None = None, terrain: str | None = None) -> dict[str, Any]:
    """The OSL FSM on the MuJoCo OSL (``kneectl run --device mujoco --controller osl-fsm``)."""
    return run_law(out, lambda dev: osl_fsm_law(dev.mass_kg)[0], "osl-fsm", STATES,
                   duration_s, rate_hz, seed,
                   "MyoSuite 3.0.0 MyoOSLController (vendored, Apache-2.0), default parameters",
                   terrain)
