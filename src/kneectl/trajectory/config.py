"""The TG's run-time configuration (``kneectl/data/tg.toml``), validated on load."""

from __future__ import annotations

from pathlib import Path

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

    @model_validator(mode="after")
    def _ordered(self) -> GateConfig:
        if not self.terminal_stance_fraction < self.stance_fraction < self.landing_fraction:
            raise ValueError("need terminal_stance_fraction < stance_fraction < "
                             "landing_fraction")
        if not self.cadence_min_steps_per_min < self.cadence_max_steps_per_min:
            raise ValueError("need cadence_min_steps_per_min < cadence_max_steps_per_min")
        return self


class KneeZeroConfig(StrictModel):
    """The user's knee zero (see :mod:`kneectl.trajectory.knee_zero`)."""

    offset_deg: float = Field(default=0.0, ge=-30.0, le=30.0)
    """Added to the table's (floored) angle: the user's encoder reading minus the table's zero,
    from a standing calibration or the first strides; 0 = the table's own zero."""
    learn_strides: int = Field(default=0, ge=0)
    """Where the device has a knee encoder: learn the offset over this many first complete
    strides (0 = use ``offset_deg`` as it is)."""


class TGConfig(StrictModel):
    gate: GateConfig = GateConfig()
    knee: KneeZeroConfig = KneeZeroConfig()


def load_tg_config(path: str | Path | None = None) -> TGConfig:
    """The packaged ``tg.toml`` or another file of the same form."""
    return load_model(TGConfig, Path(path) if path is not None else package_data_path("tg.toml"))
