"""``kneectl run``'s files: the tracking figures in ``summary.json`` and ``loop.png``.

The run (:func:`kneectl.evaluation.closed_loop.run_closed_loop`) writes the log,
``faults.jsonl`` and ``run.json`` itself (the runtime's); this adds what is drawn from it.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kneectl._extras import have
from kneectl._io import atomic_write_bytes
from kneectl.evaluation.closed_loop import LoopResult

if TYPE_CHECKING:
    from kneectl.reports.normative_band import NormativeBand

__all__ = ["FIGURES", "write_run"]

FIGURES = ("loop.png", "report.html", "gait_cycle.png")  # drawn with matplotlib (kneectl[plots])


def write_run(res: LoopResult, summary: dict[str, Any], out: Path,
              window: tuple[float, float] | None = None,
              band: NormativeBand | None = None) -> list[Path]:
    """Add the tracking figures to ``out/summary.json``, draw ``out/loop.png`` and write the
    gait report ``out/report.html`` with its gait-cycle figure also as ``out/gait_cycle.png``
    (zoom ``window`` in s; ``band``: the normative knee-flexion band, default the packaged
    one; the log, ``faults.jsonl`` and ``run.json`` are the runtime's). Without matplotlib
    (``kneectl[plots]``) the figures are not drawn: ``summary.json`` only (:data:`FIGURES` are
    then missing from the list)."""
    written = [out / "loop.parquet", out / "faults.jsonl", out / "run.json"]
    atomic_write_bytes(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    written.append(out / "summary.json")
    if not have("matplotlib"):
        return written
    from kneectl.apps.run_report import run_report_files

    atomic_write_bytes(out / "loop.png", _plot(res))
    written.append(out / "loop.png")
    offset = float(res.t[0]) if res.t.size else 0.0
    files = run_report_files(out, window, offset, band)
    for name in ("report.html", "gait_cycle.png"):
        atomic_write_bytes(out / name, files[name])
        written.append(out / name)
    return written


LABEL_ROWS = 4
LABEL_GAP_PX = 6.0


def place_labels(left_px: Sequence[float], width_px: Sequence[float],
                 n_rows: int = LABEL_ROWS, gap_px: float = LABEL_GAP_PX) -> list[int]:
    """Rows for labels on a time axis so that none overlaps another: each label (its left
    edge and width in pixels, in any order) goes, in order of its left edge, to the lowest row
    whose last label ends ``gap_px`` before it; -1 when no row of ``n_rows`` has room."""
    order = sorted(range(len(left_px)), key=lambda i: left_px[i])
    row_end = [-float("inf")] * n_rows
    rows = [-1] * len(left_px)
    for i in order:
        for r in range(n_rows):
            if left_px[i] >= row_end[r] + gap_px:
                rows[i] = r
                row_end[r] = left_px[i] + width_px[i]
                break
    return rows


def fault_labels(ax: Any, faults: Sequence[tuple[float, str]], fontsize: float = 8.0,
                 n_rows: int = LABEL_ROWS) -> list[Any]:
    """Write each fault's code (``(t in s, code)``) at its time near the top of ``ax``,
    staggered over ``n_rows`` rows so that no two labels overlap (:func:`place_labels`); the
    faults no row has room for are counted in one note at the top right. Returns the texts."""
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    texts = [ax.text(tt, 0.0, f" {code}", color="r", fontsize=fontsize, va="top",
                     transform=ax.get_xaxis_transform(), clip_on=True) for tt, code in faults]
    x0, x1 = ax.get_xlim()
    left, width = [], []
    for (tt, _), txt in zip(faults, texts, strict=True):
        left.append(float(ax.transData.transform((tt, 0.0))[0]))
        width.append(float(txt.get_window_extent(renderer).width))
    rows = place_labels(left, width, n_rows)
    step = 1.25 * fontsize * fig.dpi / 72.0 / max(ax.get_window_extent(renderer).height, 1.0)
    kept, hidden = [], 0
    for (tt, _), txt, r in zip(faults, texts, rows, strict=True):
        if r < 0 or not x0 <= tt <= x1:
            txt.remove()
            hidden += r < 0
            continue
        txt.set_y(0.98 - r * step)
        kept.append(txt)
    if hidden:
        kept.append(ax.text(0.995, 0.03, f"{hidden} more hazard start(s) not labelled "
                            "(faults.jsonl)", transform=ax.transAxes, ha="right", va="bottom",
                            color="r", fontsize=fontsize - 1))
    return kept


def _plot(res: LoopResult) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    walking = res.grf_vertical_n is not None and bool(
        np.nanmax(res.grf_vertical_n, initial=0) > 0)
    # at most ~40 000 points a line (an hour at 1 kHz is 3.6 M periods)
    k = max(1, res.t.size // 40000)
    t = res.t[::k]
    fig, axes = plt.subplots(3 if walking else 2, 1, figsize=(12, 8 if walking else 6),
                             sharex=True)
    axes[0].plot(t, res.desired_deg[::k], label="TG set point")
    axes[0].plot(t, res.knee_deg[::k], "k--", lw=1, label="simulated knee")
    for f in res.faults:
        if f.event == "start":
            axes[0].axvline(f.t, color="r", lw=1.0)
        else:
            axes[0].axvline(f.t, color="r", lw=0.8, ls=":")
    axes[0].set_ylabel("knee flexion (deg)")
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.005, 1.0), frameon=False)
    axes[0].set_title("closed loop PRM -> TG -> PID -> simulated "
                      + ("walking leg" if walking else "knee test rig")
                      + " (red: fault, safe state)", fontsize=9)
    axes[1].plot(t, res.torque_nm[::k], lw=0.8)
    axes[1].set_ylabel("knee torque (N·m, flexion +)")
    if walking and res.thigh_deg is not None and res.grf_vertical_n is not None:
        axes[2].plot(t, res.thigh_deg[::k], label="thigh (deg, knee forward +)")
        ax = axes[2].twinx()
        ax.plot(t, res.grf_vertical_n[::k], color="0.6", lw=0.8)
        ax.set_ylabel("vertical force on the foot (N)", color="0.4")
        axes[2].set_ylabel("thigh (deg)")
    axes[-1].set_xlabel("time (s); red: a hazard starts, dotted: it ends")
    fig.tight_layout(rect=(0, 0, 0.9, 1))  # the legend sits right of the axes
    # after the layout: the labels' room is measured on the final axes
    fault_labels(axes[0], [(f.t, f.code) for f in res.faults if f.event == "start"])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
