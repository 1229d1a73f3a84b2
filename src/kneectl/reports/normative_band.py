"""The normative band of the gait-cycle figure: knee flexion (deg) mean ± SD per % gait cycle.

The packaged band (``kneectl/data/normative_knee_band.json``) is built from data kneectl may
ship, never from Bovi 2011 or Schwartz 2008 (no licence):

* BMClab (CC BY 4.0, Marcos Duarte / BMClab): the cycles of the default TG table
  (:func:`kneectl.datasets.tg_cycles.bmclab_cycles`: walk1/walk2 both legs, one pilot adult;
  the class trial BiomecII2018_gait_n, one more adult), knee flexion from the markers;
* biomechZoo (MIT, McGill MOTION Lab): every complete cycle of the four Straight trials
  (:func:`kneectl.datasets.tg_cycles.biomechzoo_cycles`: children or adolescents, both sides),
  Plug-in-Gait knee flexion.

Each cycle (its fraction 0..1 of the stride, from heel strike to the next of the same foot) is
put on 0, 1, ... 100 % by linear interpolation (``numpy.interp``; the C3D cycles end one sample,
about 1 %, before their next strike: that point holds the last sample's value), and the band is
the mean ± SD (ddof = 1) over all the cycles pooled, every cycle weighing the same.
Rebuild with ``make normative-band`` (``python -m kneectl.reports.normative_band --data
../shared/data``).

A user's band (``--normative FILE``): CSV with the columns ``percent, mean, sd`` (deg), or JSON
with the lists ``percent``, ``mean``, ``sd`` (and optionally ``label``, ``units``), percent
increasing from 0 to 100; validated on load (:func:`load_band`), errors name the file and field.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import stat
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from kneectl._config import StrictModel, package_data_path, read_data_file, validate
from kneectl.errors import ConfigError

NORMATIVE_BAND = "normative_knee_band.json"
FORMAT = "kneectl-normative-band"

__all__ = ["NORMATIVE_BAND", "BandSource", "NormativeBand", "band_on_percent", "build_band",
           "load_band", "main"]


class BandSource(StrictModel):
    """One data set of the band: what it is, its licence and credit, what it contributed."""

    name: str
    files: list[str]
    licence: str
    credit: str
    population: str
    n_strides: int = Field(ge=1)
    n_subjects: int = Field(ge=1)


KNEE_RANGE_DEG = (-30.0, 180.0)
"""The knee flexion a band's mean may take (deg)."""
MAX_SD_DEG = 90.0
MAX_POINTS = 10001
MAX_FILE_BYTES = 10_000_000
"""A band file larger than this is refused before it is read (a figure needs ~101 points)."""


class NormativeBand(StrictModel):
    """Mean ± SD of a curve per % gait cycle (0 = heel strike; 100 = the same foot's next)."""

    format: Literal["kneectl-normative-band"] = "kneectl-normative-band"
    version: Literal[1] = 1
    label: str = "normative band"
    variable: str = "knee flexion"
    units: str = "deg"
    percent: list[float] = Field(min_length=2)
    mean: list[float] = Field(min_length=2)
    sd: list[float] = Field(min_length=2)
    n_strides: int | None = Field(default=None, ge=1)
    n_subjects: int | None = Field(default=None, ge=1)
    sources: list[BandSource] = Field(default_factory=list)
    method: str = ""
    created_by: str = ""

    @model_validator(mode="after")
    def _consistent(self) -> NormativeBand:
        n = len(self.percent)
        if len(self.mean) != n:
            raise ValueError(f"mean has {len(self.mean)} values, percent {n}")
        if len(self.sd) != n:
            raise ValueError(f"sd has {len(self.sd)} values, percent {n}")
        p = np.asarray(self.percent)
        if not (np.all(np.diff(p) > 0) and p[0] == 0.0 and p[-1] == 100.0):
            raise ValueError("percent must increase from 0 to 100")
        if min(self.sd) < 0:
            raise ValueError("sd must be >= 0")
        # a knee-flexion band in deg: a band outside these is in other units or not a band
        # (an SD of 1e6 deg had drawn an empty figure without a word)
        lo, hi = KNEE_RANGE_DEG
        if min(self.mean) < lo or max(self.mean) > hi:
            raise ValueError(f"mean must be within {lo:g} to {hi:g} deg (knee flexion), got "
                             f"{min(self.mean):g}-{max(self.mean):g}")
        if max(self.sd) > MAX_SD_DEG:
            raise ValueError(f"sd must be at most {MAX_SD_DEG:g} deg, got {max(self.sd):g}")
        if n > MAX_POINTS:
            raise ValueError(f"at most {MAX_POINTS} points, got {n}")
        return self


