"""``kneectl table`` and ``kneectl trajectory``: build, show and run the Trajectory Generator."""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kneectl import __version__
from kneectl._io import atomic_write_bytes
from kneectl.errors import InputError
from kneectl.recognition.portion import Portion
from kneectl.reports.gait import Figure, GaitSeries, clip_window, report_html, window_png
from kneectl.resources import default_table_path
from kneectl.trajectory.build import (
    TrainingCycle,
    build_table,
    mark_modelled,
    modelled_cycles,
    pooled_cycle,
)
from kneectl.trajectory.build import align_knee_zero as align_build
from kneectl.trajectory.generator import generate_batch
from kneectl.trajectory.table import (
    CompiledTable,
    Source,
    SpeedModelInfo,
    TableFile,
    flag_names,
    load_table,
    table_json,
)

SOURCES = ("bmclab", "bovi", "schwartz", "c3d", "wbds")


def table_sources(data_dir: Path, names: Sequence[str], align_knee_zero: bool = False,
                  ) -> tuple[list[TrainingCycle], list[Any]]:
    """The training cycles and source records of the named sources; with
    ``align_knee_zero`` every source's knee angles are shifted to the first source's zero
    (:func:`kneectl.trajectory.build.align_knee_zero`; offsets recorded in the sources)."""
    from kneectl.datasets.tg_cycles import (
        BMCLAB_SOURCE,
        BOVI_SOURCE,
        C3D_FILE,
        C3D_SOURCE,
        SCHWARTZ_SOURCE,
        bmclab_cycles,
        bovi_cycles,
        c3d_cycles,
        schwartz_cycles,
    )

    groups: list[list[TrainingCycle]] = []
    sources = []
    for name in names:
        if name == "bmclab":
            cs = bmclab_cycles(data_dir)
            sources.append(BMCLAB_SOURCE.model_copy(update={"cycles": [c.label for c in cs]}))
        elif name == "bovi":
            cs = bovi_cycles(data_dir)
            sources.append(BOVI_SOURCE.model_copy(update={"cycles": [c.label for c in cs]}))
        elif name == "schwartz":
            cs = schwartz_cycles(data_dir)
            sources.append(SCHWARTZ_SOURCE.model_copy(update={"cycles": [c.label for c in cs]}))
        elif name == "c3d":
            f = data_dir / C3D_FILE
            if not f.exists():
                raise InputError(f"{f}: no such file (table source 'c3d')")
            cs = c3d_cycles(f)
            sources.append(C3D_SOURCE.model_copy(update={"cycles": [c.label for c in cs]}))
        else:
            raise InputError(f"unknown table source '{name}' (known: {', '.join(SOURCES)})")
        groups.append(cs)
    cycles = [c for g in groups for c in g]
    if not cycles:
        raise InputError(f"{data_dir}: no training cycles found for {', '.join(names)}")
    if align_knee_zero and len(groups) > 1:
        try:
            cycles, offsets = align_build(groups)
        except ValueError as exc:
            raise InputError(f"{data_dir}: cannot align the knee's zero: {exc}") from None
        sources = [s.model_copy(update={"knee_offset_deg": round(o, 6)})
                   for s, o in zip(sources, offsets, strict=True)]
    return cycles, sources


