"""The gait report a clinician reads (``report.html``) for ``recognize``, ``trajectory`` and
``run``: one self-contained HTML file (figures embedded as PNG data URIs, no script, nothing
fetched).

Every report has the same sections, from a :class:`GaitSeries` (what any of the three commands
knows about the gait): cadence over time and the cadence of steady walking
(:func:`~kneectl.recognition.gait_events.cadence_steps_per_min`, the one cadence figure every
kneectl output prints), stride, stance and swing times per foot with their SD, CV and the
left/right symmetry index, time per portion of locomotion, the phase words (or the TG's phase)
over the chosen window, each heel strike and toe-off, faults, warnings and what was not
computed. A command adds its own figures (the PRM timeline, the knee set point, angle and
torque of a run) as :class:`Figure` objects.

Stride statistics (:func:`stride_stats`): stride time = between consecutive heel strikes of one
foot (<= 4 s, longer gaps are pauses); stance = heel strike to the same foot's next toe-off
before its next heel strike; swing = stride - stance; symmetry index
``SI = 100 |L - R| / ((L + R) / 2)`` (%; 0 = symmetric) of the left and right means.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kneectl.recognition.gait_events import cadence_steps_per_min
from kneectl.recognition.portion import WALKING_PORTIONS, Portion

MAX_STRIDE_S = 4.0
MAX_EVENT_ROWS = 400
MAX_PLOT_POINTS = 40000
PORTION_COLORS = {Portion.STA: "#d9d9d9", Portion.BTW: "#fdd49e", Portion.CTW: "#c7e9c0",
                  Portion.ETW: "#fcbba1", Portion.SDW: "#dadaeb", Portion.SIT: "#bcbddc",
                  Portion.SUP: "#9e9ac8"}


@dataclass
class Figure:
    """A command's own figure in the report: heading, PNG bytes, caption."""

    heading: str
    png: bytes
    caption: str = ""


@dataclass
class GaitSeries:
    """What a command knows about a recording's gait, on the recording's clock (s).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times (s).
    portion : ndarray of int, shape (n,)
        Portion of locomotion (:class:`~kneectl.recognition.portion.Portion` codes).
    cadence_steps_per_min : ndarray, shape (n,)
        The running cadence (Equation 5), NaN before two strikes.
    strikes, toe_offs : dict of str to ndarray
        Heel strike and toe-off times (s) per foot ("left", "right").
    phase : ndarray of int, optional
        Phase words (PRM block 122) or the TG's phase per sample; ``phase_label`` says which.
    """

    source: str
    title: str
    t: np.ndarray
    portion: np.ndarray
    cadence_steps_per_min: np.ndarray
    strikes: dict[str, np.ndarray]
    toe_offs: dict[str, np.ndarray]
    phase: np.ndarray | None = None
    phase_label: str = "phase words (PRM block 122)"
    facts: list[tuple[str, str]] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    faults: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    not_computed: list[str] = field(default_factory=list)
    event_source: str = "the PRM"
    # for a series thinned for its plots (a long run read back from its log): the seconds
    # per portion and the start of walking over every sample (None: from ``t`` and
    # ``portion``)
    portion_s: dict[str, float] | None = None
    walking_start_s: float | None = None
    # the run that wrote the report (its summary.json's ``run_id``; "" when none)
    run_id: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        return float((self.t.size - 1) / self.duration_s) if self.duration_s > 0 else 0.0


def steady_cadence(series: GaitSeries) -> tuple[float | None, int]:
    """The cadence of steady walking (steps/min; None without a valid step) and its steps."""
    cad, n = cadence_steps_per_min(series.strikes.get("left", np.empty(0)),
                                   series.strikes.get("right", np.empty(0)))
    return (None if not np.isfinite(cad) else round(float(cad), 3)), n


def seconds_per_portion(t: np.ndarray, portion: np.ndarray) -> dict[str, float]:
    """Seconds spent in each portion (samples x the sample period)."""
    if t.size < 2:
        return {}
    dt = float(np.median(np.diff(t)))
    codes, counts = np.unique(np.asarray(portion, dtype=np.int64), return_counts=True)
    return {Portion(int(c)).name: round(float(n) * dt, 3) for c, n in zip(codes, counts,
                                                                         strict=True)}


def _stats(x: np.ndarray) -> dict[str, float | int | None]:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"n": 0, "mean_s": None, "sd_s": None, "cv_percent": None}
    m = float(np.mean(x))
    sd = float(np.std(x, ddof=1)) if x.size > 1 else 0.0
    return {"n": int(x.size), "mean_s": round(m, 4), "sd_s": round(sd, 4),
            "cv_percent": round(100.0 * sd / m, 2) if m > 0 else None}


