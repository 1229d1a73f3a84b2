"""The residual limb's motion for the walking-leg simulation: a thigh-angle template over the gait
cycle, as a Fourier series (smooth angle, velocity and acceleration at any cycle fraction).

The template is data (``kneectl/data/thigh_template.json``), built by ``kneectl table thigh``
from the same CC BY 4.0 BMClab cycles as the default TG table (``make table``) and validated on
load. Angle convention as :mod:`kneectl.plant.model`: phi_T from the downward vertical, distal
end (knee) forward positive, rad.

.. math::

    \\varphi_T(c) = a_0 + \\sum_{h=1}^{H} a_h \\cos(2\\pi h c) + b_h \\sin(2\\pi h c),
    \\qquad c = t / T \\in [0, 1)

so that with the stride period T (s), d(phi_T)/dt = phi_T'(c) / T and d2(phi_T)/dt2 =
phi_T''(c) / T^2.
"""

from __future__ import annotations

import math
from pathlib import Path

from pydantic import Field, model_validator

from kneectl._config import StrictModel, load_model, package_data_path

THIGH_TEMPLATE = "thigh_template.json"


class ThighTemplate(StrictModel):
    """Fourier coefficients (rad) of the thigh angle over one gait cycle (heel strike to heel
    strike of the same leg)."""

    format: str = Field(pattern="^kneectl-thigh-template$")
    version: int = Field(ge=1, le=1)
    created_by: str
    source: str
    licence: str
    cycles: list[str] = Field(min_length=1)
    a0_rad: float
    cos_rad: list[float] = Field(min_length=1, max_length=20)
    sin_rad: list[float] = Field(min_length=1, max_length=20)
    fit_rmse_rad: float = Field(ge=0)

    @model_validator(mode="after")
    def _same_length(self) -> ThighTemplate:
        if len(self.cos_rad) != len(self.sin_rad):
            raise ValueError("cos_rad and sin_rad must have one coefficient per harmonic")
        return self

    def evaluate(self, cycle_fraction: float, period_s: float) -> tuple[float, float, float]:
        """(phi_T rad, d/dt rad/s, d2/dt2 rad/s^2) at a cycle fraction for a stride period."""
        w = 2.0 * math.pi
        phi = self.a0_rad
        d1 = 0.0
        d2 = 0.0
        for h, (a, b) in enumerate(zip(self.cos_rad, self.sin_rad, strict=True), start=1):
            x = w * h * cycle_fraction
            c, s = math.cos(x), math.sin(x)
            phi += a * c + b * s
            k = w * h
            d1 += k * (b * c - a * s)
            d2 -= k * k * (a * c + b * s)
        return phi, d1 / period_s, d2 / (period_s * period_s)


def load_thigh_template(path: str | Path | None = None) -> ThighTemplate:
    """The packaged thigh template, or another file of the same format."""
    return load_model(ThighTemplate,
                      Path(path) if path is not None else package_data_path(THIGH_TEMPLATE))