def extend_with_speed_model(data_dir: Path, cycles: list[TrainingCycle],
                            model_name: str = "schwartz",
                            ) -> tuple[list[TrainingCycle], SpeedModelInfo, Source]:
    """The extended recipe (source ``wbds``): the level-walking cycles pooled into one curve at
    their mean cadence, plus that curve moved by the speed model
    (:func:`kneectl.datasets.tg_cycles.speed_model`) to WBDS's cadences in 84-126 steps/min
    outside the measured span; other portions as they are."""
    from kneectl.datasets.tg_cycles import (
        WBDS_CITATION,
        WBDS_FILE,
        load_wbds,
        speed_model,
        wbds_model_cadences,
    )

    level = [c for c in cycles if c.portion == "CTW"]
    if not level:
        raise InputError(f"{data_dir}: no level-walking cycles to extend with the speed model")
    wbds = load_wbds(data_dir)
    cads = [c.cadence_steps_per_min for c in level]
    targets = wbds_model_cadences(wbds, (min(cads), max(cads)))
    model = speed_model(data_dir, model_name, wbds.leg_length_m)
    base = pooled_cycle(level, "pooled:" + ",".join(c.label for c in level), model=model,
                        leg_length_m=wbds.leg_length_m)
    mod = modelled_cycles(base, model, targets, wbds.leg_length_m)
    info = SpeedModelInfo(
        name=f"per-point linear speed model ({model_name})", citation=model.citation,
        measured_speed_steps_per_min=base.cadence_steps_per_min,
        modelled_speeds_steps_per_min=[m.cadence_steps_per_min for m in mod],
        leg_length_m=round(wbds.leg_length_m, 6),
        description=(
            f"measured: the {len(level)} level-walking cycles "
            f"({min(cads):.1f}-{max(cads):.1f} steps/min), each moved to their mean cadence by "
            "the speed model, pooled into one curve there; modelled: "
            "that curve + the per-point slope of knee angle and moment on dimensionless "
            "cadence (cadence/60*sqrt(L/g), L = the WBDS adults' mean leg length) x the "
            "change of dimensionless cadence; cadences: WBDS speed-level means and the "
            "84-126 steps/min range's ends. See docs/trajectory.md."))
    src = Source(name=f"WBDS cadence by speed ({wbds.n_subjects} adults, 6 treadmill speeds): "
                      "the modelled cadences and the adult leg length", files=[WBDS_FILE],
                 licence="CC BY 4.0 (BMClab/datasets)", citation=WBDS_CITATION, cycles=[])
    rest = [c for c in cycles if c.portion != "CTW"]
    return [base, *mod, *rest], info, src


def build(data_dir: Path, names: Sequence[str], out: Path, n_phases: int = 25,
          order_time: int = 3, order_static: int = 1, linear_variant: bool = True,
          align_knee_zero: bool = False,
          progress: Callable[[str], None] | None = None) -> TableFile:
    """Build a table from the named sources; ``wbds`` among them extends the others by the
    speed model (:func:`extend_with_speed_model`) and marks the modelled entries
    (``progress``: called before each of the 4 steps)."""
    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)

    say("reading the training cycles")
    measured = [n for n in names if n != "wbds"]
    if not measured:
        raise InputError("table source 'wbds' extends measured sources: name one (e.g. bmclab)")
    cycles, sources = table_sources(data_dir, measured, align_knee_zero)
    info = None
    say("speed model (wbds)" if "wbds" in names else "no speed model")
    if "wbds" in names:
        cycles, info, src = extend_with_speed_model(data_dir, cycles)
        sources = [*sources, src]
    say("regression (FIG. 19)")
    try:
        from kneectl.datasets.tg_cycles import subject_of

        # with wbds the bins are the pooled curve and the speed model's curves made from it
        # (nothing independent to cross-validate); else the speed dimension by regression
        table = build_table(cycles, sources, n_phases=n_phases, order_time=order_time,
                            order_static=order_static, linear_variant=linear_variant,
                            speed_fit="bins" if info is not None else "cv",
                            group_of=lambda c: subject_of(c.label),
                            created_by=f"kneectl {__version__} table build {' '.join(names)}")
    except ValueError as exc:  # pydantic's ValidationError too: its first error, one line
        errs = getattr(exc, "errors", None)
        if callable(errs) and errs():
            e = errs()[0]
            msg = f"field '{'.'.join(str(x) for x in e['loc'])}': {e['msg']}"
        else:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{data_dir}: cannot build a table from {', '.join(names)}: {msg}"
                         ) from None
    if info is not None:
        table = mark_modelled(table, info)
    say("writing")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, table_json(table).encode())
    return table


