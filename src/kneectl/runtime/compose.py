"""Building a run: a device, and a controller from configuration and that device.

This is the one place a run is composed (``kneectl run``, ``kneectl replay``, the benchmarks
and the evaluation all call it): :class:`Insoles` reads a recording (layout, whole-recording
calibration, foot forces), :func:`sim_device` / :func:`replay_device` make a device from it,
:func:`build_controller` a controller for a device from the packaged (or given) configuration
files, :func:`plan_run` the whole run on a recording (body mass, which leg, device, faults,
controller), :func:`controller_manifest` / :func:`controller_from_manifest` write and read
everything the controller was built from (``run.json``), so that ``kneectl replay`` builds the
same controller.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from kneectl import __version__
from kneectl._config import StrictModel, load_model, package_data_path
from kneectl._io import atomic_write_bytes
from kneectl.devices.device import NAN, Device, DeviceWrapper, SensorFrame, nan_pressure_at
from kneectl.devices.sim import RecordingReplay, SimulatedLeg
from kneectl.errors import InputError
from kneectl.plant.leg import KneeTestRig, WalkingLegSim
from kneectl.plant.thigh import load_thigh_template
from kneectl.recognition.config import PRMConfig, load_prm_config
from kneectl.regulation.pid import RegulatorConfig, load_regulator_config
from kneectl.regulation.protocol import DESCRIPTIONS, REGULATORS
from kneectl.resources import default_table_path, sample_path
from kneectl.runtime.config import (
    ControlConfig,
    LoopConfig,
    RuntimeConfig,
    SimSensorConfig,
    StartupConfig,
    load_runtime_config,
)
from kneectl.runtime.controller import PRM_AUX_CHANNELS, Controller
from kneectl.runtime.faults import FaultInjector, Injection, check_injections
from kneectl.runtime.safety import SafetyConfig, load_safety_config
from kneectl.sensing.calibration import Calibration, calibrate, check_feet_loaded
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.recording import check_body_mass
from kneectl.sensing.side import Side
from kneectl.sensing.sources import read_recording
from kneectl.trajectory.config import TGConfig, load_tg_config
from kneectl.trajectory.table import CompiledTable, load_table

if TYPE_CHECKING:
    from kneectl.devices.osl_mujoco import MuJoCoConfig

# GaCo01's weight in gaitpdb's demographics.txt (the bundled sample's subject)
SAMPLE_MASS_KG = 83.0
DEFAULT_MASS_KG = 70.0
TG_MODES = ("time", "static", "linear")


# -- recordings -----------------------------------------------------------------------------
class Insoles:
    """A recording's four localized pressures, its rate and its foot forces."""

    def __init__(self, path: Path | None, fmt: str | None = None,
                 layout: str | None = None, time_unit: str = "s",
                 nan_policy: Literal["error", "hold"] = "hold") -> None:
        self.path = p = path or sample_path()
        # non-finite samples held at the previous value and counted (``nan_policy="error"``:
        # refused), as ``kneectl recognize`` does
        rec = read_recording(p, fmt, nan_policy=nan_policy, time_unit=time_unit)
        self.nonfinite_held = int(rec.meta.get("repaired_samples", 0))
        self.nonfinite_first = rec.meta.get("repaired_first", "")
        self.layout_name, lay = resolve_layout(rec, layout)
        self.layout_kind = lay.kind
        self.layout_zero = lay.zero
        lp = LocalizedPressures(rec, lay)
        self.recording = rec
        self.raw = lp.raw
        self.available = lp.available
        self.rate_hz = float(rec.sampling_rate_hz)
        self.duration_s = float(rec.duration_s)
        self.is_sample = path is None
        self._n = self.raw.shape[0]

    def cut(self, max_duration_s: float) -> None:
        """Keep only the first ``max_duration_s`` (s) of the recording."""
        n = min(self._n, max(1, int(round(max_duration_s * self.rate_hz))))
        self._n = n
        self.raw = self.raw[:n]
        self.duration_s = n / self.rate_hz

    def foot_force(self, side: str, mass_kg: float) -> np.ndarray:
        """The prosthetic foot's recorded total force scaled to the body weight (the insoles'
        newtons are not absolute - the bundled sample's mean total force is 1.34 x its
        subject's weight - but over whole strides the two feet's mean total force is the body
        weight, so ``force * m g / mean(L_total + R_total)`` over the frames whose total is
        finite and at most 10 x its median). A C3D trial's plates measure
        newtons and see one foot at a time: their force is applied as measured."""
        ch = self.recording.channels
        own = f"{Side.parse(side).prefix}_total"
        if not {"L_total", "R_total"} <= set(ch):
            raise InputError(f"{self.path}: the walking leg needs each foot's total vertical "
                             "force (channels L_total, R_total, as in gaitpdb); use --leg rig")
        total = (ch["L_total"] + ch["R_total"])[:self._n]
        # force plates measure newtons, one foot at a time (the mean total is not the body
        # weight): applied as measured; insoles are scaled to the body weight
        plates = self.layout_name.startswith("c3d")
        # an absurd sample (a 1e30 glitch) is the sensor's, not the world's: it must not set
        # the scale (one of them made the whole simulated walk weightless) nor kick the
        # simulated leg. Ten times the typical total is far above any real foot load: the
        # body weight for plates (their median is a noise floor when the feet are mostly
        # off them), the median total for insoles (uncalibrated newtons)
        ok = np.isfinite(total)
        if ok.any():
            ref = mass_kg * 9.81 if plates else float(np.median(total[ok]))
            if ref > 0:
                ok &= total <= 10.0 * ref
        if not ok.any() or float(np.mean(total[ok])) <= 0:
            raise InputError(f"{self.path}: channels L_total/R_total carry no load")
        scale = 1.0 if plates else mass_kg * 9.81 / float(np.mean(total[ok]))
        force = np.nan_to_num(ch[own][:self._n], nan=0.0)  # a new array: edited in place
        # the world's force holds its last plausible value over such samples (the controller
        # still sees them in the pressures, where the supervisor must catch them)
        for k in np.flatnonzero(~ok):
            force[k] = force[k - 1] if k > 0 else 0.0
        return np.asarray(force * scale)


