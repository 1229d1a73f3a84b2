"""The gait-cycle figure (``gait_cycle.png`` and report.html): mean ± SD per % gait cycle of the
knee angle (each foot that has one, the TG set point, the normative band), the knee torque
(N·m, and N·m/kg on the right axis) and a measured knee moment when there is one. matplotlib
is imported inside :func:`gait_cycle_png` only (the curves are :mod:`kneectl.reports.gait_cycle`).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kneectl.reports.gait_cycle import PERCENT, CycleCurves
from kneectl.reports.normative_band import NormativeBand, band_on_percent

SIDE_COLORS = {"left": "#2171b5", "right": "#cb181d"}


@dataclass(frozen=True)
class Panel:
    """One panel: a title, a y label, the curves drawn (side, curve name, legend label, dashed),
    and optionally a second y axis scale (factor, label: e.g. N·m -> N·m/kg)."""

    title: str
    ylabel: str
    curves: Sequence[tuple[str, str, str, bool]]
    band: bool = False
    right_axis: tuple[float, str] | None = None
    note: str = ""


def gait_cycle_png(sets: Sequence[CycleCurves], panels: Sequence[Panel],
                   band: NormativeBand | None = None, title: str = "") -> bytes:
    """The figure (PNG bytes): one panel per :class:`Panel`, each curve its mean (line) ± SD
    (shaded) over the kept strides of its side; the normative band in grey where asked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_side = {s.side: s for s in sets}
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        if panel.band and band is not None:
            m, sd = band_on_percent(band, PERCENT)
            ax.fill_between(PERCENT, m - sd, m + sd, color="0.6", alpha=0.35, lw=0,
                            label=f"normative ± SD ({band.label}"
                                  + (f", n={band.n_strides}" if band.n_strides else "") + ")")
            ax.plot(PERCENT, m, color="0.45", lw=1.0)
        for side, name, label, dashed in panel.curves:
            cs = by_side.get(side)
            if cs is None or name not in cs.cycles or cs.n_kept == 0:
                continue
            m, sd = cs.mean_sd(name)
            color = "k" if dashed else SIDE_COLORS.get(side, "k")
            if np.isfinite(sd).all():
                ax.fill_between(PERCENT, m - sd, m + sd, color=color, alpha=0.12 if dashed
                                else 0.22, lw=0)
            ax.plot(PERCENT, m, color=color, lw=1.2 if dashed else 1.6,
                    ls="--" if dashed else "-", label=f"{label} (n={cs.n_kept})")
        for cs in sets:  # the mean toe-off of each side with curves
            to = cs.toe_off_percent[np.isfinite(cs.toe_off_percent)]
            if to.size and any(s == cs.side for s, *_ in panel.curves):
                ax.axvline(float(np.mean(to)), color=SIDE_COLORS.get(cs.side, "k"), lw=0.8,
                           ls=":")
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.set_xlim(0, 100)
        ax.set_xlabel("% gait cycle (heel strike to heel strike)")
        ax.set_ylabel(panel.ylabel)
        ax.set_title(panel.title, fontsize=9, loc="left")
        if panel.right_axis is not None:
            k, lab = panel.right_axis
            sec = ax.secondary_yaxis("right", functions=(lambda y, k=k: y * k,
                                                         lambda y, k=k: y / k))
            sec.set_ylabel(lab)
        if panel.note:
            ax.text(0.5, 0.5, panel.note, transform=ax.transAxes, ha="center", va="center",
                    fontsize=8, color="0.35", wrap=True)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left", frameon=False)
    if title:
        fig.suptitle(title, fontsize=9, x=0.01, ha="left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def gait_cycle_figure(sets: Sequence[CycleCurves], band: NormativeBand | None,
                      body_mass_kg: float | None = None, missing: Sequence[str] = (),
                      title: str = "", note: str = "") -> tuple[bytes, str]:
    """The gait-cycle figure of whatever ``sets`` carry (curves named ``knee``, ``set point``,
    ``torque``, ``moment``; one set per side) and its caption: the stride rule, strides kept
    and dropped per side, the band's sources and credit, ``note`` (e.g. where the moment
    comes from) and what is ``missing``."""
    from kneectl.reports.gait_cycle import MAX_STRIDE_S, MIN_STRIDE_S, REL_STRIDE_RANGE

    def has(name: str) -> list[CycleCurves]:
        return [s for s in sets if name in s.cycles]

    per_kg = (1.0 / body_mass_kg, "N·m/kg") if body_mass_kg else None
    angle = [(s.side, "knee", f"{s.side} knee", False) for s in has("knee")]
    angle += [(s.side, "set point", f"{s.side} TG set point", True) for s in has("set point")]
    panels = [Panel("Knee flexion", "knee flexion (deg)", angle, band=True)]
    if has("torque"):
        panels.append(Panel("Knee torque (commanded, flexion +)", "knee torque (N·m)",
                            [(s.side, "torque", f"{s.side} knee torque", False)
                             for s in has("torque")], right_axis=per_kg))
    if has("moment"):
        panels.append(Panel("Knee moment (load cell)", "knee moment (N·m)",
                            [(s.side, "moment", f"{s.side} knee moment", False)
                             for s in has("moment")], right_axis=per_kg))
    elif has("torque"):
        panels.append(Panel("Knee moment (load cell)", "knee moment (N·m)", [],
                            note="no measured knee moment\n(no load cell in this input)"))
    png = gait_cycle_png(sets, panels, band, title)
    parts = []
    for s in sets:
        dropped = ", ".join(f"{v} {k}" for k, v in s.dropped.items() if v) or "none"
        stride = (f", stride {np.mean(s.stride_s):.3f} ± "
                  f"{np.std(s.stride_s, ddof=1) if s.n_kept > 1 else 0.0:.3f} s"
                  if s.n_kept else "")
        to = s.toe_off_percent[np.isfinite(s.toe_off_percent)]
        toe = f", toe-off at {np.mean(to):.1f} % (dotted line)" if to.size else ""
        parts.append(f"{s.side} side: {s.n_kept} of {s.n_strides} strides kept "
                     f"(dropped: {dropped}){stride}{toe}.")
    rule = (f"Strides from one heel strike to the next of the same foot, each on 0-100 % (101 "
            f"points, linear interpolation); kept when {MIN_STRIDE_S:g}-{MAX_STRIDE_S:g} s long, "
            f"within {REL_STRIDE_RANGE[0]:g}-{REL_STRIDE_RANGE[1]:g} x their median, never in "
            "the safe state and finite throughout. Lines: mean; shading: ± 1 SD over the "
            "strides.")
    if per_kg is not None:
        rule += f" Right axes: per kg of the body mass ({body_mass_kg:g} kg)."
    if band is not None:
        src = "; ".join(f"{b.name} ({b.population}; {b.n_strides} strides, {b.n_subjects} "
                        f"subjects; {b.licence}; credit: {b.credit})" for b in band.sources)
        rule += (f" Grey: normative {band.variable} mean ± SD ({band.units}), {band.label}"
                 + (f", {band.n_strides} strides of {band.n_subjects} subjects"
                    if band.n_strides and band.n_subjects else "")
                 + (f": {src}" if src else "") + ".")
    else:
        rule += " No normative band."
    miss = (" Not drawn: " + "; ".join(missing) + ".") if missing else ""
    return png, " ".join([rule, *parts, *([note] if note else [])]) + miss