def show(table: TableFile, portion: str | None = None, phase: int = 0) -> str:
    lines = [f"kneectl TG table v{table.version} ({table.created_by})",
             f"  phases per cycle: {table.n_phases}; time polynomial order {table.order_time}; "
             f"static order {table.order_static}; ridge {table.ridge:g}",
             f"  body-weight normalization: {table.body_weight_normalization}"]
    for k, v in table.units.items():
        lines.append(f"  unit {k}: {v}")
    for s in table.sources:
        lines.append(f"  source: {s.name} [{s.licence}] - {len(s.cycles)} cycles"
                     + (f", knee angles shifted {s.knee_offset_deg:+.2f} deg"
                        if s.knee_offset_deg else ""))
    by: dict[str, set[float]] = {}
    for e in table.entries:
        by.setdefault(e.portion, set()).add(e.speed_steps_per_min)
    modelled = {e.speed_steps_per_min for e in table.entries if e.modelled}
    for por, speeds in sorted(by.items()):
        lines.append(f"  portion {por}: speed bins "
                     + ", ".join(f"{s:.1f}" + (" (modelled)" if s in modelled else "")
                                 for s in sorted(speeds)) + " steps/min")
    if table.speed_model is not None:
        sm = table.speed_model
        lines.append(f"  speed model: {sm.name}; measured bin "
                     f"{sm.measured_speed_steps_per_min:.1f} steps/min, modelled "
                     + ", ".join(f"{s:.1f}" for s in sm.modelled_speeds_steps_per_min)
                     + f" steps/min; {sm.citation}")
    for i in table.speed_fit or []:
        sc = i.scores.get(i.chosen)
        if i.grouping == "none":
            lines.append(f"  speed fit {i.portion} {i.quantity}: {i.chosen} ({i.inner_folds} "
                         "inner folds, too few to choose: per-bin fits kept)")
            continue
        lines.append(f"  speed fit {i.portion} {i.quantity}: {i.chosen} (inner CV, "
                     f"{i.inner_folds} folds by {i.grouping}"
                     + (f"; score {sc:.4g}, constant {i.scores['constant']:.4g}"
                        if sc is not None and "constant" in i.scores else "") + ")")
    lines.append("  knee floor: " + ("none" if table.knee_floor_deg is None else
                                     f"{table.knee_floor_deg:g} deg (no angle below it is "
                                     "commanded; the user's knee offset is added after it)"))
    fb = sum(1 for e in table.entries if e.fallback)
    worst = max(table.entries, key=lambda e: e.rmse_angle_deg)
    lines.append(f"  {len(table.entries)} entries, {fb} marked fallback; worst angle fit "
                 f"{worst.rmse_angle_deg:.2f} deg ({worst.portion} phase {worst.phase} at "
                 f"{worst.speed_steps_per_min:.1f} steps/min)")
    por = portion or sorted(by)[0]
    es = [e for e in table.entries if e.portion == por and e.phase == phase]
    if not es:
        raise InputError(f"table has no entry for portion '{por}' phase {phase}")
    e = es[0]
    lines.append(f"entry {e.portion} phase {e.phase} at {e.speed_steps_per_min:.1f} steps/min "
                 f"({e.n_samples} samples from {e.n_cycles} cycles"
                 + (f"; fallback: {e.fallback}" if e.fallback else "")
                 + (f"; MODELLED: {e.modelled}" if e.modelled else "") + "):")
    lines.append("  knee angle (deg)  = " + " + ".join(
        f"{a:+.4g} tau^{i}" for i, a in enumerate(e.time.angle))
        + f"   (fit RMSE {e.rmse_angle_deg:.3f} deg)")
    lines.append("  knee moment (N·m/kg) = " + " + ".join(
        f"{a:+.4g} tau^{i}" for i, a in enumerate(e.time.moment))
        + f"   (fit RMSE {e.rmse_moment_nm_per_kg:.4f})")
    if e.by_code:
        lines.append(f"  linear variant (FIG. 20-21): {len(e.by_code)} binary pressure codes "
                     f"({', '.join(sorted(e.by_code, key=int))}), threshold "
                     f"{table.binary_threshold_bw:g} BW")
    if e.static is not None:
        lines.append("  static angle (deg) = " + f"{e.static.angle[0]:+.4g} + " + " + ".join(
            f"{a:+.4g} x{j + 1}" for j, a in enumerate(e.static.angle[1:]))
            + f"   (fit RMSE {e.static_rmse_angle_deg or 0:.3f} deg)")
    return "\n".join(lines)


