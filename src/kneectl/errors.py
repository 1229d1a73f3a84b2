"""Errors shared by every layer.

Every error kneectl raises on bad input is a :class:`KneectlError` whose ``str`` is one line
naming the file (and frame or field) and what is wrong; the CLI prints it and exits non-zero.
"""

from __future__ import annotations


class KneectlError(Exception):
    """Base class of kneectl's user-facing errors (message is one line)."""


class InputError(KneectlError):
    """A recording cannot be read or is unusable (missing, truncated, NaN, too short...)."""


class ConfigError(KneectlError):
    """A configuration or table file is invalid; the message names the file and the field."""


class CalibrationError(KneectlError):
    """No calibration value can be obtained as the configuration demands."""


class PlantDivergedError(KneectlError):
    """A simulated plant's state became non-finite or absurd; the run stops."""


class Terminated(KeyboardInterrupt):
    """SIGTERM outside a run's control loop (which stops cleanly on it by itself): raised
    like Ctrl-C, so that a command stopped while it reads or prepares says so in one line
    and exits 143 instead of dying silently (``kneectl.cli._guard`` maps it)."""
