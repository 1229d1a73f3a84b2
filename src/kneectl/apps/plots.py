"""Figures and the gait report for clinicians: the PRM timeline (``timeline.png``) and a
self-contained ``report.html`` (``kneectl recognize``; built by
:mod:`kneectl.reports.gait`, as the reports of ``run`` and ``trajectory``).

The timeline has an overview of the whole recording (portions of locomotion shaded, cadence in
steps/min, heel strikes) and a zoom window (``window=(start, end)`` in s, default the first 8 s
of walking) with one panel per sensor the layout has (no placeholder panels), heel strikes and
toe-offs, and the phase words. Legends sit outside the data, on the right.

Stride statistics (:func:`stride_stats`): stride time = between consecutive heel strikes of one
foot (<= 4 s, longer gaps are pauses); stance = heel strike to the same foot's next toe-off
before its next heel strike; swing = stride - stance; symmetry index
``SI = 100 |L - R| / ((L + R) / 2)`` (%; 0 = symmetric) of the left and right means.
"""

from __future__ import annotations

import io
from typing import TYPE_CHECKING, Any

import numpy as np

from kneectl.recognition.states import HeelState, MPState
from kneectl.reports.gait import PORTION_COLORS, shade_portions

if TYPE_CHECKING:
    from kneectl.runtime.recognition import RecognitionRun

STATE_COLORS = {1: "#08519c", 2: "#3182bd", 3: "#6baed6", 4: "#fd8d3c", 5: "#f16913",
                6: "#d94801", 7: "#ffffff", 8: "#31a354", 0: "#000000"}
SENSOR_LABELS = ("left heel (f_r1)", "left MP (f_r2)", "right heel (f_r3)", "right MP (f_r4)")
MAX_STRIDE_S = 4.0
DEFAULT_WINDOW_S = 8.0


def default_window(run: RecognitionRun, window_s: float = DEFAULT_WINDOW_S) -> tuple[float,
                                                                                     float]:
    """The first ``window_s`` seconds of walking (the first stretch of walking portions,
    :func:`kneectl.reports.gait.walking_start`), else of the recording."""
    from kneectl.reports.gait import walking_start

    t = run.recording.t
    start = walking_start(t, run.result.portion)
    t0 = float(t[0]) if start is None else start
    return t0, min(t0 + window_s, float(t[-1]))


def _load_label(run: RecognitionRun) -> str:
    if run.calibration.method == "quiet_standing":
        return "load / standing total"
    return "load / mean total (no standing span)"


def _stride_line(run: RecognitionRun) -> str:
    """One line of stride statistics for the timeline's title."""
    from kneectl.recognition.gait_events import cadence_steps_per_min

    st = stride_stats(run)
    cad, _ = cadence_steps_per_min(*run.heel_strike_times)
    # the one cadence of every output (summary.json, report.html): steady walking's
    parts = [f"cadence {cad:.1f} steps/min (steady walking)" if np.isfinite(cad)
             else "cadence n/a"]
    for foot in ("left", "right"):
        s = st[foot]["stride"]
        if s["n"]:
            stance = st[foot]["stance"]["mean_s"]
            parts.append(f"{foot} stride {s['mean_s']:.2f} ± {s['sd_s']:.2f} s (n={s['n']})"
                         + (f", stance {stance:.2f} s" if stance is not None else ""))
    si = st["symmetry_index_percent"]["stride"]
    if si is not None:
        parts.append(f"stride symmetry index {si:.1f} %")
    return "; ".join(parts)


