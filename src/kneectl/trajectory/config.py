"""The TG's run-time configuration (``kneectl/data/tg.toml``), validated on load."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from kneectl._config import StrictModel, load_model, package_data_path


class GateConfig(StrictModel):
    """The contact gate of the phase (see :mod:`kneectl.trajectory.generator`)."""

    terminal_stance_fraction: float = Field(default=0.45, gt=0, lt=1)
    stance_fraction: float = Field(default=0.6, gt=0, lt=1)
    landing_fraction: float = Field(default=0.9, gt=0, le=1)
    cadence_min_steps_per_min: float = Field(default=40.0, gt=0)
    cadence_max_steps_per_min: float = Field(default=180.0, gt=0)
    max_cadence_change_per_step: float = Field(default=0.15, gt=0)
    landing_load: float = Field(default=0.25, gt=0)
    toe_off_load: float = Field(default=0.2, gt=0)
    min_stance_s: float = Field(default=0.25, ge=0.0, le=1.0)
    landing_hold_s: float = Field(default=0.05, ge=0.0, le=0.5)
    toe_off_thigh_rate_rad_s: float = Field(default=0.3, ge=-10.0, le=5.0)
    toe_off_thigh_window_s: float = Field(default=0.1, ge=0.0, le=1.0)
    first_step_off_load: float = Field(default=0.05, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> GateConfig:
        if not self.terminal_stance_fraction < self.stance_fraction < self.landing_fraction:
            raise ValueError("need terminal_stance_fraction < stance_fraction < "
                             "landing_fraction")
        if not self.cadence_min_steps_per_min < self.cadence_max_steps_per_min:
            raise ValueError("need cadence_min_steps_per_min < cadence_max_steps_per_min")
        if not self.first_step_off_load <= self.toe_off_load:
            raise ValueError("need first_step_off_load <= toe_off_load")
        return self


class KneeZeroConfig(StrictModel):
    """The user's knee zero (see :mod:`kneectl.trajectory.knee_zero`)."""

    offset_deg: float = Field(default=0.0, ge=-30.0, le=30.0)
    """Added to the table's (floored) angle: the user's encoder reading minus the table's zero,
    from a standing calibration or the first strides; 0 = the table's own zero."""
    learn_strides: int = Field(default=0, ge=0)
    """Where the device has a knee encoder: learn the offset over this many first complete
    strides (0 = use ``offset_deg`` as it is)."""


class SpeedFitConfig(StrictModel):
    """How ``build_table`` regresses the table's speed dimension (see
    :func:`kneectl.trajectory.build.fit_speed_dimension` and docs/trajectory.md)."""

    slope_shrinkage: list[float] = Field(default=[0.25, 0.5, 0.75, 1.0], min_length=1)
    """The linear candidates' slope factors k (ridge shrinkage toward 0; 1 = the plain line),
    each in (0, 1]."""
    extrapolation_steps_per_min: float = Field(default=20.0, ge=0.0, le=60.0)
    """How far (steps/min) an extrapolated line is carried beyond the training cadences."""
    min_inner_folds: int = Field(default=3, ge=2)
    """Fewer inner folds than this: no choice is made, the per-bin fits stay."""
    min_subjects: int = Field(default=3, ge=2)
    """Inner folds leave out one subject when a portion has at least this many, else one
    speed bin."""
    points_per_phase: int = Field(default=10, ge=1)
    """Points per phase at which the inner-CV error compares the time equations."""

    @model_validator(mode="after")
    def _factors(self) -> SpeedFitConfig:
        if not all(0.0 < k <= 1.0 for k in self.slope_shrinkage):
            raise ValueError("slope_shrinkage: every factor must be in (0, 1]")
        if sorted(self.slope_shrinkage) != self.slope_shrinkage:
            raise ValueError("slope_shrinkage: factors must be increasing")
        return self


class TimingConfig(StrictModel):
    """Where the phase clock takes its stance/swing split from (see
    :mod:`kneectl.trajectory.generator`, "Timing from the user", and docs/trajectory.md)."""

    mode: Literal["table", "user_split"] = "table"
    """``table``: the cycle fraction is the time since the heel strike over the stride time at
    the cadence (the model's default: the patent's clock). ``user_split`` (the packaged
    ``tg.toml``'s choice since issue 24): the table's stance (up to the gate's
    ``stance_fraction``) is stretched over this user's measured stance and the table's swing
    over the time left of the stride after this step's measured toe-off (piecewise-linear
    landmark registration, Helwig et al. 2011)."""
    stance_share_min: float = Field(default=0.5, gt=0.0, lt=1.0)
    """Least stance share of the stride (stance s / stride s) believed of a measurement:
    level walking lies in 0.55-0.68 (Perry & Burnfield 2010); a shorter one is an event lost."""
    stance_share_max: float = Field(default=0.72, gt=0.0, lt=1.0)
    """Largest believed stance share; it also bounds how fast the swing may be played (the
    swing lasts at least 1 - this of the stride)."""
    max_stance_share_change_per_stride: float = Field(default=0.03, gt=0.0, le=0.2)
    """Largest change of the learned stance share per stride (the adaptation's rate bound):
    one odd step (a stumble, a turn) moves the next stance by at most this."""
    swing_peak_min_deg: float | None = Field(default=None, ge=30.0, le=80.0)
    """Level walking: the least swing peak (deg) the TG commands, for toe clearance (issue 24:
    55); the table's swing above its toe-off angle is scaled up to reach it. None: off."""
    swing_floor_min_cadence_steps_per_min: float = Field(default=90.0, gt=0.0)
    """Below this cadence the floor is off: slow walking's own swing peak is lower (the user's
    cadence says otherwise)."""
    max_swing_gain_change_per_stride: float = Field(default=0.05, gt=0.0, le=0.5)
    """Largest change per stride of the swing's scale factor (1 = the table's swing)."""

    @model_validator(mode="after")
    def _ordered(self) -> TimingConfig:
        if not self.stance_share_min < self.stance_share_max:
            raise ValueError("need stance_share_min < stance_share_max")
        return self


class TGConfig(StrictModel):
    gate: GateConfig = GateConfig()
    timing: TimingConfig = TimingConfig()
    knee: KneeZeroConfig = KneeZeroConfig()
    build: SpeedFitConfig = SpeedFitConfig()


def load_tg_config(path: str | Path | None = None) -> TGConfig:
    """The packaged ``tg.toml`` or another file of the same form."""
    return load_model(TGConfig, Path(path) if path is not None else package_data_path("tg.toml"))
