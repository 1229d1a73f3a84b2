"""Readers for recordings: PhysioNet gaitpdb text, PhysioNet WFDB records (gaitndd), and CSV /
Parquet in kneectl's frame schema (see :mod:`kneectl.sensing.recording`), C3D trials of any
vendor (:mod:`kneectl.sensing.c3d`, ezc3d), and BMClab PDS force-plate standing trials
(:func:`read_pds`).

Every reader returns a validated :class:`~kneectl.sensing.recording.Recording` or raises a
one-line :class:`~kneectl.errors.InputError` naming the file and the problem. WFDB decoding uses
the ``wfdb`` package (extra ``kneectl[io]``) and Parquet ``pyarrow`` (a core dependency), both
imported lazily.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np

from kneectl.errors import InputError
from kneectl.sensing.recording import SLOWEST_RATE_HZ, TIME_UNITS, FloatArray, Recording

FORMATS = ("gaitpdb", "wfdb", "csv", "parquet", "c3d", "pds")

GAITPDB_COLUMNS = (
    ["t"] + [f"L{i}" for i in range(1, 9)] + [f"R{i}" for i in range(1, 9)] + ["L_total", "R_total"]
)


def _check_exists(path: Path) -> None:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a recording file")


def detect_format(path: Path) -> str:
    """Guess the format from the suffix (and, for ``.txt``, the first line)."""
    suffix = path.suffix.lower()
    if suffix == ".hea":
        return "wfdb"
    if suffix in (".parquet", ".pq"):
        return "parquet"
    if suffix == ".csv":
        return "csv"
    if suffix == ".c3d":
        return "c3d"
    if suffix in (".txt", ".tsv", ""):
        with path.open("rb") as fh:
            first = fh.readline().decode("utf-8", "replace").split()
        if set(first) >= PDS_COLUMNS:
            return "pds"
        if len(first) == len(GAITPDB_COLUMNS):
            try:
                [float(v) for v in first]
                return "gaitpdb"
            except ValueError:
                pass
    raise InputError(
        f"{path}: unknown format (suffix '{path.suffix}'); use --format one of {', '.join(FORMATS)}"
    )


def _uniform_rate(path: Path, t: FloatArray) -> float:
    if t.shape[0] < 2:
        raise InputError(f"{path}: recording too short ({t.shape[0]} frames)")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise InputError(f"{path}: time column does not increase")
    return round(1.0 / dt, 6)


def read_gaitpdb(path: Path, nan_policy: str = "error") -> Recording:
    """PhysioNet gaitpdb: 19 tab-separated columns at 100 Hz (t, L1..L8, R1..R8, totals; N)."""
    _check_exists(path)
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise InputError(f"{path}: file is empty")
    ncol = len(GAITPDB_COLUMNS)
    rows = []
    for i, ln in enumerate(lines):
        parts = ln.split()
        if len(parts) != ncol:
            where = "last line (truncated file?)" if i == len(lines) - 1 else f"line {i + 1}"
            raise InputError(f"{path}: {where} has {len(parts)} columns, expected {ncol}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise InputError(f"{path}: line {i + 1} has a non-numeric value") from None
    data = np.asarray(rows, dtype=np.float64)
    t = data[:, 0].copy()
    # gaitpdb's first column is time in seconds (0.01 s steps at 100 Hz); one in ms would
    # otherwise read as a 0.1 Hz recording and be blamed on the filters' cut-offs
    check_time_unit(path, t, "time (column 1)",
                    "gaitpdb gives it in seconds (0.01 s steps at 100 Hz): divide it by 1000 "
                    "if it is in milliseconds")
    channels = {name: data[:, j].copy() for j, name in enumerate(GAITPDB_COLUMNS) if j > 0}
    rec = Recording(path, t, _uniform_rate(path, t), channels, "gaitpdb",
                    {"record": path.stem, "units": "N"})
    return rec.validate(nan_policy=nan_policy)


def read_wfdb(path: Path, nan_policy: str = "error") -> Recording:
    """A WFDB record given by its ``.hea`` header (e.g. gaitndd raw footswitch signals)."""
    _check_exists(path)
    try:
        import wfdb
    except ImportError:  # pragma: no cover - depends on installed extras
        raise InputError(f"{path}: reading WFDB needs the 'wfdb' package "
                         "(pip install 'kneectl[io]')") from None
    _check_wfdb_header(path)
    record_name = str(path.with_suffix(""))
    try:
        rec = wfdb.rdrecord(record_name)
    except FileNotFoundError as exc:
        raise InputError(f"{path}: missing signal file ({Path(str(exc.filename)).name})") from None
    except Exception as exc:  # wfdb raises many types for corrupt or truncated files
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: cannot decode WFDB record ({msg})") from None
    if rec.p_signal is None or rec.sig_len == 0:
        raise InputError(f"{path}: WFDB record has no samples")
    fs = float(rec.fs)
    sig = np.asarray(rec.p_signal, dtype=np.float64)
    n = sig.shape[0]
    t = np.arange(n, dtype=np.float64) / fs
    channels = {str(name): sig[:, j].copy() for j, name in enumerate(rec.sig_name)}
    meta = {"record": str(rec.record_name), "units": ",".join(str(u) for u in rec.units)}
    out = Recording(path, t, fs, channels, "wfdb", meta)
    return out.validate(nan_policy=nan_policy)


# bytes per sample of the WFDB storage formats (the signal files' sizes checked against them)
_WFDB_SAMPLE_BYTES = {8: 1.0, 16: 2.0, 24: 3.0, 32: 4.0, 61: 2.0, 80: 1.0, 160: 2.0,
                      212: 1.5, 310: 4.0 / 3.0, 311: 4.0 / 3.0}


def _check_wfdb_header(path: Path) -> None:
    """One-line errors for an empty or malformed WFDB header and for a signal file shorter than
    the header says (the wfdb package's own messages for these are a list index or a numpy
    broadcast)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the header ({exc.strerror or exc})") from None
    lines = [ln.split() for ln in text.splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{path}: the WFDB header is empty")
    head = lines[0]
    try:
        n_sig = int(head[1].split("/")[0]) if len(head) > 1 else -1
    except ValueError:
        n_sig = -1
    if n_sig < 0:
        raise InputError(f"{path}: the WFDB header's record line '{' '.join(head)}' needs a "
                         "record name and a signal count")
    if len(lines) - 1 < n_sig:
        raise InputError(f"{path}: the WFDB header declares {n_sig} signals but describes "
                         f"{len(lines) - 1}")
    try:
        n_samples = int(head[3]) if len(head) > 3 else 0
    except ValueError:
        n_samples = 0
    if n_samples <= 0:
        return  # the length is not declared: the wfdb package reads what there is
    need: dict[str, float] = {}
    offset: dict[str, int] = {}
    for sig in lines[1:1 + n_sig]:
        if len(sig) < 2:
            raise InputError(f"{path}: the WFDB header's signal line '{' '.join(sig)}' needs a "
                             "file name and a format")
        m = re.match(r"(\d+)(?:x(\d+))?(?::\d+)?(?:\+(\d+))?$", sig[1])
        if m is None or int(m.group(1)) not in _WFDB_SAMPLE_BYTES:
            return  # a format not checked here: left to the wfdb package
        spf = int(m.group(2) or 1)
        need[sig[0]] = need.get(sig[0], 0.0) + _WFDB_SAMPLE_BYTES[int(m.group(1))] * spf
        offset[sig[0]] = int(m.group(3) or 0)
    for name, per_sample in need.items():
        f = path.parent / name
        if not f.is_file():
            continue  # reported by the reader as a missing signal file
        want = offset[name] + int(math.floor(per_sample * n_samples))
        have = f.stat().st_size
        if have < want:
            raise InputError(f"{path}: signal file {name} has {have} bytes, the header's "
                             f"{n_samples} samples need {want} (truncated?)")


def check_time_unit(path: Path, t: FloatArray, column: str = "t",
                    remedy: str | None = None) -> None:
    """Refuse a time column that is not in seconds (see :mod:`kneectl.sensing.recording`);
    ``remedy``: what the message tells the user to do (default: the frame table's options)."""
    d = np.diff(t)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return
    dt = float(np.median(d))
    if not dt >= 1.0 / SLOWEST_RATE_HZ:
        return
    if remedy is not None:
        raise InputError(f"{path}: column '{column}' steps by {dt:g} per frame, which is not "
                         f"seconds; {remedy}")
    integral = bool(np.all(np.isfinite(t)) and np.all(t == np.round(t)))
    if integral and dt == 1.0:
        what = ("sample numbers (0, 1, 2, ...), or milliseconds at 1000 Hz; give t in "
                "seconds (t = sample / rate) or pass --time-unit ms")
    else:
        what = (f"milliseconds (a {1000.0 / dt:g} Hz recording); pass --time-unit ms or give t "
                "in seconds")
    raise InputError(f"{path}: column '{column}' steps by {dt:g} per frame, which looks like "
                     f"{what}")


def _from_columns(path: Path, names: list[str], cols: list[FloatArray], fmt: str,
                  nan_policy: str, time_unit: str = "s") -> Recording:
    if time_unit not in TIME_UNITS:
        raise InputError(f"{path}: unknown time unit '{time_unit}' (known: "
                         f"{', '.join(TIME_UNITS)})")
    table = dict(zip(names, cols, strict=True))
    if "t" in table:
        column, factor = "t", TIME_UNITS[time_unit]
    elif "t_ms" in table:
        column, factor = "t_ms", TIME_UNITS["ms"]
    elif "t_s" in table:
        column, factor = "t_s", 1.0
    else:
        raise InputError(f"{path}: no 't' column (kneectl frame schema needs t in seconds, or "
                         "t_ms in milliseconds)")
    t = table.pop(column) * factor
    if factor == 1.0:
        check_time_unit(path, t, column)
    rec = Recording(path, t, _uniform_rate(path, t), table, fmt,
                    {"record": path.stem, "time_unit": "ms" if factor != 1.0 else "s"})
    return rec.validate(nan_policy=nan_policy)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_csv(path: Path, nan_policy: str = "error", time_unit: str = "s") -> Recording:
    """CSV in kneectl's frame schema (header row, ``t`` column in seconds unless
    ``time_unit``)."""
    _check_exists(path)
    lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines()
             if ln.strip()]
    if len(lines) < 2:
        raise InputError(f"{path}: no data rows")
    names = [h.strip() for h in lines[0].split(",")]
    if len(names) == 1:
        for sep, word in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
            if sep in lines[0]:
                raise InputError(f"{path}: columns separated by {word}; kneectl frame CSV "
                                 "separates them by commas (and uses '.' for decimals)")
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        parts = ln.split(",")
        if len(parts) != len(names):
            where = "last line (truncated file?)" if i == len(lines) else f"line {i}"
            raise InputError(f"{path}: {where} has {len(parts)} fields, header has {len(names)}")
        try:
            rows.append([float(v) if v.strip() else float("nan") for v in parts])
        except ValueError:
            j = next(j for j, v in enumerate(parts) if v.strip() and not _is_float(v))
            raise InputError(f"{path}: line {i}, column '{names[j]}': '{parts[j].strip()[:20]}' "
                             "is not a number") from None
    data = np.asarray(rows, dtype=np.float64)
    return _from_columns(path, names, [data[:, j].copy() for j in range(len(names))], "csv",
                         nan_policy, time_unit)


