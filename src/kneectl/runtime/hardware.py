"""``kneectl run --device osl|lsl``: the controller on the Open-Source Leg or a live stream.

* ``lsl``: pressures from the LSL stream named in ``runtime.toml`` ``[lsl]`` (``--lsl-stream``),
  the controller's state on an outlet (:mod:`kneectl.devices.lsl`); the knee is the stream's
  (channels 5-6) or, for a stream of insoles alone, a simulated knee test rig driven by the
  commanded torque (``[lsl] knee``; ``summary.json`` ``knee_source`` says which);
* ``osl``: the OSL knee through opensourceleg (:mod:`kneectl.devices.osl`; ``[osl]`` in
  ``runtime.toml``), the pressures from a recording played on the clock (default: the bundled
  sample) or from LSL (``--lsl-stream``); ``--osl-offline``: no hardware and no opensourceleg -
  the adapter on kneectl's stand-ins of opensourceleg's actuator and joint encoder, whose
  readings come from a simulated plant driven by the commanded current
  (:mod:`kneectl.devices.osl_offline`): the walking leg of ``--device sim`` on the recording
  (INPUT, default the bundled sample; its insoles are the recording at the plant's time), or
  the unloaded knee test rig with live insoles (``--lsl-stream``).

Both run real time by default, until ``--duration`` or Ctrl-C, into the same outputs as the
simulated leg (``loop.parquet``, ``summary.json``, ``run.json``, ``faults.jsonl``);
``summary.json``'s ``knee_source`` names where the knee's readings came from (``hardware``, the
stream's, or ``simulated: ...``) and ``simulated_leg`` the plant of a simulated one.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from kneectl.devices.device import Command, Device, InsoleSource, RecordedInsoles, SensorFrame
from kneectl.devices.sim import SimulatedKnee
from kneectl.errors import InputError
from kneectl.regulation.pid import load_regulator_config
from kneectl.runtime.compose import (
    DEFAULT_MASS_KG,
    Insoles,
    build_controller,
    default_mass,
    load_calibration,
    sim_device,
)
from kneectl.runtime.config import RuntimeConfig, load_runtime_config
from kneectl.runtime.loop import LoopStats
from kneectl.runtime.session import Monitor, run_session


def simulated_knee(rt: RuntimeConfig, rate_hz: float, brake: bool = True) -> SimulatedKnee:
    """The knee test rig behind a device without a knee of its own (``[sim]``'s sensors, the
    regulator's output limit as its motor's; ``brake``: the simulated stance brake)."""
    s = rt.sim
    kw: dict[str, Any] = {} if brake else {"brake_capacity_nm": 0.0}
    return SimulatedKnee(rate_hz, load_regulator_config().output_limit_nm,
                         encoder_bits=s.encoder_bits, velocity_noise_rad_s=s.velocity_noise_rad_s,
                         moment_noise_nm=s.moment_noise_nm, seed=s.seed, **kw)


def hardware_device(kind: str, rt: RuntimeConfig, input: Path | None = None,
                    lsl_stream: str | None = None, osl_offline: bool = False,
                    rate_hz: float | None = None, mass_kg: float | None = None,
                    prosthetic_side: str = "right") -> Device:
    """The ``osl`` or ``lsl`` device described by ``rt`` (``rate_hz``: the control rate, which a
    simulated plant is stepped at; ``mass_kg``: the walking leg's body mass, offline)."""
    rate = float(rate_hz or rt.loop.rate_hz)
    if kind == "lsl":
        from kneectl.devices.lsl import LslDevice, LslInsoles

        return LslDevice(LslInsoles(lsl_stream or rt.lsl.insole_stream,
                                    timeout_s=rt.lsl.resolve_timeout_s), rt.lsl.outlet_stream,
                         knee=rt.lsl.knee, simulated_knee=simulated_knee(rt, rate))
    if kind != "osl":
        raise InputError(f"unknown device '{kind}' (known: sim, replay, osl, lsl)")
    c = rt.osl
    if osl_offline:
        return offline_osl_device(rt, rate, input, lsl_stream, mass_kg, prosthetic_side)
    from kneectl.devices.osl import OSLKnee, _osl

    _osl()
    insoles: InsoleSource
    if lsl_stream is not None:
        from kneectl.devices.lsl import LslInsoles

        insoles = LslInsoles(lsl_stream, timeout_s=rt.lsl.resolve_timeout_s)
    else:
        ins = Insoles(input)
        insoles = RecordedInsoles(ins.raw, ins.available, ins.rate_hz)
    from opensourceleg.actuators.dephy import DephyActuator

    act = DephyActuator(tag="knee", port=c.port, gear_ratio=c.gear_ratio,
                        frequency=c.frequency_hz, offline=False)
    enc = None
    if c.joint_encoder:
        from opensourceleg.sensors.encoder import AS5048B

        enc = AS5048B(tag="knee_joint_encoder", offline=False)
    return OSLKnee(act, insoles, joint_encoder=enc, flexion_sign=c.flexion_sign)


def offline_osl_device(rt: RuntimeConfig, rate_hz: float, input: Path | None = None,
                       lsl_stream: str | None = None, mass_kg: float | None = None,
                       prosthetic_side: str = "right") -> Device:
    """``--device osl --osl-offline``: the OSL adapter on the stand-ins of
    :mod:`kneectl.devices.osl_offline`, the walking leg on the recording behind them (with
    ``lsl_stream``: the knee test rig, the insoles live); no stance brake (the OSL has none)."""
    from kneectl.devices.osl import OSLKnee
    from kneectl.devices.osl_offline import OfflineActuator, OfflineJointEncoder, OfflineOSL

    c = rt.osl
    insoles: InsoleSource
    if lsl_stream is not None:
        from kneectl.devices.lsl import LslInsoles

        hw = OfflineOSL(simulated_knee(rt, rate_hz, brake=False), c.gear_ratio, c.flexion_sign)
        insoles = LslInsoles(lsl_stream, timeout_s=rt.lsl.resolve_timeout_s)
    else:
        ins = Insoles(input)
        # hardware runs until --duration or Ctrl-C: the recording starts over at its end
        leg = sim_device(ins, "walking", default_mass(input, mass_kg), rate_hz, rt.sim,
                         prosthetic_side, repeat=True)
        leg.leg.actuator.brake_capacity_nm = 0.0
        hw = OfflineOSL(leg, c.gear_ratio, c.flexion_sign)
        insoles = hw.insoles
    act = OfflineActuator(hw, tag="knee", frequency=c.frequency_hz)
    enc = OfflineJointEncoder(hw) if c.joint_encoder else None
    return OSLKnee(act, insoles, joint_encoder=enc, flexion_sign=c.flexion_sign, offline=hw)


def knee_source(dev: Device) -> dict[str, Any]:
    """``summary.json``'s ``knee_source`` (and ``simulated_leg`` for a simulated plant)."""
    from kneectl.devices.lsl import LslDevice
    from kneectl.devices.osl import OSLKnee

    if isinstance(dev, LslDevice):
        out: dict[str, Any] = {"knee_source": dev.knee_text}
        if dev.knee_source == "simulated":
            out["simulated_leg"] = SimulatedKnee.text
        return out
    if isinstance(dev, OSLKnee) and dev.offline is not None:
        return {"knee_source": "simulated: " + dev.offline.text,
                "simulated_leg": dev.offline.text}
    return {"knee_source": "hardware", "simulated_leg": "none (hardware)"}


def _on_knee_rig(dev: Device) -> bool:
    from kneectl.devices.lsl import LslDevice
    from kneectl.devices.osl import OSLKnee

    if isinstance(dev, LslDevice):
        return dev.knee_source == "simulated"
    return (isinstance(dev, OSLKnee) and dev.offline is not None
            and isinstance(dev.offline.plant, SimulatedKnee))


def run_hardware(kind: str, out: Path, duration_s: float | None, rate_hz: float | None,
                 realtime: bool, calibration: Path | None, mass_kg: float | None,
                 regulator: str, tg_mode: str, table: Path | None,
                 status: Callable[[SensorFrame, Command, LoopStats], None] | None,
                 input: Path | None = None, lsl_stream: str | None = None,
                 osl_offline: bool = False, monitor: Monitor | None = None) -> dict[str, Any]:
    rt = load_runtime_config()
    rate = float(rate_hz or rt.loop.rate_hz)
    if mass_kg is not None and not mass_kg > 0:
        raise InputError(f"body mass must be > 0 kg, got {mass_kg}")
    offline_walk = kind == "osl" and osl_offline and lsl_stream is None
    # the offline walking leg's person: the bundled sample's subject (83 kg) or 70 kg
    mass = (default_mass(input, mass_kg) if offline_walk
            else DEFAULT_MASS_KG if mass_kg is None else mass_kg)
    from kneectl.recognition.config import load_prm_config

    dev = hardware_device(kind, rt, input, lsl_stream, osl_offline, rate, mass,
                          load_prm_config().prosthetic_side)
    cal = load_calibration(calibration) if calibration is not None else None
    # the insoles' rate is known once the stream is open
    dev.start()
    try:
        src = knee_source(dev)
        # the TG moment as feed-forward is for a loaded leg: not on the unloaded knee rig
        # (as --device sim --leg rig)
        ctrl, manifest = build_controller(dev, rate, regulator, tg_mode, mass,
                                          not _on_knee_rig(dev), cal, table, rt)
        n = None if duration_s is None else int(round(duration_s * rate))
        return run_session(ctrl, dev, out, manifest, n, realtime, rt.loop, status,
                           extra={"body_mass_kg": mass, "tg_mode": tg_mode, **src},
                           monitor=monitor)
    finally:
        dev.stop()
