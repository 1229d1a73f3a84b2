"""Figures for clinicians: the PRM timeline (``timeline.png``)."""

from __future__ import annotations

import io
from typing import TYPE_CHECKING

import numpy as np

from kneectl.recognition.portion import Portion
from kneectl.recognition.states import HeelState, MPState

if TYPE_CHECKING:
    from kneectl.analysis.pipeline import RecognitionRun

PORTION_COLORS = {Portion.STA: "#d9d9d9", Portion.BTW: "#fdd49e", Portion.CTW: "#c7e9c0",
                  Portion.ETW: "#fcbba1", Portion.SDW: "#dadaeb", Portion.SIT: "#bcbddc",
                  Portion.SUP: "#9e9ac8"}
STATE_COLORS = {1: "#08519c", 2: "#3182bd", 3: "#6baed6", 4: "#fd8d3c", 5: "#f16913",
                6: "#d94801", 7: "#ffffff", 8: "#31a354", 0: "#000000"}


def _shade_portions(ax: object, t: np.ndarray, portion: np.ndarray) -> None:
    edges = np.flatnonzero(np.diff(portion.astype(np.int64)) != 0) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(t) - 1]))
    for a, b in zip(starts, ends, strict=True):
        p = Portion(int(portion[a]))
        ax.axvspan(t[a], t[b], color=PORTION_COLORS.get(p, "#fee391"), lw=0,  # type: ignore
                   zorder=0)


def timeline_png(run: RecognitionRun, window_s: float = 8.0) -> bytes:
    """Overview of the whole recording plus a zoomed window with per-sensor states."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    res = run.result
    t = run.recording.t
    f = res.f
    walking = np.flatnonzero(res.portion == Portion.CTW)
    t0 = float(t[walking[0]]) if walking.size else float(t[0])
    t1 = min(t0 + window_s, float(t[-1]))
    win = (t >= t0) & (t <= t1)
    labels = ["left heel (f_r1)", "left MP (f_r2)", "right heel (f_r3)", "right MP (f_r4)"]
    fig, axes = plt.subplots(5, 1, figsize=(12, 11), sharex=False,
                             gridspec_kw={"height_ratios": [1.3, 1, 1, 1, 1]})
    ax = axes[0]
    _shade_portions(ax, t, res.portion)
    ax.plot(t, f[:, 0] + f[:, 1], lw=0.6, color="#2171b5", label="left foot (heel + MP)")
    ax.plot(t, f[:, 2] + f[:, 3], lw=0.6, color="#cb181d", label="right foot (heel + MP)")
    ax.axvspan(t0, t1, fill=False, ec="k", lw=1.0, ls="--")
    ax.set_title(f"{run.recording.path.name}: portions of locomotion (shaded) over the whole "
                 f"recording; dashed box = zoom below", fontsize=10)
    ax.set_ylabel("load / standing total")
    ax.set_xlim(t[0], t[-1])
    handles = [Patch(color=c, label=p.name) for p, c in PORTION_COLORS.items()
               if np.any(res.portion == p)]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], loc="upper right",
              fontsize=7, ncol=4)
    hs = res.heel_strike
    to = res.toe_off
    for j in range(4):
        ax = axes[j + 1]
        _shade_portions(ax, t[win], res.portion[win])
        if not run.pressures.available[j]:
            ax.text(0.5, 0.5, f"{labels[j]}: no sensor in layout '{run.layout_name}'",
                    transform=ax.transAxes, ha="center")
            continue
        ax.plot(t[win], f[win, j], color="k", lw=1.0, label="normalized")
        ax.plot(t[win], res.f_filtered[win, j], color="#6a51a3", lw=1.0, ls="--",
                label="filtered (Eq. 4)")
        st = res.states[win, j]
        top = max(float(f[win, j].max()), 0.05) * 1.15
        ax.scatter(t[win], np.full(st.shape, top), c=[STATE_COLORS[int(s)] for s in st],
                   marker="s", s=6, lw=0)
        side = j // 2
        ev_t = t[win][hs[win, side]] if j % 2 == 0 else t[win][to[win, side]]
        for et in ev_t:
            ax.axvline(et, color="#e6550d" if j % 2 == 0 else "#3182bd", lw=0.8)
        ax.set_ylabel(labels[j], fontsize=8)
        ax.set_xlim(t0, t1)
        enum = HeelState if j % 2 == 0 else MPState
        if j == 0:
            ax.legend(loc="upper left", fontsize=7)
        used = sorted(set(int(s) for s in st))
        names = ", ".join(f"{enum(s).name.lower()}" for s in used if s >= 0)
        ax.set_title(f"states (squares): {names}; vertical lines: "
                     f"{'heel strikes' if j % 2 == 0 else 'toe-offs'}", fontsize=7, loc="left")
    axes[-1].set_xlabel("time (s)")
    state_handles = [Patch(color=STATE_COLORS[s], label=HeelState(s).name.lower()) for s in
                     (1, 2, 3, 4, 6, 7, 8)]
    fig.legend(handles=state_handles, loc="lower center", ncol=7, fontsize=7,
               title="sensor state colours", title_fontsize=7)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
