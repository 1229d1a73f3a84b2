"""The runtime's configuration (``data/runtime.toml``), validated on load."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from kneectl._config import StrictModel, load_model, package_data_path


class LoopConfig(StrictModel):
    rate_hz: float = Field(default=1000.0, gt=0)
    spin_s: float = Field(default=0.0003, ge=0)
    log_flush_s: float = Field(default=0.5, gt=0, le=1.0)
    log_batch_rows: int = Field(default=1000, ge=1)


class StartupConfig(StrictModel):
    calibration_s: float = Field(default=5.0, gt=0)
    hold_stiffness_nm_per_rad: float = Field(default=600.0, ge=0)
    hold_damping_nms_per_rad: float = Field(default=20.0, ge=0)
    handover_max_error_rad: float = Field(default=0.05, gt=0)


class ControlConfig(StrictModel):
    """How the controller spreads its work over the control periods (section ``[control]``).

    ``split_sample_work``: a new pressure sample's work is done in ``sample_slices`` slices,
    one per control period (a cyclic executive's minor frames), instead of all in the period
    it arrives. With 3 (the default): the supervisor's frame checks, the load cell and the
    PRM's first half (normalization, filters) in the period the sample arrives; the PRM's
    second half (state machines, gait events, portion) in the next; the TG and the set-point
    update in the one after - two control periods of added set-point latency (2 ms at 1 kHz
    against the 10 ms between 100 Hz samples). With 2: the PRM in the first, the TG and the
    set point in the second (one period). With 4: as 3, the TG and the set point in periods
    of their own; with 5: as 4, the PRM's first half in the period after the arrival's checks
    (``runtime.controller.SLICE_PLANS``; each slice more is one period more of set-point
    latency). The start-up catch-up then runs one slice
    per period too. At most as many slices as control periods per sample; none with fewer
    than two."""

    split_sample_work: bool = True
    sample_slices: int = Field(default=3, ge=2, le=5)


class SimSensorConfig(StrictModel):
    encoder_bits: int = Field(default=14, ge=0, le=32)  # 0: ideal (no quantization)
    velocity_noise_rad_s: float = Field(default=0.01, ge=0)
    moment_noise_nm: float = Field(default=0.2, ge=0)
    force_noise_n: float = Field(default=2.0, ge=0)
    gyro_noise_rad_s: float = Field(default=0.01, ge=0)
    seed: int = 0


class OSLConfig(StrictModel):
    port: str = "/dev/ttyACM0"
    gear_ratio: float = Field(default=41.5, gt=0)
    frequency_hz: int = Field(default=500, gt=0)
    flexion_sign: Literal[1, -1] = 1
    joint_encoder: bool = True


class LSLConfig(StrictModel):
    insole_stream: str = "kneectl-insoles"
    outlet_stream: str = "kneectl-state"
    resolve_timeout_s: float = Field(default=10.0, gt=0)
    # where the knee's readings come from (devices/lsl.py): the stream's channels 5-6 when it
    # has them, else a simulated knee ("auto"); "stream" refuses a stream without them;
    # "simulated" always drives the simulated knee
    knee: Literal["auto", "stream", "simulated"] = "auto"


class RuntimeConfig(StrictModel):
    loop: LoopConfig = LoopConfig()
    startup: StartupConfig = StartupConfig()
    control: ControlConfig = ControlConfig()
    sim: SimSensorConfig = SimSensorConfig()
    osl: OSLConfig = OSLConfig()
    lsl: LSLConfig = LSLConfig()


def load_runtime_config(path: str | Path | None = None) -> RuntimeConfig:
    """``kneectl/data/runtime.toml`` (or another file), validated."""
    p = Path(path) if path is not None else package_data_path("runtime.toml")
    return load_model(RuntimeConfig, p)