def band_on_percent(band: NormativeBand, percent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The band's mean and SD on ``percent`` (linear interpolation)."""
    p = np.asarray(band.percent, dtype=np.float64)
    return (np.interp(percent, p, np.asarray(band.mean, dtype=np.float64)),
            np.interp(percent, p, np.asarray(band.sd, dtype=np.float64)))


def _read_csv(path: Path) -> dict[str, object]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not UTF-8 text") from None
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise ConfigError(f"{path}: empty (need the columns percent, mean, sd)")
    head = [c.strip().lower() for c in rows[0]]
    cols: dict[str, list[float]] = {}
    for name in ("percent", "mean", "sd"):
        if name not in head:
            raise ConfigError(f"{path}: field '{name}': no such column (need percent, mean, "
                              f"sd; got {', '.join(head) or 'none'})")
        j = head.index(name)
        vals = []
        for i, r in enumerate(rows[1:], start=2):
            try:
                vals.append(float(r[j]))
            except (IndexError, ValueError):
                got = r[j] if j < len(r) else ""
                raise ConfigError(f"{path}: field '{name}': line {i}: not a number: "
                                  f"'{got}'") from None
        cols[name] = vals
    return {"label": f"{path.name}", **cols}


def load_band(path: str | Path | None = None) -> NormativeBand:
    """The packaged band (``path`` None) or a user's CSV/JSON (see the module docstring)."""
    p = Path(path) if path is not None else package_data_path(NORMATIVE_BAND)
    try:
        st = p.stat()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        # a device or a pipe has no size to check and may never end (/dev/zero, a FIFO)
        raise ConfigError(f"{p}: not a regular file (a normative band is a .csv or .json file)")
    size = st.st_size
    if size > MAX_FILE_BYTES:
        raise ConfigError(f"{p}: {size} bytes; a normative band file is at most "
                          f"{MAX_FILE_BYTES} bytes (about 101 rows of percent, mean, sd)")
    if p.suffix.lower() == ".csv":
        data = _read_csv(p)
    elif p.suffix.lower() == ".json":
        data = read_data_file(p)
        data.setdefault("label", p.name)
    else:
        raise ConfigError(f"{p}: a normative band is a .csv (percent, mean, sd) or a .json")
    band = validate(NormativeBand, data, p)
    if not all(np.isfinite(band.mean)):  # pydantic's allow_inf_nan=False covers it; be sure
        raise ConfigError(f"{p}: field 'mean': not finite")
    return band


# building the packaged band ------------------------------------------------------------------
def _on_grid(cycle: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.asarray(np.interp(np.linspace(0.0, 1.0, 101), cycle, y), dtype=np.float64)


def build_band(data_dir: Path, created_by: str = "kneectl") -> NormativeBand:
    """The packaged band from the BMClab and biomechZoo trials in ``data_dir`` (module
    docstring)."""
    from kneectl.datasets.tg_cycles import (
        BIOMECHZOO_CITATION,
        BIOMECHZOO_DIR,
        BMCLAB_SOURCE,
        biomechzoo_cycles,
        bmclab_cycles,
        subject_of,
    )

    groups = [
        ("BMClab BMC repository: walk1/walk2 (both legs) and BiomecII2018_gait_n, knee flexion "
         "from the markers (the cycles of kneectl's default TG table)",
         BMCLAB_SOURCE.files, BMCLAB_SOURCE.licence,
         f"{BMCLAB_SOURCE.citation}; Marcos Duarte / BMClab, https://github.com/BMClab/BMC",
         "adults (one pilot subject's two trials; one class subject)", bmclab_cycles(data_dir)),
        ("biomechZoo sample study, the four Straight (level walking) trials, Plug-in-Gait knee "
         "flexion, both sides",
         [f"{BIOMECHZOO_DIR}/{f.name}"
          for f in sorted((data_dir / BIOMECHZOO_DIR).glob("Straight_*.c3d"))],
         "MIT (Copyright (c) 2025 McGill MOTION Lab; biomechZoo, "
         "https://github.com/mcgillmotionlab/biomechzoo)", BIOMECHZOO_CITATION,
         "children or adolescents (27.7-60.3 kg, 1.33-1.74 m)", biomechzoo_cycles(data_dir)),
    ]
    rows: list[np.ndarray] = []
    sources = []
    subjects: set[str] = set()
    for name, files, licence, credit, population, cycles in groups:
        if not cycles:
            raise ConfigError(f"{data_dir}: no gait cycle of '{name}'")
        subj = {subject_of(c.label) for c in cycles}
        subjects |= subj
        rows += [_on_grid(np.asarray(c.cycle), np.asarray(c.knee_angle_deg)) for c in cycles]
        sources.append(BandSource(name=name, files=list(files), licence=licence, credit=credit,
                                  population=population, n_strides=len(cycles),
                                  n_subjects=len(subj)))
    m = np.vstack(rows)
    return NormativeBand(
        label="BMClab (CC BY 4.0) + biomechZoo (MIT)", variable="knee flexion", units="deg",
        percent=[float(p) for p in range(101)],
        mean=[round(float(v), 3) for v in m.mean(axis=0)],
        sd=[round(float(v), 3) for v in m.std(axis=0, ddof=1)],
        n_strides=int(m.shape[0]), n_subjects=len(subjects), sources=sources,
        method="each cycle (heel strike to the next of the same foot) on 0..100 % by linear "
               "interpolation; mean and SD (ddof 1) over all cycles pooled, each weighing the "
               "same (kneectl.reports.normative_band)",
        created_by=created_by)


def main(argv: list[str] | None = None) -> None:
    """``python -m kneectl.reports.normative_band --data DIR [--out FILE]``."""
    ap = argparse.ArgumentParser(prog="python -m kneectl.reports.normative_band",
                                 description="Build the packaged normative knee-flexion band.")
    ap.add_argument("--data", type=Path, default=Path("../shared/data"),
                    help="folder holding bmclab-bmc-gait/ and biomechzoo-turning-gait/")
    ap.add_argument("--out", type=Path, default=package_data_path(NORMATIVE_BAND))
    a = ap.parse_args(argv)
    band = build_band(a.data, created_by="python -m kneectl.reports.normative_band")
    a.out.write_text(json.dumps(band.model_dump(), indent=1) + "\n")
    print(f"wrote {a.out}: {band.n_strides} strides of {band.n_subjects} subjects")


if __name__ == "__main__":
    main()