def default_mass(path: Path | None, mass_kg: float | None) -> float:
    """``mass_kg``, or 83 kg for the bundled sample (its subject's), else 70 kg."""
    m = (SAMPLE_MASS_KG if path is None else DEFAULT_MASS_KG) if mass_kg is None else mass_kg
    if not m > 0:
        raise InputError(f"body mass must be > 0 kg, got {m}")
    return float(m)


def sim_device(insoles: Insoles, leg: str, mass_kg: float, rate_hz: float,
               sensors: SimSensorConfig | None = None, prosthetic_side: str = "right",
               repeat: bool = False) -> SimulatedLeg:
    """The simulated leg (``walking`` or ``rig``) driven by the recording's insoles."""
    s = sensors or SimSensorConfig()
    if leg == "walking":
        force = insoles.foot_force(prosthetic_side, mass_kg)
        sim: KneeTestRig | WalkingLegSim = WalkingLegSim(load_thigh_template())
    elif leg == "rig":
        force = None
        sim = KneeTestRig()
    else:
        raise InputError(f"unknown leg '{leg}' (known: walking, rig)")
    sim.actuator.motor_limit_nm = load_regulator_config().output_limit_nm
    return SimulatedLeg(insoles.raw, insoles.available, insoles.rate_hz, rate_hz, sim, force,
                        prosthetic_side, encoder_bits=s.encoder_bits,
                        velocity_noise_rad_s=s.velocity_noise_rad_s,
                        moment_noise_nm=s.moment_noise_nm, force_noise_n=s.force_noise_n,
                        seed=s.seed, repeat=repeat, source=str(insoles.path),
                        gyro_noise_rad_s=s.gyro_noise_rad_s)


def replay_device(insoles: Insoles, rate_hz: float) -> RecordingReplay:
    return RecordingReplay(insoles.raw, insoles.available, insoles.rate_hz, rate_hz,
                           source=str(insoles.path))


def inject_nan(device: Device, at_s: float | None) -> Device:
    """A NaN on the left heel's pressure sample at ``at_s`` (s); see :func:`inject_faults`
    for ``--inject``."""
    if at_s is None:
        return device
    seq = int(round(at_s * device.pressure_rate_hz))
    return DeviceWrapper(device, on_read=nan_pressure_at(seq))