def read_parquet(path: Path, nan_policy: str = "error", time_unit: str = "s") -> Recording:
    """Parquet in kneectl's frame schema (numeric columns, ``t`` in seconds unless
    ``time_unit``)."""
    _check_exists(path)
    try:
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover
        raise InputError(f"{path}: reading Parquet needs 'pyarrow'") from None
    try:
        table = pq.read_table(path)
    except Exception as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: cannot read Parquet ({msg})") from None
    names: list[str] = []
    cols: list[FloatArray] = []
    for name in table.column_names:
        col = table.column(name)
        try:
            arr = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
        except (TypeError, ValueError):
            continue  # non-numeric columns (labels) are not channels
        names.append(name)
        cols.append(arr)
    return _from_columns(path, names, cols, "parquet", nan_policy, time_unit)


def read_c3d(path: Path, nan_policy: str = "error") -> Recording:
    """A C3D trial (any vendor; see :mod:`kneectl.sensing.c3d`)."""
    _check_exists(path)
    from kneectl.sensing.c3d import read_c3d_recording

    return read_c3d_recording(path, nan_policy)


# BMClab PDS (dos Santos et al. 2017): each foot on its own force plate; Y vertical, X
# antero-posterior (N, m)
PDS_COLUMNS = frozenset({"Time", "RGRF_Y", "LGRF_Y", "RCOP_X", "LCOP_X"})
PDS_HEEL_SITE = 0.14   # heel and MP sites, fractions of the foot length from the heel: the
PDS_MP_SITE = 0.76     # patent's Table 1 foot (trajectory/foot_model.py), as the MuJoCo insoles
PDS_STANDING_COP = 0.43  # the trial's mean COP, a fraction of the foot from the heel (in quiet
                         # standing the COP lies a few cm in front of the ankle)