@dataclass
class TrajectoryRun:
    source: str
    t: np.ndarray
    portion: np.ndarray
    cadence: np.ndarray
    out: dict[str, np.ndarray]
    measured_angle_deg: np.ndarray | None
    measured_moment_nm_per_kg: np.ndarray | None
    note: str
    # the TG's angle with the knee offset learned on the first complete stride (C3D trials)
    knee_angle_user_offset_deg: np.ndarray | None = None
    # heel strikes and toe-offs per foot (s) and where they come from (report.html)
    strikes: dict[str, np.ndarray] = field(default_factory=dict)
    toe_offs: dict[str, np.ndarray] = field(default_factory=dict)
    event_source: str = "the PRM"
    warnings: list[str] = field(default_factory=list)


def run_trajectory(path: Path, table_path: Path | None, side: str, fmt: str | None,
                   layout: str | None, mode: str = "time", time_unit: str = "s",
                   standing_knee_deg: float | None = None) -> TrajectoryRun:
    """The TG over a recording (the PRM's events) or a C3D trial (the file's events);
    ``standing_knee_deg``: the user's knee angle in quiet standing (deg, the measured knee's
    zero), whose offset from the table's standing reference
    (:func:`~kneectl.trajectory.knee_zero.offset_from_standing`) moves the table's zero to
    the user's."""
    tab_file = load_table(table_path or default_table_path())
    offset_note = ""
    if standing_knee_deg is None:
        table = CompiledTable(tab_file)
    else:
        from kneectl.trajectory.knee_zero import offset_from_standing, table_standing_reference_deg

        off = offset_from_standing(standing_knee_deg, tab_file)
        table = CompiledTable(tab_file, knee_offset_deg=off)
        offset_note = (f"; knee offset {off:+.2f} deg from the standing trial (its knee "
                       f"{standing_knee_deg:.2f} deg, the table's standing reference "
                       f"{table_standing_reference_deg(tab_file):.2f})")
    if path.suffix.lower() == ".c3d" or fmt == "c3d":
        from kneectl.datasets.c3d import read_c3d_trial, trial_events

        tr = read_c3d_trial(path, side)
        n = tr.t.size
        ev = trial_events(tr, side)
        hs, cad, offs = ev.heel_strike, ev.cadence_steps_per_min, ev.toe_off_times_s
        portion = np.full(n, int(Portion.CTW), dtype=np.int64)
        # the file's toe-offs of this foot: the user's stance/swing split, which the packaged
        # timing (user_split) reads where there are no contacts
        out = generate_batch(table, tr.rate_hz, portion, hs, cad, None, side, "time",
                             toe_off_prosthetic=ev.toe_off)
        measured_m = tr.knee_moment_nm_per_kg
        if measured_m is not None:
            # the file's moment lacks the ground reaction where the foot is off the plates
            measured_m = np.where(tr.moment_reference_valid(), measured_m, np.nan)
        note = ("no plantar pressures: time-dependent equations, gait events (strikes and "
                f"toe-offs) from the {tr.strike_source}, portion CTW; measured moment only over "
                "cycles on a force plate" + offset_note)
        user = None
        if tr.knee_angle_deg is not None:
            user, msg = _first_stride_offset(out["knee_angle_deg"], tr.knee_angle_deg, hs)
            note += "; " + msg
        return TrajectoryRun(str(path), tr.t, portion, cad, out, tr.knee_angle_deg,
                             measured_m, note, user, dict(tr.strikes), offs, tr.strike_source,
                             list(tr.data.warnings) if tr.data is not None else [])
    from kneectl.runtime.recognition import run_recognition

    run = run_recognition(path, fmt, layout, time_unit=time_unit)
    res = run.result
    cfg_side = 1 if side == "right" else 0
    out = generate_batch(table, run.recording.sampling_rate_hz, res.portion.astype(np.int64),
                         res.heel_strike[:, cfg_side], res.cadence_steps_per_min, res.f, side,
                         mode, res.contact[:, [cfg_side, 1 - cfg_side]],
                         res.f[:, 2 * cfg_side] + res.f[:, 2 * cfg_side + 1])
    (hl, hr), (tl, tr_) = run.heel_strike_times, run.toe_off_times
    from kneectl.apps.recognize import input_warnings

    return TrajectoryRun(str(path), run.recording.t, res.portion.astype(np.int64),
                         res.cadence_steps_per_min, out, None, None,
                         f"PRM on {run.recording.source_format}; {mode} equations, phase "
                         "gated by the foot's contact" + offset_note, None,
                         {"left": hl, "right": hr}, {"left": tl, "right": tr_}, "the PRM",
                         input_warnings(run.recording))