def inject_faults(device: Device, controller: Controller, injections: list[Injection],
                  calibration: Calibration) -> Device:
    """``--inject KIND@T...`` (:mod:`kneectl.runtime.faults`) through the hooks: a
    :class:`~kneectl.devices.device.DeviceWrapper` corrupts the frames read (pressure samples,
    their timestamps and arrival; encoder and velocity readings), the controller's
    ``command_hook`` the regulator's command and ``extra_compute`` the period's compute time,
    and a simulated leg's ``load_factor`` / ``actuator_gain`` its plant. ``calibration`` sizes
    the pressure faults in body weights."""
    if not injections:
        return device
    inj = FaultInjector(injections, calibration.weight, calibration.zero)
    seq = [-1, -1]  # the device's last sample, the last one delivered
    held: list[tuple[tuple[float, float, float, float], float]] = [((NAN, NAN, NAN, NAN), NAN)]

    def on_read(f: SensorFrame) -> SensorFrame:
        if f.pressure_seq != seq[0]:
            seq[0] = f.pressure_seq
            arrives, ft, p = inj.frame(f.t, f.pressure_t, f.pressures)
            if arrives:  # a dropped sample: the controller sees no new one
                seq[1] += 1
                held[0] = (p, ft)
        th, dth = inj.reading(f.t, f.knee_angle_rad, f.knee_velocity_rad_s)
        return f._replace(pressures=held[0][0], pressure_seq=seq[1], pressure_t=held[0][1],
                          knee_angle_rad=th, knee_velocity_rad_s=dth)

    controller.command_hook = inj.command
    controller.extra_compute = inj.extra_compute_s
    inner = device.inner if isinstance(device, DeviceWrapper) else device
    if hasattr(inner, "load_factor") and hasattr(inner, "actuator_gain"):
        # a simulated plant (walking leg, knee rig, MuJoCo): its load and actuator faults
        inner.load_factor = inj.load_factor
        inner.actuator_gain = inj.actuator
    return DeviceWrapper(device, on_read=on_read)


# -- calibration files ----------------------------------------------------------------------
class CalibrationFile(StrictModel):
    """``kneectl calibrate --out calib.toml``: the zero and weight values (FIG. 16/17)."""

    zero: tuple[float, float, float, float]
    weight: float
    method: str
    span_s: tuple[float, float]
    source: str = ""

    def calibration(self, source: str = "calibration") -> Calibration:
        if not (math.isfinite(self.weight) and self.weight > 0):
            raise InputError(f"{source}: field 'weight': {self.weight!r} is not a positive "
                             "number")
        if not all(math.isfinite(z) for z in self.zero):
            raise InputError(f"{source}: field 'zero': {list(self.zero)!r} are not all finite")
        return Calibration(self.zero, self.weight, self.method, self.span_s)


def calibration_of(insoles: Insoles, prm: PRMConfig | None = None) -> CalibrationFile:
    """Zero and weight values from a whole recording (:func:`calibrate`)."""
    cfg = prm or load_prm_config()
    # sensors that read 0 unloaded (force plates) give their zero; the recording the weight
    c = calibrate(insoles.raw, insoles.available, insoles.rate_hz,
                  float(insoles.recording.t[0]), cfg.calibration,
                  zero=(0.0, 0.0, 0.0, 0.0) if insoles.layout_zero == "sensor" else None,
                  source=str(insoles.path))
    return CalibrationFile(zero=c.zero, weight=c.weight, method=c.method, span_s=c.span_s,
                           source=str(insoles.path))