PDS_FOOT_M = 0.25      # foot length when no info table beside the file names it (m)


def _pds_foot_length_m(path: Path) -> tuple[float, str]:
    """The trial's foot length from a BMClab info table beside it (``*info*.tsv``/``.txt``
    with ``Trial`` and ``FootLen`` in cm), else :data:`PDS_FOOT_M`."""
    trial = path.name.removesuffix("grf.txt")
    for info in sorted(path.parent.glob("*info*")):
        if info.suffix.lower() not in (".tsv", ".txt"):
            continue
        lines = info.read_text(encoding="utf-8", errors="replace").splitlines()
        if not lines:
            continue
        head = lines[0].split("\t")
        if "Trial" not in head or "FootLen" not in head:
            continue
        i, j = head.index("Trial"), head.index("FootLen")
        for line in lines[1:]:
            row = line.split("\t")
            if len(row) > max(i, j) and row[i] == trial:
                try:
                    cm = float(row[j])
                except ValueError:
                    break
                if 10.0 <= cm <= 40.0:
                    return cm / 100.0, f"{info.name} FootLen {cm:g} cm"
    return PDS_FOOT_M, f"default {PDS_FOOT_M * 100:g} cm"


def read_pds(path: Path, nan_policy: str = "error", forward_sign: float = 1.0) -> Recording:
    """A BMClab PDS trial (``PDS13OR1grf.txt``: tab-separated, a header row, 100 Hz, each foot's
    force in N and centre of pressure in m on its own plate).

    Each foot's vertical force is split between heel and MP (``L_heel``, ``L_mp``, ``R_heel``,
    ``R_mp``, N) by the lever rule on its antero-posterior COP: the foot is placed so that the
    trial's mean COP lies at :data:`PDS_STANDING_COP` of its length from the heel (the plates
    do not say where the foot stands; the length from the info table beside the file, else
    :data:`PDS_FOOT_M`), the heel and MP sites at :data:`PDS_HEEL_SITE` and
    :data:`PDS_MP_SITE`. Whether +X points forward is not documented; the split reads it so
    (``forward_sign`` -1: the other way; docs/standing.md shows the results hold for either).
    Plates read 0 N off contact: the layout ``pds_plates`` takes that as the zero values.
    """
    _check_exists(path)
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        head = fh.readline().split()
    missing = sorted(PDS_COLUMNS - set(head))
    if missing:
        raise InputError(f"{path}: not a BMClab PDS force file (no column {', '.join(missing)})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy's "no data": said below
            a = np.loadtxt(path, skiprows=1, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: unreadable PDS row ({str(exc).splitlines()[0][:80]})") from None
    if a.size == 0:
        raise InputError(f"{path}: no data rows after the header")
    if a.shape[1] != len(head):
        raise InputError(f"{path}: {a.shape[1]} values per row, the header names {len(head)}")
    if a.shape[0] < 2:
        raise InputError(f"{path}: fewer than 2 frames")
    col = {n: a[:, k] for k, n in enumerate(head)}
    foot_m, foot_src = _pds_foot_length_m(path)
    channels: dict[str, FloatArray] = {}
    for side in ("L", "R"):
        fz = col[f"{side}GRF_Y"]
        cop = forward_sign * col[f"{side}COP_X"]
        # where the foot stands: its COP while it carries load (a lifted foot's plate reads
        # junk or 0 for its COP)
        finite = np.isfinite(cop) & np.isfinite(fz)
        loaded = finite & (fz > 0.05 * float(np.max(fz[finite]))) if finite.any() else finite
        mean = float(np.mean(cop[loaded])) if loaded.any() else 0.0
        pos = PDS_STANDING_COP + (cop - mean) / foot_m
        w = np.clip((pos - PDS_HEEL_SITE) / (PDS_MP_SITE - PDS_HEEL_SITE), 0.0, 1.0)
        channels[f"{side}_heel"] = fz * (1.0 - w)
        channels[f"{side}_mp"] = fz * w
    t = col["Time"]
    rec = Recording(path, t, _uniform_rate(path, t), channels, "pds",
                    {"record": path.stem, "foot_length": foot_src})
    return rec.validate(nan_policy=nan_policy)


READERS: dict[str, Callable[[Path, str], Recording]] = {
    "gaitpdb": read_gaitpdb,
    "wfdb": read_wfdb,
    "csv": read_csv,
    "parquet": read_parquet,
    "c3d": read_c3d,
    "pds": read_pds,
}
FRAME_TABLE_FORMATS = ("csv", "parquet")


def read_recording(path: str | Path, fmt: str | None = None,
                   nan_policy: Literal["error", "hold"] = "error",
                   time_unit: str = "s") -> Recording:
    """Read any supported recording; ``fmt`` overrides auto-detection.

    ``nan_policy="hold"`` repairs non-finite samples (see :meth:`Recording.validate`) instead of
    failing on them. ``time_unit``: the unit of a CSV/Parquet frame table's ``t`` column
    (``"s"`` or ``"ms"``; other formats carry their own clock).
    """
    p = Path(path)
    _check_exists(p)
    if fmt is None:
        fmt = detect_format(p)
    if fmt not in READERS:
        raise InputError(f"{p}: unknown format '{fmt}' (known: {', '.join(FORMATS)})")
    if fmt in FRAME_TABLE_FORMATS:
        reader = read_csv if fmt == "csv" else read_parquet
        return reader(p, nan_policy, time_unit)
    if time_unit != "s":
        raise InputError(f"{p}: --time-unit applies to CSV/Parquet frame tables; a {fmt} "
                         "file carries its own clock")
    return READERS[fmt](p, nan_policy)