def _first_stride_offset(tg_deg: np.ndarray, measured_deg: np.ndarray, strikes: np.ndarray,
                         ) -> tuple[np.ndarray | None, str]:
    """The knee offset learned on the first complete stride (:class:`StrideOffsetLearner`),
    the TG's angle with it, and a summary: knee RMSE over the later complete strides with and
    without the offset (deg)."""
    from kneectl.trajectory.knee_zero import StrideOffsetLearner

    ln = StrideOffsetLearner(n_strides=1)
    learned_at = -1
    for k in range(tg_deg.size):
        ln.update(float(measured_deg[k]), float(tg_deg[k]), bool(strikes[k]))
        if ln.offset_deg_ == ln.offset_deg_:  # learned (no longer NaN) at this strike
            learned_at = k
            break
    if learned_at < 0:
        return None, "fewer than two heel strikes: no knee offset learned"
    off = ln.offset_deg_
    ks = np.flatnonzero(strikes)
    later = ks[ks >= learned_at]
    if later.size < 2:
        return tg_deg + off, (f"knee offset learned on the first stride {off:+.2f} deg (no later "
                              "complete stride to score)")
    sel = np.zeros(tg_deg.size, dtype=bool)
    sel[later[0]:later[-1]] = True
    ok = sel & np.isfinite(measured_deg)
    r0 = float(np.sqrt(np.mean((tg_deg[ok] - measured_deg[ok]) ** 2)))
    r1 = float(np.sqrt(np.mean((tg_deg[ok] + off - measured_deg[ok]) ** 2)))
    return tg_deg + off, (f"knee offset learned on the first stride {off:+.2f} deg; knee RMSE "
                          f"over the {later.size - 1} later complete strides {r1:.2f} deg "
                          f"({r0:.2f} without the offset)")


