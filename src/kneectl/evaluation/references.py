"""The references a recording carries, and the PRM's heel strikes scored against them.

Used by ``kneectl evaluate`` to give each row recall, precision, median |dt| and cadence error
where its file has a reference; the matching and the tolerance are those of
docs/validation.md (:func:`kneectl.evaluation.events.match_events` at
:data:`kneectl.evaluation.prm_tuning.MATCH_S`), so a gaitndd record scores here exactly as in
its validation table.

References, in the order they are looked for:

* **gaitndd ``.ts``** (a WFDB header ``NAME.hea`` with ``NAME.ts`` beside it or one folder up,
  PhysioNet's ``raw/`` layout): the left heel strikes of column 1
  (:func:`~kneectl.evaluation.prm_tuning.ts_events`, the validation's reader). The reference
  cadence is that of the left strides (:func:`stride_cadence_steps_per_min`).
* **gaitpdb total force**: the strikes found offline on the total-force columns 18-19
  (:func:`~kneectl.evaluation.prm.reference_strikes_total`, the validation's cadence
  reference), both feet; the PRM reads the heel sensors, not the totals.
* **C3D**: the EVENT group's foot strikes, else the force plates' contact onsets
  (:func:`~kneectl.sensing.c3d.plate_contacts`). A reference that is the PRM's own input (the
  EVENT group on layout ``c3d_events``, the plates on ``c3d_plates``) is used only when the file
  has no other, and the row says so (``reference_independent`` false).
* **declared columns** of a CSV/Parquet frame table: ``L_ref_strike`` / ``R_ref_strike``, 0/1
  columns whose rising edges are the reference heel strikes (a one-frame pulse per strike, or
  the foot's contact state).

Cadence error: the PRM's cadence (:func:`~kneectl.recognition.gait_events.cadence_steps_per_min`
over its heel strikes, as ``kneectl recognize`` reports it) minus the reference's (the same
definition over the reference strikes where both feet have them).

Baseline on the same records and feet: the validation's fixed threshold on the normalized heel
pressure (:func:`~kneectl.evaluation.prm_tuning.threshold_strikes` at
:data:`~kneectl.evaluation.prm_tuning.BASELINE_THRESHOLD`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.errors import KneectlError
from kneectl.evaluation.events import EventMatch, match_events, pool
from kneectl.recognition.gait_events import cadence_steps_per_min
from kneectl.runtime.recognition import RecognitionRun
from kneectl.sensing.side import SIDES as BOTH_SIDES

SIDES = tuple(s.value for s in BOTH_SIDES)
REF_COLUMNS = {s.value: f"{s.prefix}_ref_strike" for s in BOTH_SIDES}
HEEL_COLUMN = {s.value: s.heel for s in BOTH_SIDES}  # each foot's heel pressure in result.f
MAX_STRIDE_S = 4.0  # two steps of cadence_steps_per_min's longest interval
MIN_STRIDE_S = 0.4


@dataclass(frozen=True)
class Reference:
    """Reference heel strikes of a recording (s, per foot; a foot absent is not scored)."""

    source: str
    strikes: dict[str, np.ndarray]
    cadence_steps_per_min: float
    independent: bool = True


def stride_cadence_steps_per_min(strikes: np.ndarray,
                                 steady_band: tuple[float, float] = (0.5, 1.5)) -> float:
    """Cadence from one foot's strikes: 120 x (stride intervals kept) / their total duration,
    keeping, as :func:`cadence_steps_per_min` does for steps, the strides of
    ``MIN_STRIDE_S``-``MAX_STRIDE_S`` within ``steady_band`` x their median (NaN if none)."""
    dt = np.diff(np.sort(np.asarray(strikes, dtype=float)))
    dt = dt[(dt >= MIN_STRIDE_S) & (dt <= MAX_STRIDE_S)]
    if dt.size == 0:
        return float("nan")
    med = float(np.median(dt))
    dt = dt[(dt >= steady_band[0] * med) & (dt <= steady_band[1] * med)]
    return float(120.0 * dt.size / dt.sum()) if dt.size else float("nan")


def _cadence(strikes: dict[str, np.ndarray]) -> float:
    if set(strikes) == set(SIDES):
        return cadence_steps_per_min(strikes["left"], strikes["right"])[0]
    (only,) = strikes.values()
    return stride_cadence_steps_per_min(only)


def _make(source: str, strikes: dict[str, Any], independent: bool = True
          ) -> Reference | None:
    got = {s: np.sort(np.asarray(v, dtype=float)) for s, v in strikes.items() if len(v)}
    if not got:
        return None
    return Reference(source, got, _cadence(got), independent)


def gaitndd_ts(path: Path) -> Path | None:
    """The ``.ts`` of a gaitndd WFDB header: beside it, or one folder up (PhysioNet's raw/)."""
    if path.suffix.lower() != ".hea":
        return None
    for cand in (path.with_suffix(".ts"), path.parent.parent / f"{path.stem}.ts"):
        if cand.is_file():
            return cand
    return None


def _rising_edges(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    on = np.nan_to_num(np.asarray(x, dtype=float)) > 0.5
    k = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    if on.size and on[0]:
        k = np.concatenate(([0], k))
    return t[k]


def find_reference(path: Path, run: RecognitionRun) -> Reference | None:
    """The recording's reference (module docstring), or None; raises ``ValueError`` /
    ``OSError`` on a reference file that cannot be read."""
    from kneectl.evaluation.prm_tuning import ts_events

    rec = run.recording
    ts = gaitndd_ts(path)
    if ts is not None:
        return _make("gaitndd .ts", {"left": ts_events(ts)[0]})
    if rec.source_format == "gaitpdb" and {"L_total", "R_total"} <= set(rec.channels):
        from kneectl.evaluation.prm import reference_strikes_total

        fs = rec.sampling_rate_hz
        return _make("gaitpdb total force", {
            s: rec.t[reference_strikes_total(rec.channel(f"{s[0].upper()}_total"), fs)]
            for s in SIDES})
    if rec.source_format == "c3d":
        return _c3d_reference(path, run.layout_name)
    cols = {s: c for s, c in REF_COLUMNS.items() if c in rec.channels}
    if cols:
        return _make(f"columns {'/'.join(cols.values())}",
                     {s: _rising_edges(rec.t, rec.channel(c)) for s, c in cols.items()})
    return None


def _c3d_reference(path: Path, layout: str) -> Reference | None:
    from kneectl.sensing.c3d import plate_contacts, read_c3d

    d = read_c3d(path)
    cands: list[Reference] = []
    ev = _make("C3D EVENT", {s: d.event_times(s, "strike") for s in SIDES},
               layout != "c3d_events")
    if ev is not None:
        cands.append(ev)
    contacts = [c for c in plate_contacts(d) if c.side is not None]
    pl = _make("C3D plates", {s: [c.on_s for c in contacts if c.side == s] for s in SIDES},
               layout != "c3d_plates")
    if pl is not None:
        cands.append(pl)
    for c in cands:
        if c.independent:
            return c
    if cands:
        return Reference(f"{cands[0].source} (the PRM's input)", cands[0].strikes,
                         cands[0].cadence_steps_per_min, False)
    return None


def _match_json(m: EventMatch) -> str:
    return json.dumps({"n_reference": m.n_reference, "n_detected": m.n_detected,
                       "dt_s": [float(x) for x in m.dt_s]})


def match_from_json(text: str | None, record: str = "") -> EventMatch | None:
    """An :class:`EventMatch` back from a row's ``*_match`` column (for pooling rows)."""
    if not text:
        return None
    from kneectl.evaluation.prm_tuning import MATCH_S

    d = json.loads(text)
    return EventMatch(record, "heel_strike", MATCH_S, int(d["n_reference"]),
                      int(d["n_detected"]), np.asarray(d["dt_s"], dtype=float))


def _f(v: float, nd: int) -> float | None:
    return round(float(v), nd) if np.isfinite(v) else None


def score_columns(path: Path, run: RecognitionRun) -> dict[str, Any]:
    """The score columns of an evaluate row: empty (None) where the file has no reference;
    a reference that cannot be read leaves them empty too, with ``reference`` saying why."""
    from kneectl.evaluation.prm_tuning import BASELINE_THRESHOLD, MATCH_S, threshold_strikes

    out: dict[str, Any] = dict.fromkeys(SCORE_COLUMNS)
    try:
        ref = find_reference(path, run)
    except (OSError, ValueError, IndexError, KneectlError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        out["reference"] = f"unreadable: {msg}"[:200]
        return out
    if ref is None:
        return out
    rec = run.recording
    fs = rec.sampling_rate_hz
    det = dict(zip(SIDES, run.heel_strike_times, strict=True))
    name = path.stem
    prm = pool([match_events(det[s], ref.strikes[s], MATCH_S, name, "heel_strike")
                for s in SIDES if s in ref.strikes], name)
    base = pool([match_events(
        rec.t[threshold_strikes(run.result.f[:, HEEL_COLUMN[s]], BASELINE_THRESHOLD, fs)],
        ref.strikes[s], MATCH_S, name, "heel_strike (baseline)")
        for s in SIDES if s in ref.strikes], name)
    cad = cadence_steps_per_min(det["left"], det["right"])[0]
    out.update({
        "reference": ref.source,
        "reference_independent": ref.independent,
        "reference_feet": "/".join(s for s in SIDES if s in ref.strikes),
        "reference_strikes": prm.n_reference,
        "recall": _f(prm.recall, 6), "precision": _f(prm.precision, 6),
        "median_abs_dt_ms": _f(1000.0 * prm.median_abs_dt_s, 2),
        "reference_cadence_steps_per_min": _f(ref.cadence_steps_per_min, 3),
        "cadence_error_steps_per_min": _f(cad - ref.cadence_steps_per_min, 3),
        "baseline_recall": _f(base.recall, 6), "baseline_precision": _f(base.precision, 6),
        "baseline_median_abs_dt_ms": _f(1000.0 * base.median_abs_dt_s, 2),
        "strike_match": _match_json(prm), "baseline_match": _match_json(base),
    })
    return out


SCORE_COLUMNS: Sequence[str] = (
    "reference", "reference_independent", "reference_feet", "reference_strikes", "recall",
    "precision", "median_abs_dt_ms", "reference_cadence_steps_per_min",
    "cadence_error_steps_per_min", "baseline_recall", "baseline_precision",
    "baseline_median_abs_dt_ms", "strike_match", "baseline_match")
