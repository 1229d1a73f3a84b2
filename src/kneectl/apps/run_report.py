"""``report.html`` for ``kneectl run`` (:mod:`kneectl.reports.gait`; ``kneectl trajectory``'s is
:func:`kneectl.apps.trajectory.trajectory_report_html`).

A run's report is read back from what the run wrote (``loop.parquet``, ``summary.json``,
``run.json``): heel strikes and toe-offs are the rises and falls of the controller's contact
state of each foot (the PRM's foot contact, logged per control period), the cadence is the
TG's, the phase words the PRM's, the knee set point, angle and torque over the window and over
the whole run, and every fault the supervisor logged. The gait-cycle figure
(:func:`run_cycles`, :mod:`kneectl.reports.gait_cycle`; also written as ``gait_cycle.png``) cuts
the log, at the control rate, at the prosthetic side's heel strikes (the rises of ``contact``):
knee angle and TG set point (deg), the commanded knee torque (N·m; N·m/kg with the run's body
mass) and the device's knee moment (``knee_moment_nm``) when it logged one throughout; the
sound side has heel strikes but no knee in the log, and the report says so.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.recognition.portion import WALKING_PORTIONS
from kneectl.reports.gait import (
    MAX_PLOT_POINTS,
    MIN_WALKING_STRETCH_S,
    Figure,
    GaitSeries,
    clip_window,
    report_html,
    window_png,
)
from kneectl.reports.gait_cycle import CycleAccumulator, CycleCurves
from kneectl.reports.gait_cycle_plot import gait_cycle_figure
from kneectl.reports.normative_band import NormativeBand, load_band

LOG_COLUMNS = ("t", "contact", "contact_other", "cadence_steps_per_min", "portion_code",
               "phase", "knee_deg", "knee_desired_deg", "torque_nm", "safe",
               "knee_moment_nm")


def _edges(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=bool)
    d = np.diff(x.astype(np.int8))
    return t[1:][d > 0], t[1:][d < 0]


def _chunks(out: Path, every: int, t_offset_s: float, columns: tuple[str, ...]
            ) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray], slice]]:
    """The log read a row group at a time (:func:`kneectl.runtime.log.iter_log`; the whole log
    at 1 kHz had been read into memory at once: issue 21): each chunk's time of every control
    period (s, from ``t_offset_s``), its ``columns`` and the slice of its rows that are every
    ``every``-th period of the log."""
    from kneectl.runtime.log import iter_log

    t0: float | None = None
    start = 0  # the chunk's first row in the log
    for chunk in iter_log(out, columns):
        n = chunk["t"].size
        if not n:
            continue
        if t0 is None:
            t0 = float(chunk["t"][0])
        yield (np.asarray(chunk["t"], dtype=float) - t0 + t_offset_s, chunk,
               slice((-start) % every, None, every))
        start += n


_OVERVIEW = ("t", "portion_code", "cadence_steps_per_min", "phase", "knee_deg",
             "knee_desired_deg", "torque_nm", "safe")
_WINDOW = ("t", "portion_code", "phase", "knee_deg", "knee_desired_deg",
           "torque_nm")
_CYCLE_CURVES = {"knee": "knee_deg", "set point": "knee_desired_deg",
                 "torque": "torque_nm", "moment": "knee_moment_nm"}


class _WalkingStart:
    """:func:`kneectl.reports.gait.walking_start` over consecutive chunks (a walking stretch
    carried across a chunk's end)."""

    def __init__(self, min_stretch_s: float = MIN_WALKING_STRETCH_S) -> None:
        self.min_s = min_stretch_s
        self.found: float | None = None
        self.first: float | None = None
        self._open: float | None = None  # the start (s) of the stretch open at the chunk's end
        self._codes = [int(p) for p in WALKING_PORTIONS]

    def add(self, t: np.ndarray, portion: np.ndarray) -> None:
        if self.found is not None or not t.size:
            return
        walk = np.isin(np.asarray(portion, dtype=np.int64), self._codes)
        d = np.diff(np.concatenate(([0], walk.astype(np.int8), [0])))
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        if not starts.size:
            self._open = None
            return
        if self.first is None:
            self.first = float(t[starts[0]])
        ts = 0.0
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
            ts = self._open if a == 0 and self._open is not None else float(t[a])
            if float(t[b - 1] - ts) >= self.min_s:
                self.found = ts
                return
        self._open = ts if ends[-1] == walk.size else None

    @property
    def start_s(self) -> float | None:
        return self.found if self.found is not None else self.first


@dataclass
class _Scan:
    """What the first reading of the log gives (:func:`_scan`): every ``every``-th period's
    :data:`_OVERVIEW` columns thinned to at most :data:`MAX_PLOT_POINTS` rows (and the last),
    the contact columns' rises and falls over every control period, the seconds per portion
    and the start of walking over every ``every``-th period, the span of those periods (s)
    and whether the knee moment was finite throughout."""

    overview: dict[str, np.ndarray]
    edges: Edges
    portion_s: dict[str, float]
    walking_start_s: float | None
    t_first_s: float
    t_last_s: float
    moment_finite: bool


def _scan(out: Path, every: int, t_offset_s: float) -> _Scan:
    from kneectl.recognition.portion import Portion
    from kneectl.runtime.log import Thinned

    kept = Thinned(MAX_PLOT_POINTS)
    ev: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {
        n: ([], []) for n in ("contact", "contact_other")}
    prev: dict[str, np.ndarray] = {}
    counts: dict[int, int] = {}
    walk = _WalkingStart()
    dt: float | None = None
    first = last = 0.0
    moment_finite, n_rows = True, 0
    for t, chunk, sel in _chunks(out, every, t_offset_s, LOG_COLUMNS):
        for col, (rises, falls) in ev.items():
            tt = np.concatenate((prev.get("t", t[:0]), t))
            x = np.concatenate((prev.get(col, chunk[col][:0]), chunk[col]))
            r, f = _edges(tt, x)
            rises.append(r)
            falls.append(f)
        prev = {"t": t[-1:], "contact": chunk["contact"][-1:],
                "contact_other": chunk["contact_other"][-1:]}
        d = {name: t[sel] if name == "t" else chunk[name][sel] for name in LOG_COLUMNS}
        if not d["t"].size:
            continue
        kept.add({name: d[name] for name in _OVERVIEW})
        codes, cnt = np.unique(np.asarray(d["portion_code"], dtype=np.int64),
                               return_counts=True)
        for c_, n_ in zip(codes.tolist(), cnt.tolist(), strict=True):
            counts[c_] = counts.get(c_, 0) + n_
        walk.add(d["t"], d["portion_code"])
        if dt is None and d["t"].size > 1:  # the rows' spacing (as the median of the first
            dt = float(np.median(np.diff(d["t"])))  # row group's: the log's rate is fixed)
        if not n_rows:
            first = float(d["t"][0])
        last = float(d["t"][-1])
        n_rows += d["t"].size
        moment_finite = moment_finite and bool(np.isfinite(d["knee_moment_nm"]).all())
    edges = {col: (np.concatenate(r) if r else np.empty(0), np.concatenate(f) if f else
                   np.empty(0)) for col, (r, f) in ev.items()}
    portion_s = ({} if n_rows < 2 or dt is None else
                 {Portion(c_).name: round(float(n_) * dt, 3) for c_, n_ in sorted(counts.items())})
    return _Scan(kept.arrays(_OVERVIEW), edges, portion_s, walk.start_s, first, last,
                 moment_finite and n_rows > 0)


Edges = dict[str, tuple[np.ndarray, np.ndarray]]


def _rates(summary: dict[str, Any], manifest: dict[str, Any]) -> tuple[float, int]:
    prate = float(manifest.get("pressure_rate_hz") or summary.get("rate_hz") or 1.0)
    rate = float(summary.get("rate_hz") or prate)
    return rate, max(1, int(round(rate / prate)))


def _outputs(out: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    summary = json.loads((out / "summary.json").read_text())
    manifest = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    return summary, manifest


def run_series(out: Path, t_offset_s: float = 0.0) -> tuple[GaitSeries, dict[str, np.ndarray]]:
    """The gait of a run and its knee traces (deg, N·m) per pressure sample (thinned to at most
    :data:`~kneectl.reports.gait.MAX_PLOT_POINTS` samples), from its outputs (``t_offset_s``:
    the recording's first time, the log counting from 0)."""
    summary, manifest = _outputs(out)
    sc = _scan(out, _rates(summary, manifest)[1], t_offset_s)
    return _series(sc.overview, summary, manifest, sc, out)


def _side(manifest: dict[str, Any]) -> tuple[str, str]:
    side = str(manifest.get("prm", {}).get("prosthetic_side", "right"))
    return side, ("left" if side == "right" else "right")


def _series(c: dict[str, np.ndarray], summary: dict[str, Any], manifest: dict[str, Any],
            sc: _Scan, out: Path) -> tuple[GaitSeries, dict[str, np.ndarray]]:
    t = np.asarray(c["t"], dtype=float)
    edges = sc.edges
    t_offset_s = float(t[0]) if t.size else 0.0
    side, other = _side(manifest)
    strikes = {side: edges["contact"][0], other: edges["contact_other"][0]}
    offs = {side: edges["contact"][1], other: edges["contact_other"][1]}
    prate = float(manifest.get("pressure_rate_hz") or summary.get("rate_hz") or 1.0)
    rate = float(summary.get("rate_hz") or prate)
    k = slice(None)  # c is one row per pressure sample already
    portion = np.asarray(c["portion_code"][k], dtype=np.int64)
    faults = [f for f in summary.get("faults", []) if isinstance(f, dict)]
    for f in faults:
        f["t"] = float(f.get("t", 0.0)) + t_offset_s
    facts = [
        ("input", str(summary.get("input", ""))),
        ("device", str(summary.get("device", ""))),
        ("prosthetic side", side),
        ("body mass", f"{summary.get('body_mass_kg')} kg ({summary.get('body_mass_source')})"),
        ("regulator", str(summary.get("regulator_text", summary.get("regulator", "")))),
        ("control", f"{summary.get('frames')} periods at {rate:g} Hz, "
                    f"{summary.get('deadline_misses')} deadline misses; stop: "
                    f"{summary.get('stop_reason')}"),
        ("knee tracking RMS (deg)", f"{summary.get('knee_rms_error_deg')} outside the safe "
                                    f"state, {summary.get('knee_rms_error_whole_run_deg')} "
                                    "over the whole run"),
        ("knee torque", f"peak {summary.get('knee_torque_peak_nm')} N·m, at the limit "
                        f"{summary.get('knee_torque_saturated_s')} s"),
        ("safety", f"{summary.get('hazards_started')} hazard(s) "
                   f"{', '.join(summary.get('hazard_codes', [])) or ''}; safe state "
                   f"{summary.get('safe_state_s')} s; buckled: "
                   f"{'yes' if summary.get('buckled') else 'no'}"),
    ]
    series = GaitSeries(str(summary.get("input", out)), f"kneectl run ({out.name})", t[k],
                        portion, np.asarray(c["cadence_steps_per_min"][k], dtype=float),
                        strikes, offs, np.asarray(c["phase"][k], dtype=np.int64),
                        facts=facts, faults=faults,
                        event_source="the controller's foot contact (PRM), per control period",
                        portion_s=sc.portion_s, walking_start_s=sc.walking_start_s,
                        run_id=str(summary.get("run_id", "")))
    traces = {"set point": np.asarray(c["knee_desired_deg"][k], dtype=float),
              "knee": np.asarray(c["knee_deg"][k], dtype=float),
              "torque": np.asarray(c["torque_nm"][k], dtype=float),
              "safe": np.asarray(c["safe"][k], dtype=bool)}
    return series, traces


def _knee_overview_png(series: GaitSeries, traces: dict[str, np.ndarray]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = series.t
    k = slice(None, None, max(1, t.size // MAX_PLOT_POINTS))
    fig, axes = plt.subplots(2, 1, figsize=(12, 4.6), sharex=True)
    axes[0].plot(t[k], traces["set point"][k], label="knee set point (TG)")
    axes[0].plot(t[k], traces["knee"][k], "k--", lw=0.8, label="knee angle")
    safe = traces["safe"]
    if safe.any():
        axes[0].fill_between(t[k], 0, 1, where=safe[k], color="r", alpha=0.15, lw=0,
                             transform=axes[0].get_xaxis_transform(), label="safe state")
    for f in series.faults:
        if f.get("event", "start") == "start":
            axes[0].axvline(float(f["t"]), color="r", lw=0.8)
    axes[0].set_ylabel("knee flexion (deg)")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), frameon=False)
    axes[1].plot(t[k], traces["torque"][k], lw=0.8)
    axes[1].set_ylabel("knee torque (N·m, flexion +)")
    axes[1].set_xlabel("time (s); red lines: faults")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def run_cycles(out: Path, every: int, t_offset_s: float, manifest: dict[str, Any], sc: _Scan,
               window: tuple[float, float]
               ) -> tuple[list[CycleCurves], list[str], dict[str, np.ndarray]]:
    """The prosthetic side's strides per % gait cycle (knee angle and TG set point in deg,
    knee torque in N·m and N·m/kg, the device's knee moment when it measured one throughout)
    from the log at the pressure rate (every ``every``-th control period), cut at the heel
    strikes found over every control period (:class:`CycleAccumulator`: the log read a row
    group at a time, bounded memory), what could not be drawn, and the same rows'
    :data:`_WINDOW` columns inside ``window`` (s; thinned beyond
    :data:`~kneectl.reports.gait.MAX_PLOT_POINTS` rows)."""
    from kneectl.runtime.log import Thinned

    side, other = _side(manifest)
    strikes, offs = sc.edges["contact"]
    units = {"knee": "deg", "set point": "deg", "torque": "N·m"}
    missing = []
    if sc.moment_finite:
        units["moment"] = "N·m"
    else:
        missing.append("measured knee moment per % gait cycle: the device logged none "
                       "(knee_moment_nm is NaN: no load cell)")
    acc = CycleAccumulator(side, units, strikes, sc.t_first_s, sc.t_last_s, offs)
    win = Thinned(MAX_PLOT_POINTS)
    cols = tuple(dict.fromkeys(("t", "safe", *_WINDOW, *_CYCLE_CURVES.values())))
    for t, chunk, sel in _chunks(out, every, t_offset_s, cols):
        d = {name: t[sel] if name == "t" else chunk[name][sel] for name in cols}
        acc.add(d["t"], {k: d[_CYCLE_CURVES[k]] for k in units},
                np.asarray(d["safe"], dtype=bool))
        inside = (d["t"] >= window[0]) & (d["t"] <= window[1])
        if inside.any():
            win.add({name: d[name][inside] for name in _WINDOW})
    other_strikes = sc.edges["contact_other"][0]
    missing.append(f"{other} (sound) side per % gait cycle: the run logs its heel strikes "
                   f"({other_strikes.size}) but no knee angle or torque (only the prosthetic "
                   "side is controlled and measured)")
    return [acc.result()], missing, win.arrays(_WINDOW)


def run_report_files(out: Path, window: tuple[float, float] | None = None,
                     t_offset_s: float = 0.0, band: NormativeBand | None = None
                     ) -> dict[str, bytes]:
    """``report.html`` and ``gait_cycle.png`` of a run from its outputs in ``out`` (``band``:
    the normative knee-flexion band, default the packaged one). The log is read twice, a
    row group at a time: the events, the portions and a thinned overview first, then the
    strides and the zoom window's rows (bounded memory whatever the run's length)."""
    summary, manifest = _outputs(out)
    every = _rates(summary, manifest)[1]
    sc = _scan(out, every, t_offset_s)
    series, traces = _series(sc.overview, summary, manifest, sc, out)
    win, _ = clip_window(window, np.array([sc.t_first_s, sc.t_last_s]),
                         start_s=sc.walking_start_s)
    band = band if band is not None else load_band()
    sets, missing, w = run_cycles(out, every, t_offset_s, manifest, sc, win)
    wseries = replace(series, t=np.asarray(w["t"], dtype=float),
                      portion=np.asarray(w["portion_code"], dtype=np.int64),
                      phase=np.asarray(w["phase"], dtype=np.int64),
                      cadence_steps_per_min=np.full(w["t"].size, np.nan), figures=[])
    mass = summary.get("body_mass_kg")
    device = str(summary.get("device", ""))
    note = ("Knee torque: the regulator's command (torque_nm, flexion positive). "
            + ("Knee moment: the device's load cell (knee_moment_nm; on a simulated device the "
               "simulation's ideal pylon load cell, not a measurement)."
               if "moment" in sets[0].cycles else ""))
    gc_png, gc_caption = gait_cycle_figure(sets, band, body_mass_kg=mass, missing=missing,
                                           title=f"kneectl run ({out.name}, {device}): the "
                                                 f"prosthetic ({sets[0].side}) side per % gait "
                                                 "cycle", note=note)
    series.not_computed += missing
    series.figures = [
        Figure("Gait cycle: knee angle, torque and moment per % gait cycle", gc_png,
               gc_caption),
        Figure(f"Knee set point, angle and torque, {win[0]:.2f}-{win[1]:.2f} s",
               window_png(wseries, win,
                          [("knee set point", "deg", np.asarray(w["knee_desired_deg"], float)),
                           ("knee angle", "deg", np.asarray(w["knee_deg"], float)),
                           ("knee torque", "N·m, flexion +",
                            np.asarray(w["torque_nm"], float))]),
               "The phase words on top; solid lines heel strikes, dotted lines toe-offs."),
        Figure("The whole run", _knee_overview_png(series, traces)),
    ]
    frames = out / "frames.png"
    if frames.is_file():  # a MuJoCo run's pictures (kneectl.apps.mujoco_frames)
        series.figures.append(Figure(
            "The simulated walk, its last gait cycle", frames.read_bytes(),
            "Rendered by MuJoCo from the simulator's states; each frame's border and title: "
            "the knee's state then (red: safe state; blue: stance; green: swing; the TG's "
            "cycle fraction)."))
    return {"report.html": report_html(series, window, with_window_figure=False),
            "gait_cycle.png": gc_png}


def run_report_html(out: Path, window: tuple[float, float] | None = None,
                    t_offset_s: float = 0.0) -> bytes:
    """``report.html`` of a run from its outputs in ``out``."""
    return run_report_files(out, window, t_offset_s)["report.html"]
