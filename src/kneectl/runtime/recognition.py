"""The PRM over a whole recording, batch face: read, calibrate, recognize.

The composition every whole-recording user shares (``kneectl recognize``, ``kneectl
trajectory``, ``kneectl evaluate`` and the PRM evaluation): the recording read by
:func:`kneectl.sensing.sources.read_recording`, its sensors placed by the layout, calibrated
over the whole recording (:func:`kneectl.sensing.calibration.calibrate`) and recognized by
:func:`kneectl.recognition.prm.recognize_batch` (identical to the streaming face frame by
frame). numpy only; the outputs (tables, plots) are :mod:`kneectl.apps.recognize`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from kneectl.errors import CalibrationError, InputError
from kneectl.recognition.config import PRMConfig, load_prm_config
from kneectl.recognition.portion import AvailabilityReport
from kneectl.recognition.prm import BatchRecognition, recognize_batch
from kneectl.sensing.calibration import (
    Calibration,
    body_weight_calibration,
    calibrate,
    hold_implausible,
)
from kneectl.sensing.layouts import LocalizedPressures, SensorLayout, resolve_layout
from kneectl.sensing.recording import Recording
from kneectl.sensing.side import Side
from kneectl.sensing.sources import read_recording

__all__ = ["RecognitionRun", "layout_calibration", "run_recognition"]


def _check_saved(rec: Recording, lp: LocalizedPressures, saved: Calibration) -> None:
    """A saved zero value above nearly all of a sensor's samples in this recording (another
    device, other units, a different user's insole) would make its pressures negative for
    the whole recording: refused."""
    for j in range(4):
        if not lp.available[j]:
            continue
        x = lp.raw[:, j]
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        p99 = float(np.percentile(x, 99))
        if saved.zero[j] > p99:
            raise InputError(f"{rec.path}: the saved zero of fr{j + 1} ({saved.zero[j]:.6g}) "
                             f"is above 99 % of its samples (99th percentile {p99:.6g}): a "
                             "calibration of another sensor or in other units?")


@dataclass
class RecognitionRun:
    """Everything ``kneectl recognize`` computed for one recording."""

    recording: Recording
    layout_name: str
    pressures: LocalizedPressures
    calibration: Calibration
    config: PRMConfig
    result: BatchRecognition
    report: AvailabilityReport
    implausible_held: int = 0
    """Samples beyond :data:`~kneectl.sensing.calibration.SPIKE_FACTOR` x their channel's 99th
    percentile, held (:func:`~kneectl.sensing.calibration.hold_implausible`)."""
    implausible_first: str = ""

    @property
    def heel_strike_times(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.recording.t
        hs = self.result.heel_strike
        return t[hs[:, 0]], t[hs[:, 1]]

    @property
    def toe_off_times(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.recording.t
        to = self.result.toe_off
        return t[to[:, 0]], t[to[:, 1]]


def run_recognition(path: str | Path, fmt: str | None = None, layout: str | None = None,
                    config_path: str | Path | None = None,
                    nan_policy: Literal["error", "hold"] = "hold",
                    progress: Callable[[str], None] | None = None,
                    time_unit: str = "s",
                    saved: Calibration | None = None) -> RecognitionRun:
    """Read, calibrate and run the batch PRM over one recording (``time_unit``: of a frame
    table's ``t`` column, see :func:`kneectl.sensing.sources.read_recording`; ``saved``: a
    saved calibration, see :func:`layout_calibration`)."""
    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)

    config = load_prm_config(config_path)
    say("reading")
    rec = read_recording(path, fmt, nan_policy=nan_policy, time_unit=time_unit)
    name, lay = resolve_layout(rec, layout)
    lp = LocalizedPressures(rec, lay)
    side_thigh = f"{Side.parse(config.prosthetic_side).prefix}_thigh_angle"
    if "thigh_angle" not in lp.aux and side_thigh in rec.channels and "thigh_angle" in rec.meta:
        # a C3D trial's thigh angles per side (sensing.c3d, which notes them in the meta):
        # the prosthetic side's (another format's column of that name is not the PRM's)
        lp.aux["thigh_angle"] = rec.channels[side_thigh]
    lp.raw, held, first, chan = hold_implausible(lp.raw, lp.available)
    where = (f"fr{chan + 1} frame {first} (t = {rec.t[first]:.4f} s)" if held else "")
    say("calibrating")
    config, cal = layout_calibration(rec, lay, lp, config, saved)
    say("recognizing")
    res, rep = recognize_batch(config, cal, rec.sampling_rate_hz, lp.raw, lp.available, lp.aux)
    return RecognitionRun(rec, name, lp, cal, config, res, rep, held, where)


def layout_calibration(rec: Recording, lay: SensorLayout, lp: LocalizedPressures,
                       config: PRMConfig, saved: Calibration | None = None
                       ) -> tuple[PRMConfig, Calibration]:
    """The PRM configuration and calibration for a layout (``weight``, ``zero``,
    ``initial_range`` of layouts.toml: force plates are calibrated by the subject's body weight
    or read 0 N off contact, and their contact detector starts on a one-body-weight loading
    range).

    ``saved`` (``kneectl calibrate``'s file, for a user who is already standing and never
    unloads a foot in this recording): its zero values; the weight value from this
    recording's quiet stance when it has one (FIG. 17, method ``quiet_standing``), else the
    saved one (method ``saved``)."""
    if lay.initial_range is not None:
        ge = config.gait_events.model_copy(update={"initial_range": lay.initial_range})
        config = config.model_copy(update={"gait_events": ge})
    if saved is not None:
        _check_saved(rec, lp, saved)
        qcfg = config.calibration.model_copy(update={"method": "quiet_standing"})
        try:
            cal = calibrate(lp.raw, lp.available, rec.sampling_rate_hz, float(rec.t[0]), qcfg,
                            zero=saved.zero, source=str(rec.path))
        except CalibrationError:
            cal = Calibration(saved.zero, saved.weight, "saved",
                              (float(rec.t[0]), float(rec.t[-1])))
        return config, cal
    if lay.weight == "body_weight":
        if "body_weight_n" not in rec.meta:
            raise InputError(f"{rec.path}: no body weight for the plates' calibration (no "
                             "body mass in the file and no complete plate contact)")
        cal = body_weight_calibration(float(rec.meta["body_weight_n"]),
                                      (float(rec.t[0]), float(rec.t[-1])))
    else:
        cal = calibrate(lp.raw, lp.available, rec.sampling_rate_hz, float(rec.t[0]),
                        config.calibration,
                        zero=(0.0, 0.0, 0.0, 0.0) if lay.zero == "sensor" else None,
                        source=str(rec.path))
    return config, cal