def _si(a: float | int | None, b: float | int | None) -> float | None:
    if a is None or b is None or not (a + b) > 0:
        return None
    return round(100.0 * abs(float(a) - float(b)) / ((float(a) + float(b)) / 2.0), 2)


def stride_stats(strikes: dict[str, np.ndarray], toe_offs: dict[str, np.ndarray]
                 ) -> dict[str, Any]:
    """Stride, stance and swing times per foot, their variability and the left/right symmetry
    (see the module docstring)."""
    out: dict[str, Any] = {}
    for foot in ("left", "right"):
        hs = np.sort(np.asarray(strikes.get(foot, np.empty(0)), dtype=float))
        to = np.sort(np.asarray(toe_offs.get(foot, np.empty(0)), dtype=float))
        strides, stances, swings = [], [], []
        for a, b in zip(hs[:-1], hs[1:], strict=True):
            if b - a > MAX_STRIDE_S:
                continue
            strides.append(b - a)
            off = to[(to > a) & (to < b)]
            if off.size:
                stances.append(off[0] - a)
                swings.append(b - off[0])
        out[foot] = {"stride": _stats(np.asarray(strides)), "stance": _stats(np.asarray(stances)),
                     "swing": _stats(np.asarray(swings))}
    out["symmetry_index_percent"] = {
        k: _si(out["left"][k]["mean_s"], out["right"][k]["mean_s"])
        for k in ("stride", "stance", "swing")}
    return out


MIN_WALKING_STRETCH_S = 2.0


def walking_start(t: np.ndarray, portion: np.ndarray,
                  min_stretch_s: float = MIN_WALKING_STRETCH_S) -> float | None:
    """Start (s) of the first stretch of walking portions
    (:data:`~kneectl.recognition.portion.WALKING_PORTIONS`) lasting at least ``min_stretch_s``
    (else of the first walking sample; None: no walking at all)."""
    walk = np.isin(np.asarray(portion, dtype=np.int64), [int(p) for p in WALKING_PORTIONS])
    if t.size == 0 or not walk.any():
        return None
    d = np.diff(walk.astype(np.int8))
    starts = np.concatenate((([0] if walk[0] else []), np.flatnonzero(d > 0) + 1)).astype(int)
    ends = np.concatenate((np.flatnonzero(d < 0) + 1, ([walk.size] if walk[-1] else [])))
    for a, b in zip(starts, ends.astype(int), strict=True):
        if float(t[b - 1] - t[a]) >= min_stretch_s:
            return float(t[a])
    return float(t[starts[0]])


def clip_window(window: tuple[float, float] | None, t: np.ndarray,
                default_s: float = 8.0, portion: np.ndarray | None = None,
                start_s: float | None = None) -> tuple[tuple[float, float], str]:
    """The zoom window clipped to the recording, and a note when it was clipped ("" if not);
    default: ``default_s`` seconds from the start of walking (``start_s``, else
    :func:`walking_start`, given the ``portion`` per sample of ``t``), else from the start of
    the recording."""
    t0, t1 = float(t[0]), float(t[-1])
    if window is None:
        start = start_s if start_s is not None else (
            walking_start(t, portion) if portion is not None else None)
        a = t0 if start is None else start
        return (a, min(a + default_s, t1)), ""
    a, b = max(window[0], t0), min(window[1], t1)
    note = ""
    if (a, b) != window:
        note = (f"--window {window[0]:g}:{window[1]:g} clipped to the recording: "
                f"{a:.2f}:{b:.2f} s")
    return (a, b), note


