"""Property test (issue 9): arbitrary frames through the whole loop never escape the limits.

Hypothesis draws recordings of raw pressures with NaN, infinities, spikes, stuck channels and
wild values, a foot force, and injections of dropped frames and clock jumps; >= 10^5 frames in
all go through PRM -> TG -> REG -> supervisor -> walking leg. Whatever happens: nothing
raises, every torque is finite and within the motor limit, every set point is inside its clip
range, and under load the set point stays inside the stance envelope (never swing flexion).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kneectl.devices.sim import SimulatedLeg
from kneectl.plant.leg import WalkingLegSim
from kneectl.plant.thigh import load_thigh_template
from kneectl.recognition.config import load_prm_config
from kneectl.regulation.pid import load_regulator_config
from kneectl.resources import default_table_path
from kneectl.runtime.compose import build_controller, inject_faults
from kneectl.runtime.config import LoopConfig
from kneectl.runtime.faults import Injection
from kneectl.runtime.log import read_log
from kneectl.runtime.safety import load_safety_config, stance_envelope_rad
from kneectl.runtime.session import run_session
from kneectl.sensing.calibration import Calibration
from kneectl.trajectory.table import CompiledTable, load_table

N_FRAMES = 2000  # per example (20 s at 100 Hz)
EXAMPLES = 50    # 10^5 frames in all
FS = 100.0
MASS = 70.0
PRM = load_prm_config()
REG = load_regulator_config()
SAFETY = load_safety_config()
TABLE = CompiledTable(load_table(default_table_path()))
TEMPLATE = load_thigh_template()
CAL = Calibration((0.0, 0.0, 0.0, 0.0), 1000.0, "given", (0.0, 1.0))


@st.composite
def recordings(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, list[Injection]]:
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    t = np.arange(N_FRAMES) / FS
    cad = draw(st.floats(40.0, 160.0))
    phase = 2 * np.pi * t * cad / 120.0
    base = np.stack([np.maximum(0, np.sin(phase + s)) for s in (0.0, 0.8, np.pi, np.pi + 0.8)],
                    axis=1) * 500.0 * draw(st.floats(0.0, 3.0))
    raw = base + rng.normal(0.0, draw(st.floats(0.0, 100.0)), base.shape)
    for _ in range(draw(st.integers(0, 30))):  # corrupt samples
        k, j = int(rng.integers(N_FRAMES)), int(rng.integers(4))
        raw[k, j] = draw(st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e6, 0.0,
                                          5000.0]))
    for _ in range(draw(st.integers(0, 3))):  # stuck channels
        k, j = int(rng.integers(N_FRAMES - 10)), int(rng.integers(4))
        raw[k:k + int(rng.integers(10, 300)), j] = raw[k, j]
    force = np.clip(raw[:, 2] + raw[:, 3], 0.0, 5000.0)
    force = np.nan_to_num(force, nan=0.0, posinf=0.0) * draw(st.floats(0.0, 1.5))
    kinds = ["dropout", "time_back", "time_jump", "overrun", "encoder_jump", "motor_weak"]
    inj = [Injection(draw(st.sampled_from(kinds)), float(rng.uniform(0, t[-1])),
                     float(rng.uniform(0.01, 1.0)), "")
           for _ in range(draw(st.integers(0, 4)))]
    inj = [Injection(i.kind, i.t_s, i.duration_s, "knee_angle" if i.kind == "encoder_jump" else
                     "motor" if i.kind == "motor_weak" else "") for i in inj]
    return raw, force, inj


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(recordings())
def test_arbitrary_frames_never_escape_the_limits(
        case: tuple[np.ndarray, np.ndarray, list[Injection]]) -> None:
    raw, force, inj = case
    leg = WalkingLegSim(TEMPLATE)
    leg.actuator.motor_limit_nm = REG.output_limit_nm
    dev = SimulatedLeg(raw, (True, True, True, True), FS, 1000.0, leg, force,
                       encoder_bits=0, velocity_noise_rad_s=0.0, moment_noise_nm=0.0,
                       force_noise_n=0.0)
    ctrl, manifest = build_controller(dev, 1000.0, mass_kg=MASS, calibration=CAL, prm=PRM,
                                      reg=REG, safety=SAFETY)
    dev_w = inject_faults(dev, ctrl, inj, CAL)
    with tempfile.TemporaryDirectory() as d:
        s = run_session(ctrl, dev_w, Path(d), manifest, None, False, LoopConfig())
        tab = read_log(Path(d))
    lim = REG.output_limit_nm
    tq = tab.column("torque_nm").to_numpy()
    assert np.isfinite(tq).all() and np.abs(tq).max() <= lim
    sp = tab.column("setpoint_rad").to_numpy()
    assert np.isfinite(sp).all()
    assert sp.min() >= -1e-12 and sp.max() <= SAFETY.limits.max_angle_rad - 0.1 + 1e-12
    # under load (the load cell's share of the body weight, as the controller read it when
    # the sample arrived) the sample's set point stays inside the stance envelope: a loaded
    # knee is never commanded into swing flexion
    seq = tab.column("pressure_seq").to_numpy()
    grf = tab.column("grf_vertical_n").to_numpy()
    first = np.flatnonzero(np.diff(seq, prepend=-2) != 0)
    # the period whose set point is the sample's target: the sample's last one, or with the
    # sample's work split over k periods ([control] split_sample_work, sample_slices) the
    # ramp ends k - 1 periods later, in the next sample's k-th period
    if ctrl._split:
        last, first = first[1:] + ctrl._slices - 2, first[:-1]
        keep = last < seq.size
        last, first = last[keep], first[keep]
    else:
        last = np.append(first[1:] - 1, seq.size - 1)
    engaged = tab.column("engaged").to_numpy()[last]
    load = grf[first] / (MASS * 9.81)
    cap = np.array([stance_envelope_rad(x, SAFETY.limits, SAFETY.limits.max_angle_rad)
                    for x in load])
    assert (sp[last][engaged] <= cap[engaged] + 1e-9).all()
    if s["stop_reason"] == "end_of_input":
        assert s["frames"] == raw.shape[0] * 10