def timeline_png(run: RecognitionRun, window: tuple[float, float] | None = None) -> bytes:
    """Overview of the whole recording plus a zoom window with per-sensor states (PNG)."""
    import matplotlib.pyplot as plt

    fig = timeline_figure(run, window)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def timeline_figure(run: RecognitionRun, window: tuple[float, float] | None = None) -> Any:
    """The matplotlib figure of :func:`timeline_png` (caller closes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    res = run.result
    t = run.recording.t
    f = res.f
    t0, t1 = window if window is not None else default_window(run)
    win = (t >= t0) & (t <= t1)
    sensors = [j for j in range(4) if run.pressures.available[j]]
    have_phase = bool(np.any(res.phase[win] != 0))
    n_rows = 1 + len(sensors) + (1 if have_phase else 0)
    ratios = [1.3] + [1.0] * len(sensors) + ([0.35] if have_phase else [])
    fig, axes = plt.subplots(n_rows, 1, figsize=(13, 2.0 + 1.9 * n_rows), squeeze=False,
                             gridspec_kw={"height_ratios": ratios})
    ax_all = [a[0] for a in axes]
    hl, hr = run.heel_strike_times
    # overview: portions, cadence, heel strikes (not the raw loads: minutes of them are a band)
    ax = ax_all[0]
    shade_portions(ax, t, res.portion)
    cad = np.asarray(res.cadence_steps_per_min, dtype=float)
    ax.plot(t, cad, color="k", lw=1.0, label="cadence (steps/min)")
    finite = cad[np.isfinite(cad)]
    top = float(np.percentile(finite, 99)) * 1.15 if finite.size else 150.0
    top = max(top, 60.0)
    ax.set_ylim(0, top)
    ax.plot(hl, np.full(hl.size, top * 0.93), "|", color="#2171b5", ms=6,
            label="left heel strikes")
    ax.plot(hr, np.full(hr.size, top * 0.85), "|", color="#cb181d", ms=6,
            label="right heel strikes")
    ax.axvspan(t0, t1, fill=False, ec="k", lw=1.0, ls="--")
    ax.set_xlim(t[0], t[-1])
    ax.set_ylabel("cadence (steps/min)", fontsize=8)
    ax.set_title(f"{run.recording.path.name}: whole recording ({run.recording.duration_s:.1f} s)"
                 f"; dashed box = zoom {t0:.1f}-{t1:.1f} s below\n{_stride_line(run)}",
                 fontsize=9, loc="left")
    handles = [Patch(color=c, label=p.name) for p, c in PORTION_COLORS.items()
               if np.any(res.portion == p)]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], loc="upper left",
              bbox_to_anchor=(1.005, 1.0), fontsize=7, title="portions / marks",
              title_fontsize=7, frameon=False)
    hs, to = res.heel_strike, res.toe_off
    for row, j in enumerate(sensors, start=1):
        ax = ax_all[row]
        shade_portions(ax, t[win], res.portion[win])
        ax.plot(t[win], f[win, j], color="k", lw=1.0, label="normalized load")
        ax.plot(t[win], res.f_filtered[win, j], color="#6a51a3", lw=1.0, ls="--",
                label="filtered (Eq. 4)")
        st = res.states[win, j]
        peak = max(float(np.nanmax(f[win, j])) if win.any() else 0.0, 0.05) * 1.15
        ax.scatter(t[win], np.full(st.shape, peak), c=[STATE_COLORS.get(int(s), "#000000")
                                                       for s in st], marker="s", s=6, lw=0)
        side = j // 2
        for et in t[win][hs[win, side]]:
            ax.axvline(et, color="#e6550d", lw=0.9)
        for et in t[win][to[win, side]]:
            ax.axvline(et, color="#3182bd", lw=0.9, ls=":")
        ax.set_ylabel(f"{SENSOR_LABELS[j]}\n{_load_label(run)}", fontsize=7)
        ax.set_xlim(t0, t1)
        enum = HeelState if j % 2 == 0 else MPState
        used = sorted({int(s) for s in st if int(s) >= 0})
        ax.set_title("states (squares): " + ", ".join(enum(s).name.lower() for s in used),
                     fontsize=7, loc="left")
        if row == 1:
            marks = [Line2D([], [], color="#e6550d", label="heel strike"),
                     Line2D([], [], color="#3182bd", ls=":", label="toe-off")]
            ax.legend(handles=ax.get_legend_handles_labels()[0] + marks, loc="upper left",
                      bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False)
    if have_phase:
        ax = ax_all[-1]
        words = res.phase[win]
        uniq = list(dict.fromkeys(int(w) for w in words))
        cmap = plt.get_cmap("tab20")
        idx = np.array([uniq.index(int(w)) for w in words])
        ax.imshow(idx[None, :], aspect="auto", cmap=cmap, vmin=0, vmax=19,
                  extent=(float(t[win][0]), float(t[win][-1]), 0, 1), interpolation="nearest")
        ax.set_yticks([])
        ax.set_xlim(t0, t1)
        ax.set_ylabel("phase\nwords", fontsize=7)
        ax.set_title(f"phase words (block 122): {len(uniq)} distinct in the window, one colour "
                     "each", fontsize=7, loc="left")
    ax_all[-1].set_xlabel("time (s)")
    state_handles = [Patch(color=STATE_COLORS[s], label=HeelState(s).name.lower()) for s in
                     (1, 2, 3, 4, 6, 7, 8)]
    fig.legend(handles=state_handles, loc="lower center", ncol=7, fontsize=7,
               title="sensor state colours", title_fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 0.86, 1))
    return fig


def stride_stats(run: RecognitionRun) -> dict[str, Any]:
    """Stride, stance and swing times per foot, their variability and the left/right symmetry
    (:func:`kneectl.reports.gait.stride_stats`)."""
    from kneectl.reports.gait import stride_stats as by_times

    (hl, hr), (tl, tr) = run.heel_strike_times, run.toe_off_times
    return by_times({"left": hl, "right": hr}, {"left": tl, "right": tr})


def gait_series(run: RecognitionRun, summary: dict[str, Any]) -> Any:
    """The :class:`~kneectl.reports.gait.GaitSeries` of a recognition run."""
    from kneectl.reports.gait import GaitSeries

    (hl, hr), (tl, tr) = run.heel_strike_times, run.toe_off_times
    s = summary
    cal = s["calibration"]
    facts = [("recording", f"{s['format']}, layout {s['layout']}, {s['duration_s']:.1f} s at "
                           f"{s['sampling_rate_hz']:g} Hz"),
             ("prosthetic side", str(s["prosthetic_side"])),
             ("calibration", f"{cal['method']}" + (f" ({cal['source']})" if cal.get("source")
                                                   else ""))]
    warnings = ([cal["warning"]] if "warning" in cal else []) + list(s.get("warnings", []))
    return GaitSeries(str(s["input"]), run.recording.path.name, run.recording.t,
                      run.result.portion.astype(np.int64),
                      np.asarray(run.result.cadence_steps_per_min, dtype=float),
                      {"left": hl, "right": hr}, {"left": tl, "right": tr},
                      run.result.phase.astype(np.int64), facts=facts, warnings=warnings,
                      not_computed=list(s.get("not_computed", [])),
                      run_id=str(s.get("run_id", "")))


def recognition_cycles(run: RecognitionRun) -> tuple[list[Any], list[str], str]:
    """Each foot's knee flexion (deg; and the knee moment in N·m where the recording has one)
    per % gait cycle, cut at the PRM's heel strikes of that foot; what is missing; where the
    angles come from. Knee angles: a C3D trial's Plug-in-Gait ``LKneeAngles``/``RKneeAngles``
    (both sides, on the file's clock as the PRM's events), else the recording's
    ``knee_angle`` channel (frame schema, rad), taken as the prosthetic side's."""
    from kneectl.errors import InputError
    from kneectl.reports.gait_cycle import cut_cycles

    rec = run.recording
    (hl, hr), (tl, tr) = run.heel_strike_times, run.toe_off_times
    strikes, offs = {"left": hl, "right": hr}, {"left": tl, "right": tr}
    knee: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, str]]] = {}
    source = ""
    if rec.source_format == "c3d":
        from kneectl.datasets.c3d import read_c3d_trial

        for side in ("left", "right"):
            try:
                trial = read_c3d_trial(rec.path, side)
            except InputError:
                continue
            if trial.knee_angle_deg is not None:
                knee[side] = (np.asarray(trial.t, dtype=float),
                              {"knee": np.asarray(trial.knee_angle_deg, dtype=float)},
                              {"knee": "deg"})
        source = "the C3D's Plug-in-Gait knee angles (LKneeAngles, RKneeAngles)"
    if not knee and "knee_angle" in rec.channels:
        side = run.config.prosthetic_side
        curves = {"knee": np.degrees(np.asarray(rec.channels["knee_angle"], dtype=float))}
        units = {"knee": "deg"}
        if "knee_moment" in rec.channels:
            curves["moment"] = np.asarray(rec.channels["knee_moment"], dtype=float)
            units["moment"] = "N·m"
        knee[side] = (rec.t, curves, units)
        source = ("the recording's knee_angle channel, taken as the prosthetic "
                  f"({side}) side's")
    sets = [cut_cycles(side, t, curves, units, strikes[side], offs[side])
            for side, (t, curves, units) in sorted(knee.items())]
    missing = [f"{side} knee angle per % gait cycle: the input has none"
               for side in ("left", "right") if side not in knee]
    if not any("moment" in s.cycles for s in sets):
        missing.append("knee moment per % gait cycle: the input has none")
    return sets, missing, source


