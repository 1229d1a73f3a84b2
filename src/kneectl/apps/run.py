"""``kneectl run``'s files: the tracking figures in ``summary.json`` and ``loop.png``.

The run (:func:`kneectl.evaluation.closed_loop.run_closed_loop`) writes the log,
``faults.jsonl`` and ``run.json`` itself (the runtime's); this adds what is drawn from it.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from kneectl._extras import have
from kneectl._io import atomic_write_bytes
from kneectl.evaluation.closed_loop import LoopResult

__all__ = ["FIGURES", "write_run"]

FIGURES = ("loop.png", "report.html")  # drawn with matplotlib (kneectl[plots])


def write_run(res: LoopResult, summary: dict[str, Any], out: Path,
              window: tuple[float, float] | None = None) -> list[Path]:
    """Add the tracking figures to ``out/summary.json``, draw ``out/loop.png`` and write the
    gait report ``out/report.html`` (zoom ``window`` in s; the log, ``faults.jsonl`` and
    ``run.json`` are the runtime's). Without matplotlib (``kneectl[plots]``) the figures are
    not drawn: ``summary.json`` only (:data:`FIGURES` are then missing from the list)."""
    written = [out / "loop.parquet", out / "faults.jsonl", out / "run.json"]
    atomic_write_bytes(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    written.append(out / "summary.json")
    if not have("matplotlib"):
        return written
    from kneectl.apps.run_report import run_report_html

    atomic_write_bytes(out / "loop.png", _plot(res))
    written.append(out / "loop.png")
    offset = float(res.t[0]) if res.t.size else 0.0
    atomic_write_bytes(out / "report.html", run_report_html(out, window, offset))
    written.append(out / "report.html")
    return written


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
        axes[0].axvline(f.t, color="r")
        axes[0].text(f.t, axes[0].get_ylim()[1] * 0.9, f" {f.code}", color="r", fontsize=8)
    axes[0].set_ylabel("knee flexion (deg)")
    axes[0].legend(fontsize=8, loc="upper right")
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
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