def shade_portions(ax: Any, t: np.ndarray, portion: np.ndarray) -> None:
    """Shade each stretch of one portion of locomotion behind a time plot."""
    if t.size == 0:
        return
    edges = np.flatnonzero(np.diff(portion.astype(np.int64)) != 0) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(t) - 1]))
    for a, b in zip(starts, ends, strict=True):
        p = Portion(int(portion[a]))
        ax.axvspan(t[a], t[b], color=PORTION_COLORS.get(p, "#fee391"), lw=0, zorder=0)


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _decimate(n: int) -> slice:
    return slice(None, None, max(1, n // MAX_PLOT_POINTS))


def cadence_png(series: GaitSeries) -> bytes:
    """Cadence over time with the portions shaded and the heel strikes marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    t = series.t
    k = _decimate(t.size)
    fig, ax = plt.subplots(figsize=(12, 2.8))
    shade_portions(ax, t[k], series.portion[k])
    ax.plot(t[k], series.cadence_steps_per_min[k], color="k", lw=1.0,
            label="cadence (Eq. 5, steps/min)")
    cad = np.asarray(series.cadence_steps_per_min, dtype=float)
    fin = cad[np.isfinite(cad)]
    top = max(float(np.percentile(fin, 99)) * 1.15 if fin.size else 150.0, 60.0)
    ax.set_ylim(0, top)
    for foot, y, c in (("left", 0.95, "#2171b5"), ("right", 0.88, "#cb181d")):
        hs = series.strikes.get(foot, np.empty(0))
        ax.plot(hs, np.full(len(hs), top * y), "|", color=c, ms=6, label=f"{foot} heel strikes")
    steady, _ = steady_cadence(series)
    if steady is not None:
        ax.axhline(steady, color="0.4", ls="--", lw=0.8, label="steady-walking cadence")
    ax.set_xlim(float(t[0]), float(t[-1]) if t.size > 1 else float(t[0]) + 1.0)
    ax.set_ylabel("cadence (steps/min)")
    ax.set_xlabel("time (s)")
    handles = [Patch(color=c, label=p.name) for p, c in PORTION_COLORS.items()
               if np.any(series.portion == p)]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], loc="upper left",
              bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False)
    fig.tight_layout()
    return _png(fig)


def window_png(series: GaitSeries, window: tuple[float, float],
               traces: Sequence[tuple[str, str, np.ndarray]] = ()) -> bytes:
    """The window: phase words (one colour each) or the TG phase, heel strikes and toe-offs,
    and the command's ``traces`` (label, unit, values per sample), each in its own panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = series.t
    if not window[1] > window[0]:  # a recording of one sample
        window = (window[0], window[0] + 1e-3)
    win = (t >= window[0]) & (t <= window[1])
    have_phase = series.phase is not None and bool(np.any(series.phase[win] != 0))
    n = 1 + len(traces) if have_phase else max(1, len(traces))
    fig, axes = plt.subplots(n, 1, figsize=(12, 1.3 + 1.8 * n), sharex=True, squeeze=False)
    ax_all = [a[0] for a in axes]
    row = 0
    if have_phase and series.phase is not None:
        ax = ax_all[0]
        words = series.phase[win]
        uniq = list(dict.fromkeys(int(w) for w in words))
        idx = np.array([uniq.index(int(w)) for w in words])
        ax.imshow(idx[None, :], aspect="auto", cmap=plt.get_cmap("tab20"), vmin=0, vmax=19,
                  extent=(float(t[win][0]), float(t[win][-1]), 0, 1), interpolation="nearest")
        ax.set_yticks([])
        ax.set_ylabel("phase", fontsize=8)
        ax.set_title(f"{series.phase_label}: {len(uniq)} distinct in "
                     f"{window[0]:.2f}-{window[1]:.2f} s, one colour each", fontsize=8,
                     loc="left")
        row = 1
    for (label, unit, y), ax in zip(traces, ax_all[row:], strict=False):
        shade_portions(ax, t[win], series.portion[win])
        ax.plot(t[win], y[win], color="k", lw=1.0)
        ax.set_ylabel(f"{label}\n({unit})", fontsize=8)
    for ax in ax_all:
        for foot, c in (("left", "#2171b5"), ("right", "#cb181d")):
            for x in series.strikes.get(foot, np.empty(0)):
                if window[0] <= x <= window[1]:
                    ax.axvline(x, color=c, lw=0.9)
            for x in series.toe_offs.get(foot, np.empty(0)):
                if window[0] <= x <= window[1]:
                    ax.axvline(x, color=c, lw=0.9, ls=":")
    ax_all[0].set_xlim(*window)
    ax_all[-1].set_xlabel("time (s); solid: heel strike, dotted: toe-off (blue left, red "
                          "right)")
    fig.tight_layout()
    return _png(fig)


def _img(png: bytes, alt: str) -> str:
    return (f'<img alt="{html.escape(alt)}" style="max-width:100%" '
            f'src="data:image/png;base64,{base64.b64encode(png).decode()}">')


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.1f}{unit}" if unit.strip() == "%" else f"{v:.3f}{unit}"
    return f"{v}{unit}"


def report_html(series: GaitSeries, window: tuple[float, float] | None = None,
                with_window_figure: bool = True) -> bytes:
    """The self-contained report (see the module docstring); ``window`` (s) is clipped to the
    recording, and the clipping said in the report."""
    esc = html.escape
    st = stride_stats(series.strikes, series.toe_offs)
    cad, n_steps = steady_cadence(series)
    win, clip_note = clip_window(window, series.t, portion=series.portion,
                                 start_s=series.walking_start_s)
    rows = []
    for k in ("stride", "stance", "swing"):
        left, right = st["left"][k], st["right"][k]
        rows.append(
            f"<tr><td>{k} time (s)</td>"
            f"<td>{_fmt(left['mean_s'])} ± {_fmt(left['sd_s'])} (n={left['n']}, "
            f"CV {_fmt(left['cv_percent'], ' %')})</td>"
            f"<td>{_fmt(right['mean_s'])} ± {_fmt(right['sd_s'])} (n={right['n']}, "
            f"CV {_fmt(right['cv_percent'], ' %')})</td>"
            f"<td>{_fmt(st['symmetry_index_percent'][k], ' %')}</td></tr>")
    portions = "".join(f"<tr><td>{esc(p)}</td><td>{v:.1f}</td></tr>"
                       for p, v in (series.portion_s if series.portion_s is not None
                                    else seconds_per_portion(series.t, series.portion)).items())
    events = sorted([(float(x), f, "heel strike") for f in ("left", "right")
                     for x in series.strikes.get(f, [])]
                    + [(float(x), f, "toe-off") for f in ("left", "right")
                       for x in series.toe_offs.get(f, [])])
    ev_rows = "".join(f"<tr><td>{t:.3f}</td><td>{f}</td><td>{e}</td></tr>"
                      for t, f, e in events[:MAX_EVENT_ROWS])
    more = (f"<p>... and {len(events) - MAX_EVENT_ROWS} more (in the command's table)</p>"
            if len(events) > MAX_EVENT_ROWS else "")
    n_hs = {f: len(series.strikes.get(f, [])) for f in ("left", "right")}
    n_to = {f: len(series.toe_offs.get(f, [])) for f in ("left", "right")}
    facts = "".join(f"<tr><td>{esc(a)}</td><td>{esc(b)}</td></tr>" for a, b in series.facts)
    warns = [*series.warnings, *([clip_note] if clip_note else [])]
    warn = "".join(f"<p class=warn>{esc(w)}</p>" for w in warns)
    figs = "".join(f"<h2>{esc(f.heading)}</h2>{_img(f.png, f.heading)}"
                   + (f"<p>{esc(f.caption)}</p>" if f.caption else "") for f in series.figures)
    if with_window_figure:
        figs = (f"<h2>Window {win[0]:.2f}-{win[1]:.2f} s</h2>"
                + _img(window_png(series, win), "window")) + figs
    fault_rows = "".join(
        f"<tr><td>{_fmt(float(f.get('t', 0.0)))}</td><td>{esc(str(f.get('code', '')))}</td>"
        f"<td>{esc(str(f.get('event', '')))}</td><td>{esc(str(f.get('detail', '')))}</td></tr>"
        for f in series.faults[:MAX_EVENT_ROWS])
    faults = (f"<table><tr><th>t (s)</th><th>fault</th><th>event</th><th>detail</th></tr>"
              f"{fault_rows}</table>" if series.faults else "<p>none</p>")
    notes = "".join(f"<li>{esc(n)}</li>" for n in series.not_computed)
    run_meta = (f'\n<meta name="kneectl-run-id" content="{esc(series.run_id)}">'
                if series.run_id else "")
    run_note = f"; run {esc(series.run_id)}" if series.run_id else ""
    doc = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>kneectl gait report: {esc(series.title)}</title>{run_meta}
<style>body{{font-family:sans-serif;max-width:1300px;margin:1em auto;color:#222}}
table{{border-collapse:collapse;margin:.5em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;
text-align:left}}th{{background:#eee}}.warn{{color:#a33}}</style></head><body>
<h1>Gait report: {esc(series.title)}</h1>
<table>{facts}</table>{warn}
<h2>Cadence and strides</h2>
<p>Cadence of steady walking: <b>{'n/a' if cad is None else f'{cad:.1f}'}</b> steps/min
(60 x steps / their duration over {n_steps} step interval(s) between alternating heel strikes,
each within 0.5-1.5 x their median; turns and stops left out). Heel strikes left
{n_hs['left']}, right {n_hs['right']}; toe-offs left {n_to['left']}, right {n_to['right']}
(from {esc(series.event_source)}).</p>
<table><tr><th></th><th>left (mean ± SD)</th><th>right (mean ± SD)</th>
<th>symmetry index</th></tr>{''.join(rows)}</table>
<p>Symmetry index = 100 |L − R| / ((L + R) / 2); 0 % is symmetric. Stride time: consecutive
heel strikes of one foot (gaps over {MAX_STRIDE_S:g} s are pauses, not strides). CV = SD /
mean.</p>
{_img(cadence_png(series), "cadence over time")}
<h2>Time per portion of locomotion</h2>
<table><tr><th>portion</th><th>seconds</th></tr>{portions}</table>
{figs}
<h2>Heel strikes and toe-offs</h2>
<table><tr><th>t (s)</th><th>foot</th><th>event</th></tr>{ev_rows}</table>{more}
<h2>Faults</h2>{faults}
<h2>Not computed</h2><ul>{notes or '<li>nothing: every output was computed</li>'}</ul>
<p style="color:#777">kneectl {esc(_version())}; input {esc(series.source)}{run_note}</p>
</body></html>
"""
    return doc.encode("utf-8")


def _version() -> str:
    from kneectl import __version__

    return __version__