def report_html(run: RecognitionRun, summary: dict[str, Any],
                window: tuple[float, float] | None = None,
                timeline: bytes | None = None, band: Any = None,
                gait: tuple[tuple[bytes, str] | None, list[str]] | None = None) -> bytes:
    """A self-contained gait report (:func:`kneectl.reports.gait.report_html`) with
    the PRM timeline (its zoom ``window`` in s) and, when the input has knee angles, the
    gait-cycle figure (``gait``: :func:`gait_cycle_png`'s result, else drawn here with
    ``band``)."""
    from kneectl.reports.gait import Figure
    from kneectl.reports.gait import report_html as render

    series = gait_series(run, summary)
    tl_png = timeline if timeline is not None else timeline_png(run, window)
    figures = []
    cycles, missing = gait if gait is not None else gait_cycle_png(run, band)
    series.not_computed += missing
    if cycles is not None:
        figures.append(Figure("Gait cycle: knee angle per % gait cycle", *cycles))
    series.figures = [*figures, Figure("Timeline", tl_png, "Whole recording on top (portions "
                                       "shaded, cadence, heel strikes); the zoom window below, "
                                       "one panel per sensor, with the phase words.")]
    return render(series, window if window is not None else default_window(run),
                  with_window_figure=False)


def gait_cycle_png(run: RecognitionRun, band: Any = None
                   ) -> tuple[tuple[bytes, str] | None, list[str]]:
    """The gait-cycle figure (PNG, caption) of a recognition run, None when the input has no
    knee angle; and what is missing. ``band``: the normative band (default: the packaged)."""
    from kneectl.reports.gait_cycle_plot import gait_cycle_figure
    from kneectl.reports.normative_band import load_band

    sets, missing, source = recognition_cycles(run)
    if not sets:
        return None, ["gait-cycle figure (knee angle per % gait cycle): the input has no knee "
                      "angle (a C3D trial's Plug-in-Gait angles, or a knee_angle column)"]
    png, caption = gait_cycle_figure(sets, band if band is not None else load_band(),
                                     missing=missing, title=f"{run.recording.path.name}: "
                                     "knee flexion per % gait cycle")
    return (png, f"Knee angles: {source}; strides cut at the PRM's heel strikes. {caption}"), \
        missing
