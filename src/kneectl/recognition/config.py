"""The PRM's configuration (``kneectl/data/prm.toml``), validated on load."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.recognition.gait_events import ContactParams
from kneectl.sensing.calibration import CalibrationConfig
from kneectl.sensing.preprocess import PreprocessConfig


class PortionParams(StrictModel):
    """Envelopes of Table 16 and the surrogates' parameters (rad, rad/s, s, normalized)."""

    sta_envelope_heel: float
    sta_envelope_mp: float
    zero_speed_rad_s: float
    zero_accel_rad_s2: float
    btw_swing_speed_rad_s: float
    btw_swing_window_s: float = 0.6
    strike_window_s: float = 0.2
    sta_knee_rad: float
    sit_knee_rad: float
    sup_ramp_rad_s: float
    still_contact_s: float
    typical_swing_min_s: float
    typical_swing_max_s: float
    stair_knee_rad: float
    stair_thigh_rad: float = Field(default=0.70, gt=0.0, lt=1.6)
    stair_thigh_window_s: float = Field(default=0.25, ge=0.0, le=1.0)
    ramp_knee_rad: float
    extended_knee_rad: float
    fast_heel_loading_per_s: float
    turn_rate_rad_s: float


class PRMConfig(StrictModel):
    prosthetic_side: Literal["left", "right"] = "right"
    enable_experimental: bool = False
    enable_curve: bool = False
    """The curve-walking rules (``curve = true`` in portions.toml: CTW <-> ECW on the pelvis's
    turning rate). Off unless the TOML says so; the packaged prm.toml turns them on (validated on
    the biomechZoo turning trials, docs/turns.md)."""
    knee_angle_input: bool = False
    """The runtime feeds the prosthetic knee's encoder angle (rad, flexion +) to the PRM as its
    ``knee_angle`` channel: the sit/stand rules' PKA_* events and the stairs/ramps'
    strike-angle events then have their input (without it they are disabled). Off until those
    rules are validated (issue 20; docs/prm.md lists them)."""
    calibration: CalibrationConfig
    preprocess: PreprocessConfig
    gait_events: ContactParams
    portion: PortionParams


def load_prm_config(path: str | Path | None = None) -> PRMConfig:
    """Load and validate ``prm.toml`` (the packaged default when ``path`` is None)."""
    p = Path(path) if path is not None else package_data_path("prm.toml")
    return load_model(PRMConfig, p)
