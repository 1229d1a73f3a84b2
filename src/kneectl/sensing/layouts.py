"""Sensor layouts as data: raw channels -> the four localized pressures f_r1..f_r4.

f_r1 = left heel (calcaneus), f_r2 = left metatarsophalangeal (MP) region, f_r3 = right heel,
f_r4 = right MP, as in the patent (FIG. 8a-8d). Layouts ship in ``kneectl/data/layouts.toml``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.errors import ConfigError, InputError
from kneectl.sensing.recording import AUX_CHANNELS, FloatArray, Recording

SENSOR_NAMES = ("left_heel", "left_mp", "right_heel", "right_mp")


class SensorLayout(StrictModel):
    """Which raw channels are summed into each localized pressure."""

    description: str
    kind: Literal["insole", "footswitch"]
    units: str
    fr1: list[str]
    fr2: list[str]
    fr3: list[str]
    fr4: list[str]
    weight: Literal["calibration", "body_weight"] = "calibration"
    """Where the weight value (the standing total) comes from: the calibration of the
    recording (patent FIG. 17, :func:`~kneectl.sensing.calibration.calibrate`) or the
    subject's body weight in N that the reader found (``meta["body_weight_n"]``; force plates,
    which see one foot at a time and nothing between plates)."""
    zero: Literal["recording", "sensor"] = "recording"
    """Where the zero values (each sensor unloaded, FIG. 16) come from: estimated from the
    recording (each foot's swing), or 0 in the sensor's units (force plates, zeroed before a
    trial; a standing person never unloads a foot, so the recording cannot give them)."""
    initial_range: float | None = Field(default=None, gt=0)
    """The contact detector's loading range of one foot before it has seen a stride
    (normalized units; None: prm.toml's ``gait_events.initial_range``). A plate measures a
    foot's whole load, about one body weight; a trial holds one contact per foot, so the
    detector must start on that scale."""

    def sensor_channels(self) -> tuple[list[str], list[str], list[str], list[str]]:
        return (self.fr1, self.fr2, self.fr3, self.fr4)


class LayoutFile(StrictModel):
    layouts: dict[str, SensorLayout] = Field(min_length=1)
    defaults: dict[str, str]


def load_layouts(path: str | Path | None = None) -> LayoutFile:
    p = Path(path) if path is not None else package_data_path("layouts.toml")
    lf = load_model(LayoutFile, p)
    for fmt, name in lf.defaults.items():
        if name not in lf.layouts:
            raise ConfigError(f"{p}: field 'defaults.{fmt}': unknown layout '{name}'")
    return lf


def resolve_layout(recording: Recording, name: str | None = None,
                   layouts: LayoutFile | None = None) -> tuple[str, SensorLayout]:
    lf = layouts or load_layouts()
    if name is None:
        # a reader may know the best layout of a file (a C3D's footswitches, events or plates)
        name = recording.meta.get("default_layout") or lf.defaults.get(recording.source_format)
        if name is None:
            raise InputError(f"{recording.path}: no default layout for format "
                             f"'{recording.source_format}'; pass --layout")
    if name not in lf.layouts:
        raise InputError(f"{recording.path}: unknown layout '{name}' "
                         f"(known: {', '.join(sorted(lf.layouts))})")
    return name, lf.layouts[name]


class LocalizedPressures:
    """The four raw localized pressures of a recording (sensor units) and its aux channels.

    Attributes
    ----------
    raw : ndarray, shape (n, 4)
        f_r1..f_r4 in the layout's units; a column of a missing sensor is all NaN.
    available : tuple[bool, bool, bool, bool]
        Which of the four sensors the layout has.
    aux : dict[str, ndarray]
        Auxiliary channels present in the recording (gyros in rad/s, knee angle in rad).
    """

    def __init__(self, recording: Recording, layout: SensorLayout) -> None:
        n = recording.n_frames
        raw = np.full((n, 4), np.nan)
        avail = []
        for j, chans in enumerate(layout.sensor_channels()):
            if chans:
                acc = np.zeros(n)
                for c in chans:
                    acc = acc + recording.channel(c)
                raw[:, j] = acc
            avail.append(bool(chans))
        if not (avail[0] or avail[2]):
            raise InputError(f"{recording.path}: layout has no heel sensor on either foot")
        self.raw: FloatArray = raw
        self.available: tuple[bool, bool, bool, bool] = (avail[0], avail[1], avail[2], avail[3])
        self.aux: dict[str, FloatArray] = {
            k: recording.channels[k] for k in AUX_CHANNELS if k in recording.channels
        }
        self.t: FloatArray = recording.t
        self.sampling_rate_hz = recording.sampling_rate_hz