def write_trajectory(tr: TrajectoryRun, out_dir: Path, mass_kg: float | None,
                     mass_note: str = "", window: tuple[float, float] | None = None
                     ) -> list[Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir.mkdir(parents=True, exist_ok=True)
    names = np.array([p.name for p in Portion])
    cols: dict[str, Any] = {
        "t": tr.t, "portion": names[tr.portion], "phase": tr.out["phase"],
        "cadence_steps_per_min": tr.cadence, "knee_angle_deg": tr.out["knee_angle_deg"],
        "knee_moment_nm_per_kg": tr.out["knee_moment_nm_per_kg"],
        "flags": np.array([flag_names(int(f)) for f in tr.out["flags"]])}
    if mass_kg is not None:
        cols["knee_moment_nm"] = tr.out["knee_moment_nm_per_kg"] * mass_kg
    if tr.measured_angle_deg is not None:
        cols["measured_knee_angle_deg"] = tr.measured_angle_deg
    if tr.knee_angle_user_offset_deg is not None:
        cols["knee_angle_deg_first_stride_offset"] = tr.knee_angle_user_offset_deg
    if tr.measured_moment_nm_per_kg is not None:
        cols["measured_knee_moment_nm_per_kg"] = tr.measured_moment_nm_per_kg
    buf = io.BytesIO()
    pq.write_table(pa.table(cols), buf)
    p1 = out_dir / "trajectory.parquet"
    atomic_write_bytes(p1, buf.getvalue())
    p2 = out_dir / "trajectory.png"
    atomic_write_bytes(p2, _plot(tr))
    p3 = out_dir / "report.html"
    atomic_write_bytes(p3, trajectory_report_html(tr, mass_kg, mass_note, window))
    return [p1, p2, p3]


def _plot(tr: TrajectoryRun) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    axes[0].plot(tr.t, tr.out["knee_angle_deg"], label="TG knee angle")
    if tr.measured_angle_deg is not None:
        axes[0].plot(tr.t, tr.measured_angle_deg, "k--", label="measured")
    axes[0].set_ylabel("knee flexion (deg)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{Path(tr.source).name}: {tr.note}", fontsize=9)
    axes[1].plot(tr.t, tr.out["knee_moment_nm_per_kg"], label="TG knee moment")
    if tr.measured_moment_nm_per_kg is not None:
        axes[1].plot(tr.t, tr.measured_moment_nm_per_kg, "k--", label="measured")
    axes[1].set_ylabel("knee moment (N·m/kg, ext +)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def trajectory_series(tr: TrajectoryRun, mass_note: str) -> GaitSeries:
    """The gait of a ``kneectl trajectory`` run."""
    facts = [("input", tr.source), ("trajectory", tr.note), ("body mass", mass_note)]
    return GaitSeries(tr.source, f"kneectl trajectory ({Path(tr.source).name})", tr.t,
                      np.asarray(tr.portion, dtype=np.int64),
                      np.asarray(tr.cadence, dtype=float), tr.strikes, tr.toe_offs,
                      np.asarray(tr.out["phase"], dtype=np.int64),
                      phase_label="TG phase (of the table's phases)", facts=facts,
                      warnings=list(tr.warnings), event_source=tr.event_source)


def trajectory_report_html(tr: TrajectoryRun, mass_kg: float | None, mass_note: str,
                           window: tuple[float, float] | None = None) -> bytes:
    """``report.html`` of ``kneectl trajectory``: the gait, the TG's knee angle and moment
    over the window (measured beside them where the input has them)."""
    series = trajectory_series(tr, mass_note)
    win, _ = clip_window(window, series.t, portion=series.portion)
    traces: list[tuple[str, str, np.ndarray]] = [
        ("TG knee angle", "deg", np.asarray(tr.out["knee_angle_deg"], dtype=float))]
    if tr.measured_angle_deg is not None:
        traces.append(("measured knee angle", "deg", tr.measured_angle_deg))
    m = np.asarray(tr.out["knee_moment_nm_per_kg"], dtype=float)
    traces.append(("TG knee moment", "N·m" if mass_kg is not None else "N·m/kg",
                   m * mass_kg if mass_kg is not None else m))
    series.figures = [Figure(f"Knee angle and moment, {win[0]:.2f}-{win[1]:.2f} s",
                             window_png(series, win, traces),
                             "The TG phase on top; solid lines heel strikes, dotted toe-offs.")]
    return report_html(series, window, with_window_figure=False)

