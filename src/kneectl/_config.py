"""Loading package data files (TOML/JSON) into validated pydantic models.

Configuration is data: thresholds, transition tables and filter parameters live in
``kneectl/data/*.toml``. :func:`load_model` validates a file against a pydantic model and turns
any problem into a one-line :class:`~kneectl.errors.ConfigError` naming the file and the field.
"""

from __future__ import annotations

import functools
import json
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from kneectl.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of every config model: frozen, unknown fields rejected, no NaN or infinite
    number (a threshold of inf or nan silently disables its rule)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


def package_data_path(name: str) -> Path:
    """Path of a file shipped in ``kneectl/data``."""
    return _package_data_path(name)


@functools.cache
def _package_data_path(name: str) -> Path:
    # importlib.resources costs ~20 us a call; the batch PRM asks for two files per recording
    return Path(str(resources.files("kneectl") / "data" / name))


def read_data_file(path: Path) -> dict[str, Any]:
    """Parse a TOML or JSON file into a dict; a one-line ConfigError on any failure."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(raw.decode("utf-8"))
        else:
            data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid {path.suffix.lstrip('.').upper()}: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a table/object")
    return data


def validate(model: type[M], data: dict[str, Any], source: str | Path) -> M:
    """Validate ``data`` against ``model``; errors name ``source`` and the first bad field."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "<root>"
        more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
        raise ConfigError(f"{source}: field '{field}': {err['msg']}{more}") from None


def load_model(model: type[M], path: str | Path) -> M:
    """Read and validate one config file."""
    p = Path(path)
    return validate(model, read_data_file(p), p)