def write_calibration(cal: CalibrationFile, path: Path) -> None:
    z = ", ".join(repr(float(v)) for v in cal.zero)
    text = (f"# kneectl {__version__} calibrate: zero and weight values (patent FIG. 16/17)\n"
            f"source = {_toml_str(cal.source)}\nmethod = {_toml_str(cal.method)}\n"
            f"weight = {float(cal.weight)!r}\nzero = [{z}]\n"
            f"span_s = [{float(cal.span_s[0])!r}, {float(cal.span_s[1])!r}]\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode())


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def load_calibration(path: Path) -> Calibration:
    return load_model(CalibrationFile, path).calibration(str(path))


# -- the controller -------------------------------------------------------------------------
def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


PRM_TABLES = ("portions.toml", "sensor_states.toml", "phases.toml")
"""The PRM's packaged rule tables: not in a run's manifest as values, so their hashes are (a
replay with other tables differs, and says why)."""


def prm_tables_sha256() -> dict[str, str]:
    """The sha256 of each packaged PRM rule table (:data:`PRM_TABLES`)."""
    return {name: _sha256(package_data_path(name)) for name in PRM_TABLES}


def build_controller(device: Device, rate_hz: float, regulator: str = "pid",
                     tg_mode: str = "time", mass_kg: float = DEFAULT_MASS_KG,
                     feedforward: bool = True, calibration: Calibration | None = None,
                     table: Path | None = None, runtime: RuntimeConfig | None = None,
                     prm: PRMConfig | None = None, reg: RegulatorConfig | None = None,
                     safety: SafetyConfig | None = None,
                     tg: TGConfig | None = None) -> tuple[Controller, dict[str, Any]]:
    """A controller for ``device`` from the packaged configuration (or the given models), and
    its manifest (everything it was built from, for ``run.json``)."""
    if regulator not in REGULATORS:
        raise InputError(f"unknown regulator '{regulator}' (known: {', '.join(REGULATORS)})")
    if tg_mode not in TG_MODES:
        raise InputError(f"unknown TG mode '{tg_mode}' (known: {', '.join(TG_MODES)})")
    if not rate_hz > 0:
        raise InputError(f"--rate must be > 0 Hz, got {rate_hz}")
    if rate_hz < device.pressure_rate_hz:
        raise InputError(f"--rate {rate_hz:g} Hz is below the insoles' "
                         f"{device.pressure_rate_hz:g} Hz")
    table_path = table or default_table_path()
    rt = runtime or RuntimeConfig()
    prm = prm or load_prm_config()
    reg = reg or load_regulator_config()
    safety = safety or load_safety_config()
    tg = tg or load_tg_config()
    ctrl = Controller(prm, CompiledTable(load_table(table_path)), reg, safety, rate_hz,
                      device.pressure_rate_hz, device.available, regulator, tg_mode, tg,
                      mass_kg, feedforward, calibration, rt.startup, control=rt.control,
                      aux_channels=device.aux_channels)
    manifest = {
        "kneectl": __version__, "regulator": regulator, "tg_mode": tg_mode,
        "mass_kg": mass_kg, "feedforward": feedforward, "rate_hz": rate_hz,
        "pressure_rate_hz": device.pressure_rate_hz, "available": list(device.available),
        "aux_channels": sorted(device.aux_channels),
        "calibration": None if calibration is None else {
            "zero": list(calibration.zero), "weight": calibration.weight,
            "method": calibration.method, "span_s": list(calibration.span_s)},
        "table": str(table_path), "table_sha256": _sha256(table_path),
        "prm_tables_sha256": prm_tables_sha256(),
        "prm": prm.model_dump(mode="json"), "regulator_config": reg.model_dump(mode="json"),
        "safety": safety.model_dump(mode="json"), "tg": tg.model_dump(mode="json"),
        "startup": rt.startup.model_dump(mode="json"),
        "control": rt.control.model_dump(mode="json"),
        "loop": rt.loop.model_dump(mode="json"),
    }
    return ctrl, manifest


def _control_of(m: dict[str, Any]) -> ControlConfig:
    """The ``[control]`` section a logged run ran with: a manifest written before
    ``sample_slices`` existed split a sample's work in two; one without ``control`` predates
    the split (one period)."""
    ctl = dict(m.get("control", {"split_sample_work": False}))
    ctl.setdefault("sample_slices", 2)
    return ControlConfig.model_validate(ctl)


def controller_from_manifest(m: dict[str, Any], source: str = "run.json") -> Controller:
    """The controller a run's manifest describes (its configuration as it was, not as the
    packaged files are now); the table must be the same file (checked by its hash)."""
    try:
        table = Path(m["table"])
        if not table.exists() or _sha256(table) != m["table_sha256"]:
            raise InputError(f"{source}: the TG table {table} is missing or has changed")
        cal = m["calibration"]
        av = m["available"]
        for name in ("rate_hz", "pressure_rate_hz", "mass_kg"):
            v = m[name]
            if not (isinstance(v, int | float) and not isinstance(v, bool)
                    and math.isfinite(v) and v > 0):
                raise InputError(f"{source}: field '{name}': {v!r} is not a positive number")
        return Controller(
            PRMConfig.model_validate(m["prm"]), CompiledTable(load_table(table)),
            RegulatorConfig.model_validate(m["regulator_config"]),
            SafetyConfig.model_validate(m["safety"]), float(m["rate_hz"]),
            float(m["pressure_rate_hz"]), (bool(av[0]), bool(av[1]), bool(av[2]), bool(av[3])),
            m["regulator"], m["tg_mode"], TGConfig.model_validate(m["tg"]),
            float(m["mass_kg"]), bool(m["feedforward"]),
            None if cal is None else Calibration(tuple(cal["zero"]), float(cal["weight"]),
                                                 cal["method"], tuple(cal["span_s"])),
            StartupConfig.model_validate(m["startup"]),
            control=_control_of(m),
            aux_channels=_aux_of(m, source))
    except KeyError as exc:
        raise InputError(f"{source}: field {exc} missing") from None


def _aux_of(m: dict[str, Any], source: str) -> frozenset[str]:
    """The manifest's PRM aux channels (runs from before the field had none)."""
    aux = m.get("aux_channels", [])
    if not isinstance(aux, list) or not set(map(str, aux)) <= PRM_AUX_CHANNELS:
        raise InputError(f"{source}: field 'aux_channels': {aux!r} is not a list of "
                         f"{', '.join(sorted(PRM_AUX_CHANNELS))}")
    return frozenset(str(c) for c in aux)


# -- a run on a recording -------------------------------------------------------------------
@dataclass
class RunPlan:
    """A run composed and not started: the controller, the (fault-injecting) device, the
    manifest (``run.json``), the summary's extra fields and the loop settings."""

    controller: Controller
    device: Device
    manifest: dict[str, Any]
    extra: dict[str, Any]
    n_periods: int | None       # None: until the recording ends
    loop: LoopConfig
    insoles: Insoles | None     # None: the device makes its own pressures (MuJoCo)
    mass_kg: float
    t0_s: float                 # the recording's first time stamp (s)


_LEG_TEXT = {
    "walking": "walking leg: Popović's thigh/shank model (Table 1 body), hip fixed, thigh "
               "replaying the BMClab thigh template locked to the TG's gait cycle, the "
               "prosthetic foot's recorded force (scaled to the body weight) applied at a "
               "foot-model centre of pressure towards the hip; ideal motor limited to the "
               "regulator's output limit",
    "rig": "knee test rig: thigh held vertical, Table 1 shank under gravity, ideal motor "
           "limited to the regulator's output limit",
}


def plan_run(path: Path | None, mass_kg: float | None, inject_nan_at_s: float | None,
             fmt: str | None = None, layout: str | None = None, table: Path | None = None,
             leg: str = "walking", regulator: str = "pid", tg_mode: str = "time",
             injections: list[Injection] | None = None, max_duration_s: float | None = None,
             *, device: str = "sim", calibration: Path | None = None,
             rate_hz: float | None = None, duration_s: float | None = None,
             runtime: RuntimeConfig | None = None, stance_envelope: bool = True,
             prm: PRMConfig | None = None, time_unit: str = "s",
             nan_policy: Literal["error", "hold"] = "hold") -> RunPlan:
    """Compose a run of the controller on a recording (default: the bundled sample): the
    simulated leg (``device="sim"``: ``leg`` walking or rig) or open loop
    (``device="replay"``), the controller from the configuration, faults injected.

    ``mass_kg``: the simulated person's body mass; ``None``: the file's (a C3D's), 83 kg for
    the bundled sample (its subject's), else 70 kg. ``calibration``: a calibration file
    (``kneectl calibrate``); ``None``: online calibration at start-up. ``injections``: faults
    (:mod:`kneectl.runtime.faults`), ``inject_nan_at_s`` one NaN pressure sample.
    ``max_duration_s`` cuts the recording; ``duration_s`` longer than it repeats it.
    ``prm``: the PRM configuration (``--config``, ``--side``: its ``prosthetic_side`` is the
    simulated leg's prosthetic side too); ``None``: the packaged prm.toml. ``time_unit``: the
    unit of a CSV/Parquet frame table's ``t`` column (``"s"`` or ``"ms"``). ``nan_policy``: the
    recording's non-finite samples held and counted (``"hold"``) or refused (``"error"``).
    """
    if leg not in ("walking", "rig"):
        raise InputError(f"unknown leg '{leg}' (known: walking, rig)")
    if regulator not in REGULATORS:
        raise InputError(f"unknown regulator '{regulator}' (known: {', '.join(REGULATORS)})")
    if tg_mode not in TG_MODES:
        raise InputError(f"unknown TG mode '{tg_mode}' (known: {', '.join(TG_MODES)})")
    if device not in ("sim", "replay"):
        raise InputError(f"unknown recording device '{device}' (known: sim, replay)")
    check_body_mass(mass_kg, "--mass")
    prm = prm or load_prm_config()
    rt = runtime or load_runtime_config()
    rate = float(rate_hz or rt.loop.rate_hz)
    ins = Insoles(path, fmt, layout, time_unit, nan_policy)
    rec = ins.recording
    # --mass wins, then the file's own (a C3D's PROCESSING:Bodymass), then the defaults
    mass_source = "--mass"
    if mass_kg is None and "body_mass_kg" in rec.meta:
        mass = float(rec.meta["body_mass_kg"])
        mass_source = f"the file's {rec.meta.get('body_mass_source', 'body mass')}"
    elif mass_kg is None:
        mass = default_mass(path, None)
        mass_source = ("the bundled sample's subject (gaitpdb demographics)" if path is None
                       else f"default {DEFAULT_MASS_KG:g} kg (none given, none in the file)")
    else:
        mass = float(mass_kg)
    check_body_mass(mass, f"{ins.path}: body mass ({mass_source})")
    if ins.layout_kind == "insole" and not ins.layout_name.startswith("c3d"):
        # a prosthesis must not start on a dead insole (force plates are not insoles)
        check_feet_loaded(ins.raw, ins.available, str(ins.path))
    if max_duration_s is not None:
        ins.cut(max_duration_s)
    cal = load_calibration(calibration) if calibration is not None else None
    repeat = duration_s is not None and duration_s > ins.duration_s
    dev: Device
    if device == "sim":
        dev = sim_device(ins, leg, mass, rate, rt.sim, prm.prosthetic_side, repeat=repeat)
    else:
        dev = replay_device(ins, rate)
    inj = list(injections or [])
    if inject_nan_at_s is not None:
        if not math.isfinite(inject_nan_at_s):
            raise InputError(f"--inject-nan-at: need a finite time (s), got {inject_nan_at_s}")
        # one sample of NaN on the first pressure channel, relative to the recording's start
        inj.append(Injection("nan", inject_nan_at_s - float(rec.t[0]), 0.5 / ins.rate_hz,
                             "fr1"))
    check_injections(inj, duration_s if duration_s is not None else ins.duration_s)
    ctrl, manifest = build_controller(dev, rate, regulator, tg_mode, mass,
                                      feedforward=device == "replay" or leg == "walking",
                                      calibration=cal, table=table, runtime=rt, prm=prm)
    ctrl.stance_envelope = stance_envelope
    # pressure faults are sized in body weights: the recording's own calibration sizes them
    dev_w = (inject_faults(dev, ctrl, inj, cal or calibration_of(ins).calibration())
             if inj else dev)
    n = None if duration_s is None else int(round(duration_s * rate))
    extra: dict[str, Any] = {
        "body_mass_kg": mass, "body_mass_source": mass_source, "tg_mode": tg_mode,
        "prosthetic_side": prm.prosthetic_side,
        "simulated_leg": _LEG_TEXT[leg] if device == "sim" else
        "none (open loop: an ideal position-controlled knee follows the set point)",
        "regulator_text": DESCRIPTIONS[regulator] + f" at {rate:g} Hz" + (
            " + the TG moment as feed-forward" if ctrl.regulator.uses_feedforward
            and (leg == "walking" or device == "replay") else ""),
        "injections": [f"{i.kind}@{i.t_s:g}+{i.duration_s:g}:{i.channel}" for i in inj],
        "input_nonfinite_samples": {"policy": nan_policy, "held": ins.nonfinite_held,
                                    "first": ins.nonfinite_first or None},
    }
    return RunPlan(ctrl, dev_w, manifest, extra, n, rt.loop, ins, mass, float(rec.t[0]))


# -- a run on the MuJoCo OSL ----------------------------------------------------------------
MUJOCO_DURATION_S = 30.0


def plan_mujoco_run(duration_s: float | None = None, table: Path | None = None,
                    regulator: str = "pid", tg_mode: str = "time",
                    injections: list[Injection] | None = None, *,
                    calibration: Path | None = None, rate_hz: float | None = None,
                    runtime: RuntimeConfig | None = None, stance_envelope: bool = True,
                    prm: PRMConfig | None = None, model_path: Path | None = None,
                    seed: int | None = None, terrain: str | None = None,
                    mujoco_config: MuJoCoConfig | None = None) -> RunPlan:
    """Compose a run of the controller on the Open-Source Leg in MuJoCo
    (:class:`~kneectl.devices.osl_mujoco.OSLMuJoCo`, ``kneectl run --device mujoco``): the
    body mass is the model's (73.7 kg), the prosthetic side its right, the pressures the
    simulated insoles' (N, calibrated by construction: zero 0 N, the model's weight) unless
    ``calibration`` is given; ``terrain``: what the human walks on (``mujoco.toml``
    ``[terrain] kind``; None: the file's, level); ``mujoco_config``: a
    :class:`~kneectl.devices.osl_mujoco.MuJoCoConfig` to run instead of the packaged one
    (with ``terrain`` its kind is set), e.g. stairs of another rise.
    The device is started here (the model loaded), so that a missing package or a bad model
    file fails before any output is written."""
    from kneectl.devices.osl_mujoco import OSLMuJoCo, mujoco_config_for

    mj_cfg = mujoco_config_for(terrain)  # a bad --terrain before the model is loaded
    if mujoco_config is not None:
        mj_cfg = mujoco_config if terrain is None else mujoco_config.model_copy(
            update={"terrain": mujoco_config.terrain.model_copy(update={"kind": terrain})})
    prm = prm or load_prm_config()
    if prm.prosthetic_side != "right":
        raise InputError("--side left: the MuJoCo model's prosthesis is on the right")
    rt = runtime or load_runtime_config()
    rate = float(rate_hz or rt.loop.rate_hz)
    dur = MUJOCO_DURATION_S if duration_s is None else float(duration_s)
    inj = list(injections or [])
    check_injections(inj, dur)  # the cheap checks first: starting the model takes ~2 s
    cal_file = load_calibration(calibration) if calibration is not None else None
    dev = OSLMuJoCo(rate, cfg=mj_cfg, model_path=model_path, seed=seed)
    dev.start()
    mass = dev.mass_kg
    # the simulated insoles measure newtons with no offset: their calibration is known (zero
    # 0 N, the model's body weight) unless another one is given
    cal = cal_file or Calibration((0.0, 0.0, 0.0, 0.0), mass * 9.81, "given", (0.0, 0.0))
    ctrl, manifest = build_controller(dev, rate, regulator, tg_mode, mass, feedforward=True,
                                      calibration=cal, table=table, runtime=rt, prm=prm)
    ctrl.stance_envelope = stance_envelope
    manifest["device"] = {"kind": "mujoco", "model": dev.source, "seed": dev.seed,
                          "terrain": mj_cfg.terrain.kind,
                          "config": dev.cfg.model_dump(mode="json")}
    dev_w = inject_faults(dev, ctrl, inj, cal) if inj else dev
    extra: dict[str, Any] = {
        "body_mass_kg": round(mass, 3), "body_mass_source": "the MuJoCo model's",
        "tg_mode": tg_mode, "prosthetic_side": "right",
        "simulated_leg": "MuJoCo: myo-sim's myolegs_osl (the Open-Source Leg knee and ankle), "
                         "human side guided (kneectl.devices.osl_mujoco)",
        "regulator_text": DESCRIPTIONS[regulator] + f" at {rate:g} Hz" + (
            " + the TG moment as feed-forward" if ctrl.regulator.uses_feedforward else ""),
        "injections": [f"{i.kind}@{i.t_s:g}+{i.duration_s:g}:{i.channel}" for i in inj],
    }
    return RunPlan(ctrl, dev_w, manifest, extra, int(round(dur * rate)), rt.loop, None, mass,
                   0.0)
