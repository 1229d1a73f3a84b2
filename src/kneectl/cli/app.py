"""``kneectl`` command line.

Every command turns bad input (usage errors, bad option values, bad files) into one line on
stderr naming the option or the file and exit status 2, never a traceback
(``KNEECTL_DEBUG=1`` shows it for developers); see :mod:`kneectl.cli._guard`.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from kneectl import __version__

app = typer.Typer(
    name="kneectl",
    help=(
        "Control system for actuated above-knee prostheses.\n\n"
        "run: the main job - the controller (PRM -> TG -> REG -> safety supervisor) on a "
        "device: by default the simulated leg driven by a real recording; replay re-runs a "
        "run's log bit for bit; calibrate saves calibration values.\n\n"
        "recognize: run the Phase Recognition Module (patent FIG. 15) on a plantar-pressure "
        "recording (PhysioNet gaitpdb .txt, WFDB .hea, kneectl CSV/Parquet, or a C3D trial "
        "of any vendor: footswitches, EVENT group or force plates) and write "
        "per-frame states, phases and portions of locomotion, heel strikes and toe-offs, a "
        "summary with cadence, and a timeline figure.\n\n"
        "trajectory / table: the Trajectory Generator and its lookup tables.\n\n"
        "study torque-limits: Popović et al. 1991's design study on the prosthesis model.\n\n"
        "validate: re-run the validation on ../shared/data and rewrite docs/validation.md.\n\n"
        "evaluate: many recordings at once (Dask), one Parquet row per recording.\n\n"
        "dashboard: the live dashboard of `run --dashboard`, attached to a running kneectl's "
        "LSL state stream."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # help texts name extras as kneectl[osl]: rich's markup would eat the brackets
    rich_markup_mode=None,
)


class Format(StrEnum):
    gaitpdb = "gaitpdb"
    wfdb = "wfdb"
    csv = "csv"
    parquet = "parquet"
    c3d = "c3d"
    pds = "pds"


class TimeUnit(StrEnum):
    s = "s"
    ms = "ms"


# the --time-unit option of the commands that read one recording
TimeUnitOption = Annotated[TimeUnit, typer.Option(
    "--time-unit", help="Unit of a CSV/Parquet frame table's t column (the schema's is s; "
                        "ms is converted).")]


class NanPolicy(StrEnum):
    error = "error"
    hold = "hold"


def parse_window(text: str) -> tuple[float, float]:
    """``START:END`` in seconds -> (start, end); a one-line error naming ``--window``."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise typer.BadParameter(f"'{text}' is not START:END in seconds (e.g. 10:18)",
                                 param_hint="'--window'") from None
    if not (np.isfinite(a) and np.isfinite(b) and b > a):
        raise typer.BadParameter(f"'{text}': need finite START < END",
                                 param_hint="'--window'")
    return a, b


def check_window(win: tuple[float, float], t: np.ndarray) -> tuple[float, float]:
    """``win`` clipped to the recording's span (a line on stderr when clipped); a one-line
    error naming ``--window`` when it lies wholly outside."""
    t0, t1 = float(t[0]), float(t[-1])
    if win[1] <= t0 or win[0] >= t1:
        raise typer.BadParameter(f"{win[0]:g}:{win[1]:g} is outside the recording "
                                 f"({t0:.2f}-{t1:.2f} s)", param_hint="'--window'")
    clipped = (max(win[0], t0), min(win[1], t1))
    if clipped != win:
        typer.echo(f"kneectl: note: --window {win[0]:g}:{win[1]:g} clipped to the recording: "
                   f"{clipped[0]:.2f}:{clipped[1]:.2f} s", err=True)
    return clipped


class Side(StrEnum):
    left = "left"
    right = "right"


class ControllerKind(StrEnum):
    kneectl = "kneectl"
    osl_fsm = "osl-fsm"


class DeviceKind(StrEnum):
    sim = "sim"
    replay = "replay"
    osl = "osl"
    lsl = "lsl"
    mujoco = "mujoco"


def _normative(path: Path | None) -> Any:
    """The ``--normative`` band, validated before any work (a one-line error naming the file
    and the field); None: the packaged one."""
    if path is None:
        return None
    from kneectl.reports.normative_band import load_band

    return load_band(path)


def _stopped(summary: dict[str, object], out: Path) -> None:
    """Exit 130/143 after a SIGINT/SIGTERM (outputs already written), with one line."""
    reason = str(summary.get("stop_reason", ""))
    if reason in ("SIGINT", "SIGTERM"):
        typer.echo(f"kneectl: stopped by {reason} after {summary['frames']} control periods; "
                   f"outputs in {out}", err=True)
        raise typer.Exit(130 if reason == "SIGINT" else 143)


@contextmanager
def _dashboard(enabled: bool, address: str | None) -> Iterator[Any]:
    """The live dashboard's feed while the block runs (None when not asked for); its
    address is printed on stdout before the run starts."""
    if not enabled:
        yield None
        return
    from kneectl.dashboard.feed import LogFeed
    from kneectl.dashboard.server import DashboardServer, parse_address

    feed = LogFeed()
    server = DashboardServer(feed, *parse_address(address)).start()
    wild = " (listening on every address: from another computer use this one's name)"
    typer.echo(f"kneectl run: dashboard at {server.url}"
               + (wild if server.host in ("0.0.0.0", "::") else ""))
    sys.stdout.flush()
    try:
        yield feed
    finally:
        server.stop(linger_s=0.3)  # open pages get the run's end


MAX_RATE_HZ = 20000.0
MAX_DURATION_S = 86400.0  # a day of logging (the longest session a board is used for)


@app.command()
def run(
    input: Annotated[Path | None, typer.Argument(
        help="Recording (sim, replay); omitted: the bundled 40 s gaitpdb sample.",
        show_default=False, dir_okay=False)] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.",
                                      writable=True, file_okay=False)] = Path("out/run"),
    device: Annotated[DeviceKind, typer.Option(
        help="sim: the simulated leg driven by the recording's insoles; replay: the recording "
             "open loop (ideal position-controlled knee); osl: the Open-Source Leg "
             "(kneectl[osl]); lsl: sensor frames from an LSL stream (kneectl[lsl]); mujoco: the "
             "OSL of myo-sim's transfemoral model in MuJoCo, the human side guided "
             "(kneectl[mujoco]; 30 s by default).")
    ] = DeviceKind.sim,
    controller: Annotated[ControllerKind, typer.Option(
        help="kneectl (PRM -> TG -> REG, the default) or osl-fsm: the OSL community's 4-state "
             "impedance FSM as MyoSuite publishes it (vendored, unmodified; --device mujoco "
             "only), on the same physics and seed.")] = ControllerKind.kneectl,
    duration: Annotated[float | None, typer.Option(
        help="Seconds to run; default: the recording's length (sim repeats it when longer); "
             "osl/lsl: until Ctrl-C.", show_default=False)] = None,
    terrain: Annotated[str | None, typer.Option(
        help="--device mujoco: what the human walks on after a level run-in: level, ramp-up, "
             "ramp-down, stairs-up, stairs-down, or course (ramp up, stairs up and down, "
             "ramp down; slope, rise, tread and lengths: data/mujoco.toml [terrain]); "
             "default level.", show_default=False)] = None,
    rate: Annotated[float | None, typer.Option(
        help="Control rate (Hz); default: data/runtime.toml's (1000).", show_default=False)
    ] = None,
    realtime: Annotated[bool | None, typer.Option(
        "--realtime/--fast", help="Pace the loop on the wall clock, or run as fast as "
        "possible (same decisions); default: fast for sim/replay, realtime for osl/lsl.",
        show_default=False)] = None,
    calibration: Annotated[Path | None, typer.Option(
        help="Calibration file from `kneectl calibrate`; default: calibrate online during "
             "the first seconds (data/runtime.toml [startup]).", show_default=False,
        dir_okay=False)] = None,
    mass: Annotated[float | None, typer.Option(
        help="Body mass (kg); default: 83 for the bundled sample (its subject's), else 70.",
        show_default=False)] = None,
    leg: Annotated[str, typer.Option(
        help="Simulated leg: 'walking' (thigh template + the recorded foot force) or 'rig' "
             "(thigh held still, unloaded knee).")] = "walking",
    regulator: Annotated[str, typer.Option(
        help="REG: pid (Eq. 23), adaptive (Eq. 24), measured-moment (Eq. 25-27) or "
             "impedance.")] = "pid",
    tg_mode: Annotated[str, typer.Option(
        "--tg-mode", help="TG equations: time, static or linear (FIG. 20-21).")] = "time",
    inject_nan_at: Annotated[float | None, typer.Option(
        help="Inject a NaN pressure sample at this time (s) to exercise the safe state.")] = None,
    inject: Annotated[list[str] | None, typer.Option(
        "--inject", help="Inject a fault, KIND@T[+DURATION][:CHANNEL] (s from the start; "
                         "repeatable; --list-faults lists the kinds).", show_default=False)
    ] = None,
    list_faults_: Annotated[bool, typer.Option(
        "--list-faults", help="Print the injectable fault kinds, one per line, and exit.")
    ] = False,
    lsl_stream: Annotated[str | None, typer.Option(
        help="osl/lsl: name of the LSL stream with the 4 pressures (default: runtime.toml "
             "[lsl]; osl without it: INPUT played on the clock).", show_default=False)] = None,
    osl_offline: Annotated[bool, typer.Option(
        help="osl: no hardware (and no opensourceleg): the adapter on stand-ins of its "
             "actuator and encoder, read from the simulated walking leg driven by the commanded "
             "torque (with --lsl-stream: the knee rig); summary.json knee_source says so.")
    ] = False,
    status: Annotated[bool | None, typer.Option(
        "--status/--no-status", help="Live status in the terminal (default: when stdout and "
        "stderr are terminals).", show_default=False)] = None,
    dashboard: Annotated[bool, typer.Option(
        "--dashboard", help="Serve a live dashboard of the run in the browser at "
        "--dashboard-address (kneectl[dashboard]): portion, phase, knee, torque, foot loads, "
        "cadence, hazards, safe state, loop rate and lateness, at 25 Hz. Implies --realtime "
        "unless --fast is given.")] = False,
    dashboard_address: Annotated[str | None, typer.Option(
        "--dashboard-address", metavar="HOST:PORT", help="Where --dashboard listens "
        "(default 127.0.0.1:8765; port 0: a free one, printed).", show_default=False)
    ] = None,
    format: Annotated[str | None, typer.Option("--format", "-f", help="Input format.")] = None,
    layout: Annotated[str | None, typer.Option(help="Sensor layout.")] = None,
    table: Annotated[Path | None, typer.Option(help="TG table (default: packaged).",
                                               dir_okay=False)] = None,
    side: Annotated[Side | None, typer.Option(
        help="Prosthetic side; default: the PRM configuration's (prm.toml: right).",
        show_default=False)] = None,
    config: Annotated[Path | None, typer.Option(
        help="PRM configuration TOML (default: the packaged prm.toml).", show_default=False,
        dir_okay=False)] = None,
    window: Annotated[str | None, typer.Option(
        "--window", help="Zoom window of report.html, START:END in s on the recording's clock "
                         "(default: the first 8 s of walking; clipped to the run).",
        show_default=False)
    ] = None,
    time_unit: TimeUnitOption = TimeUnit.s,
    nan: Annotated[NanPolicy, typer.Option(
        "--nan", help="The recording's non-finite samples (sim, replay): 'hold' (default) "
        "repeats the previous value, flags it on stderr and in summary.json; 'error' stops "
        "(strict).")] = NanPolicy.hold,
    normative: Annotated[Path | None, typer.Option(
        "--normative", help="Normative knee-flexion band of report.html's gait-cycle figure: "
        "a CSV (columns percent, mean, sd; deg) or JSON (lists percent, mean, sd); default: "
        "the packaged BMClab + biomechZoo band.", show_default=False, dir_okay=False)] = None,
) -> None:
    """The main job: the controller (PRM -> TG -> REG -> safety supervisor) on a device.

    Default: the simulated walking leg driven by the bundled real recording. Writes
    DIR/loop.parquet (one row per control period, written while it runs), DIR/faults.jsonl,
    DIR/summary.json (stop reason, rate, frames, deadline misses, lateness, faults, tracking),
    DIR/run.json (what the controller was built from; `kneectl replay DIR`), DIR/loop.png and
    DIR/report.html (the gait report: cadence, strides, stance, symmetry, portions, strikes and
    toe-offs, phase words, knee set point, angle and torque over --window, faults; the knee
    angle, torque and moment per % gait cycle against a normative band, also as
    DIR/gait_cycle.png).
    SIGINT/SIGTERM stop it with every period logged (exit 130/143). Exits 3 when the knee
    buckled or the simulation diverged (the outputs are written first).
    """
    from kneectl.cli.status import live_status
    from kneectl.runtime.faults import list_faults, parse_injection

    if list_faults_:
        for line in list_faults():
            typer.echo(line)
        return
    injections = [parse_injection(x) for x in inject or []]
    from kneectl.errors import InputError

    if terrain is not None:
        from kneectl.plant.terrain import TERRAIN_KINDS

        if terrain not in TERRAIN_KINDS:
            raise InputError(f"--terrain {terrain}: need one of {', '.join(TERRAIN_KINDS)}")
        if device != DeviceKind.mujoco:
            raise InputError(f"--terrain {terrain}: only with --device mujoco")
    if controller == ControllerKind.osl_fsm:
        if device != DeviceKind.mujoco:
            raise InputError("--controller osl-fsm: only with --device mujoco")
        given = [n for n, v in (
            ("INPUT", input), ("--inject", inject), ("--mass", mass),
            ("--calibration", calibration), ("--table", table), ("--config", config),
            ("--side", side), ("--inject-nan-at", inject_nan_at), ("--window", window),
            ("--format", format), ("--layout", layout), ("--lsl-stream", lsl_stream),
            ("--normative", normative))
            if v is not None and v != []]
        given += [n for n, on in (("--regulator", regulator != "pid"),
                                  ("--tg-mode", tg_mode != "time"), ("--leg", leg != "walking"),
                                  ("--osl-offline", osl_offline), ("--realtime", bool(realtime)),
                                  ("--nan", nan != NanPolicy.hold),
                                  ("--dashboard", dashboard)) if on]
        if given:
            raise InputError(f"--controller osl-fsm: {', '.join(given)}: kneectl's controller's "
                             "options (the FSM runs as published)")
        for name, v in (("--duration", duration), ("--rate", rate)):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InputError(f"{name}: need a positive number, got {v}")
        _check_periods(duration, rate)
        from kneectl.evaluation.mujoco_peer import run_osl_fsm

        summary = run_osl_fsm(out, 30.0 if duration is None else duration,
                              1000.0 if rate is None else rate, terrain=terrain)
        summary["pictures"] = _mujoco_pictures(out)
        (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        typer.echo(f"  wrote {out}/summary.json, truth.parquet, peer.parquet")
        _mujoco_note(summary)
        _stopped(summary, out)
        if summary["stop_reason"] == "plant_diverged":
            typer.echo(f"kneectl run: stopped: {summary['stop_detail']}", err=True)
            raise typer.Exit(3)
        if summary["body"]["buckled"]:
            typer.echo("kneectl run: the knee buckled (the simulator's knee and ground force)",
                       err=True)
            raise typer.Exit(3)
        return

    if device == DeviceKind.mujoco and realtime:
        raise InputError("--realtime: not with --device mujoco (the simulator runs on its own "
                         "clock, as fast as it can; --realtime paces hardware)")
    if lsl_stream is not None and device not in (DeviceKind.osl, DeviceKind.lsl):
        raise InputError(f"--lsl-stream '{lsl_stream}': only with --device osl or lsl")
    if osl_offline and device != DeviceKind.osl:
        raise InputError("--osl-offline: only with --device osl")
    for name, v in (("--duration", duration), ("--rate", rate)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"{name}: need a positive number, got {v}")
    _check_periods(duration, rate)
    if rate is not None and rate > MAX_RATE_HZ:
        raise InputError(f"--rate: at most {MAX_RATE_HZ:g} Hz (a prosthesis' control loop; "
                         f"data/runtime.toml's default is 1000), got {rate:g}")
    from kneectl.sensing.recording import check_body_mass

    check_body_mass(mass)
    win = parse_window(window) if window is not None else None
    if dashboard_address is not None and not dashboard:
        raise InputError("--dashboard-address: only with --dashboard")
    if dashboard and realtime is None and device != DeviceKind.mujoco:
        realtime = True  # a live view of a run paced on the clock (--fast: as it comes)
    band = _normative(normative)
    if device in (DeviceKind.osl, DeviceKind.lsl) and (side is not None or config is not None):
        raise InputError("--side/--config: only with --device sim or replay (osl/lsl use the "
                         "packaged prm.toml)")
    if device in (DeviceKind.osl, DeviceKind.lsl):
        # the hardware path does not apply these: refused rather than silently ignored (a
        # fault injection that never happens would read as a fault the supervisor missed)
        unused = [n for n, on in (
            ("--inject", bool(injections)), ("--inject-nan-at", inject_nan_at is not None),
            ("--leg", leg != "walking"), ("--window", window is not None),
            ("--nan", nan != NanPolicy.hold), ("--time-unit", time_unit != TimeUnit.s),
            ("--format", format is not None), ("--layout", layout is not None),
            ("--normative", normative is not None)) if on]
        if unused:
            raise InputError(f"--device {device.value}: {', '.join(unused)}: only with --device "
                             "sim, replay or mujoco (not applied on the hardware path)")
    from kneectl.recognition.config import load_prm_config

    prm = load_prm_config(config)
    if side is not None:
        prm = prm.model_copy(update={"prosthetic_side": side.value})

    from kneectl.cli.progress import enabled

    show = enabled() if status is None else status
    if device in (DeviceKind.osl, DeviceKind.lsl):
        from kneectl.runtime.hardware import run_hardware

        with _dashboard(dashboard, dashboard_address) as feed, live_status(show) as cb:
            summary = run_hardware(device.value, out, duration, rate,
                                   True if realtime is None else realtime, calibration, mass,
                                   regulator, tg_mode, table, cb, input, lsl_stream,
                                   osl_offline, monitor=feed)
        typer.echo(f"{summary['device']}: {summary['frames']} control periods at "
                   f"{summary['rate_hz']:g} Hz, {summary['deadline_misses']} deadline misses, "
                   f"{summary['hazards_started']} hazard(s); wrote {out}")
        _engage_note(summary)
        _mass_note(mass)
        _thigh_note(summary)
        _stopped(summary, out)
        return
    from kneectl.apps.run import FIGURES, write_run
    from kneectl.evaluation.closed_loop import run_closed_loop

    with _dashboard(dashboard, dashboard_address) as feed, live_status(show) as cb:
        res, summary = run_closed_loop(input, mass, inject_nan_at, format, layout, table, leg,
                                       regulator, tg_mode, injections, out=out,
                                       device=device.value,
                                       calibration=calibration, rate_hz=rate,
                                       duration_s=duration, realtime=bool(realtime),
                                       status=cb, prm=prm, time_unit=time_unit.value,
                                       nan_policy=nan.value, monitor=feed, terrain=terrain)
    if win is not None and res.t.size:
        win = check_window(win, res.t)
    if device == DeviceKind.mujoco:
        summary["pictures"] = _mujoco_pictures(out)
    written = write_run(res, summary, out, win, band)
    for p in written:
        typer.echo(f"  wrote {p}")
    if out / "report.html" not in written:
        from kneectl._extras import install_hint

        typer.echo(f"kneectl run: note: {', '.join(FIGURES)} not drawn: they need matplotlib "
                   f"({install_hint('matplotlib')})", err=True)
    if device == DeviceKind.mujoco:
        typer.echo(f"  wrote {out / 'truth.parquet'}")
        _mujoco_note(summary)
    rms, rms_tg = summary["knee_rms_error_deg"], summary["knee_rms_error_vs_tg_deg"]
    tracking = ("knee tracking n/a (no period in which the TG drove the knee)"
                if rms is None else
                f"knee tracking RMS {rms} deg ({rms_tg} against the TG angle before the rate "
                "limit)")
    typer.echo(f"{summary['input']}: {tracking}, "
               f"{summary['hazards_started']} hazard(s) {summary['hazard_codes']}, safe state "
               f"for {summary['safe_state_s']} s, largest knee flexion under load "
               f"{summary['knee_max_flexion_under_load_deg']} deg, "
               f"{summary['frames']} periods at {summary['rate_hz']:g} Hz, "
               f"{summary['deadline_misses']} deadline misses, "
               f"compute p50 {summary['compute_us_p50']} us")
    held = summary.get("input_nonfinite_samples") or {}
    if held.get("held"):
        typer.echo(f"{summary['input']}: warning: {held['held']} non-finite sample(s) held "
                   f"(first: {held['first']}); --nan error to stop instead", err=True)
    fl = summary.get("flexion_under_load") or {}
    if fl.get("loaded_swing_starts") or fl.get("flexed_landings"):
        w = fl["worst"][0]
        typer.echo(f"{summary['input']}: warning: {fl['loaded_swing_starts']} swing(s) started "
                   f"on a loaded foot, {fl['flexed_landings']} landing(s) on a flexed knee "
                   f"(worst: {w['kind'].replace('_', ' ')} at {w['t_s']} s, {w['knee_deg']} "
                   f"deg on {w['load_bw']} body weight; summary.json flexion_under_load)",
                   err=True)
    _engage_note(summary)
    _mass_note(mass)
    _thigh_note(summary)
    _stopped(summary, out)
    if summary["stop_reason"] == "plant_diverged":
        typer.echo(f"kneectl run: stopped: {summary['stop_detail']}", err=True)
        raise typer.Exit(3)
    if summary["buckled"]:
        typer.echo(f"kneectl run: the knee buckled ({summary['buckle_criterion']}; "
                   f"{summary['knee_max_flexion_while_flexing_under_load_deg']} deg)", err=True)
        raise typer.Exit(3)


def _check_periods(duration: float | None, rate: float | None) -> None:
    """A --duration of at least one control period (a run of none writes no log) and at
    most :data:`MAX_DURATION_S` (1e30 s had been accepted: a run that never ends)."""
    if duration is None:
        return
    if duration > MAX_DURATION_S:
        from kneectl.errors import InputError

        raise InputError(f"--duration: {duration:g} s is more than a day ({MAX_DURATION_S:g} "
                         "s); without it a recording plays once (sim, replay), hardware runs "
                         "until Ctrl-C")
    hz = rate
    if hz is None:
        from kneectl.runtime.config import load_runtime_config

        hz = load_runtime_config().loop.rate_hz
    if round(duration * hz) < 1:
        from kneectl.errors import InputError

        raise InputError(f"--duration: {duration:g} s is less than one control period "
                         f"({1.0 / hz:g} s at {hz:g} Hz)")


def _mujoco_pictures(out: Path) -> str:
    """Render a MuJoCo run's last gait cycle into ``out/frames.png``; what happened (the
    file's name, or why there are no pictures: said on stderr too)."""
    from kneectl.apps.mujoco_frames import render_strip

    snaps = out / "snapshots.npz"
    if not snaps.is_file():
        return "no pictures: the run kept no states"
    why = render_strip(snaps, out / "frames.png")
    if why is not None:
        typer.echo(f"kneectl run: note: {why}", err=True)
        return why
    typer.echo(f"  wrote {out / 'frames.png'}")
    return "frames.png"


def _mujoco_note(summary: dict[str, Any]) -> None:
    """One line of the simulated body's outcomes (summary.json has the rest)."""
    by = summary.get("strikes", {}).get("prosthetic", {})
    st = by.get("prm", by.get("stance_onsets", {}))
    typer.echo(f"mujoco: fell {summary.get('fell')}, pelvis min "
               f"{summary.get('pelvis_min_height_m')} m, {summary.get('strides')} strides, "
               f"prosthetic strikes recall {st.get('recall')} precision {st.get('precision')} "
               f"(within {summary.get('strikes', {}).get('tolerance_s')} s of the simulator's "
               "contacts)")
    tp = summary.get("terrain_portions")
    if tp and set(tp.get("truth_s", {})) - {"standing", "level"}:
        typer.echo(f"mujoco: terrain: PRM portion agrees with the simulator's on "
                   f"{tp['agreement']} of the frames (outside {tp['grace_strides']:g} stride "
                   f"after each change), longest transition delay {tp['max_delay_strides']} "
                   f"strides, {tp['false_transitions']} false transitions")
    segs = [g for g in summary.get("segments", []) if g["portion"] != "standing"]
    if len(segs) > 1:
        def part(g: dict[str, Any]) -> str:
            what = ("fell" if g["fell"] else f"{g['buckles']} buckle(s)" if g["buckles"]
                    else "completed" if g["completed"] else "not finished")
            return f"{g['portion']} {g['t_start_s']:g}-{g['t_end_s']:g} s {what}"
        typer.echo("mujoco: segments: " + "; ".join(part(g) for g in segs))


VALIDATED_BODY_MASS_KG = (51.0, 105.0)
"""The body masses of the closed loop's own-mass runs (docs/validation.md; gaitpdb's
demographics: tests/test_validation_shared.py checks them against the file)."""


def _mass_note(mass_kg: float | None) -> None:
    """Say on stderr when the body mass is outside the validated range: a heavier body loads
    the same knee (its torque limit) more; above the range walks buckled in the red-team's
    runs, below it the knee's ranges were never tried."""
    lo, hi = VALIDATED_BODY_MASS_KG
    if mass_kg is None or lo <= mass_kg <= hi:
        return
    typer.echo(f"kneectl run: note: body mass {mass_kg:g} kg is outside the {lo:g}-{hi:g} kg "
               "the closed loop was validated at (docs/validation.md): the knee's torque "
               "limit and the safety envelope were not tried at it", err=True)


def _engage_note(summary: dict[str, Any]) -> None:
    """Say on stderr when the controller never took the knee over (the start-up calibration
    did not finish or failed in the run: a trial shorter than its window, standing only, a
    dead sensor): the knee was held at its start angle throughout."""
    cal = summary.get("calibration")
    if (cal is not None and cal.get("engaged_at_s") is not None) or \
            summary.get("stop_reason") in ("SIGINT", "SIGTERM"):
        return  # engaged, or stopped by its user (who is told so)
    why = summary.get("calibration_error") or (
        "the start-up calibration had not finished" if cal is None else
        "no TG angle came close enough to the knee's for the hand-over")
    typer.echo(f"kneectl run: note: the controller never took the knee over ({why}): the "
               "knee was held at its start angle throughout; a calibration file "
               "(`kneectl calibrate`, --calibration) skips the start-up", err=True)


def _thigh_note(summary: dict[str, Any]) -> None:
    """Say on stderr when the TG's swing rule had no thigh rate for most of the run (a device
    without a thigh IMU, or one whose gyro was lost or implausible; docs/safety.md)."""
    src = summary.get("thigh_rate_source") or {}
    none = float(src.get("none", 0.0))
    from kneectl.plant.leg import KneeTestRig

    if summary["device"] == f"sim-{KneeTestRig.tag}" or none <= 0.5:
        return  # the rig's thigh is clamped: no swing to wait for
    typer.echo(f"kneectl run: note: no thigh rate for {100 * none:.0f} % of the samples: the "
               "TG's swing did not wait for the thigh's (a shuffle step can start a swing "
               "that lands flexed; docs/safety.md)", err=True)


@app.command()
def calibrate(
    input: Annotated[Path | None, typer.Argument(
        help="Recording with walking (each foot must unload for the zero values; a "
             "standing span gives the weight value); omitted: the bundled sample.",
        show_default=False, dir_okay=False)] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Calibration file (TOML).",
                                      writable=True, dir_okay=False)] = Path("out/calib.toml"),
    format: Annotated[str | None, typer.Option("--format", "-f", help="Input format.")] = None,
    layout: Annotated[str | None, typer.Option(help="Sensor layout.")] = None,
) -> None:
    """Zero and weight calibration values (patent FIG. 16/17) from a whole recording, for
    `kneectl run --calibration FILE`."""
    from kneectl.runtime.compose import Insoles, calibration_of, write_calibration

    cal = calibration_of(Insoles(input, format, layout))
    write_calibration(cal, out)
    typer.echo(f"{cal.source}: {cal.method}, weight {cal.weight:.6g}, zero "
               f"{', '.join(f'{z:.4g}' for z in cal.zero)}; wrote {out}")


@app.command()
def replay(
    run_dir: Annotated[Path, typer.Argument(help="A run's output directory (run.json + log).",
                                            file_okay=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory of the replay.",
                                      writable=True, file_okay=False)] = Path("out/replay"),
) -> None:
    """Re-run the controller of a run on its logged inputs; check that every decision
    (portion, phase, set point, command, safe state) is reproduced bit for bit."""
    from kneectl.runtime.replay import replay_run

    rep = replay_run(run_dir, out)
    typer.echo(f"{run_dir}: {rep['frames']} control periods replayed into {out}: "
               + ("every decision identical" if rep["identical"] else
                  f"{rep['mismatched_frames']} periods differ (first at t = "
                  f"{rep['first_mismatch_t']} s in {', '.join(rep['mismatched_columns'])})"
                  + (f"; the PRM's {', '.join(rep['prm_tables_changed'])} changed since the "
                     "run (kneectl/data)" if rep.get("prm_tables_changed") else
                     "; the run predates the PRM tables' hashes in run.json: they may have "
                     "changed" if rep.get("prm_tables_changed") is None else "")))
    if not rep["identical"]:
        raise typer.Exit(1)


@app.command()
def recognize(
    input: Annotated[Path | None, typer.Argument(
        help="Recording to read. Omitted: the bundled 40 s gaitpdb sample (GaCo01_01).",
        show_default=False, dir_okay=False)] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.",
                                      writable=True, file_okay=False)] = Path("out/recognize"),
    format: Annotated[Format | None, typer.Option(
        "--format", "-f", help="Input format; default: detected from the file.")] = None,
    layout: Annotated[str | None, typer.Option(
        help="Sensor layout from layouts.toml (gaitpdb, gaitndd, frames, c3d_plates, "
             "c3d_events, c3d_footswitch, pds_plates); default per format (C3D: by what the "
             "file has)."
    )] = None,
    config: Annotated[Path | None, typer.Option(
        help="PRM configuration TOML (default: the packaged prm.toml).", dir_okay=False)] = None,
    nan: Annotated[NanPolicy, typer.Option(
        "--nan", help="Non-finite samples: 'hold' (default) repeats the previous value, "
        "flags it on stderr and in summary.json; 'error' stops (strict).")
    ] = NanPolicy.hold,
    plot: Annotated[bool, typer.Option(help="Write timeline.png.")] = True,
    window: Annotated[str | None, typer.Option(
        "--window", help="Zoom window of timeline.png and report.html, START:END in s "
                         "(default: the first 8 s of walking).", show_default=False)] = None,
    time_unit: TimeUnitOption = TimeUnit.s,
    calibration: Annotated[Path | None, typer.Option(
        help="A saved calibration (`kneectl calibrate`): its zero values, for a recording "
             "that starts standing and never unloads a foot; the weight value from the "
             "recording's quiet stance, else the saved one.", show_default=False,
        dir_okay=False)] = None,
    normative: Annotated[Path | None, typer.Option(
        "--normative", help="Normative knee-flexion band of report.html's gait-cycle figure: "
        "a CSV (columns percent, mean, sd; deg) or JSON (lists percent, mean, sd); default: "
        "the packaged BMClab + biomechZoo band.", show_default=False, dir_okay=False)] = None,
) -> None:
    """Run the Phase Recognition Module on one recording.

    Writes DIR/frames.parquet (t, normalized pressures, sensor states, phase word, portion),
    DIR/events.csv (t,foot,event), DIR/summary.json (cadence in steps/min, strides, seconds per
    portion, unavailable events), DIR/timeline.png and DIR/report.html (a self-contained gait
    report: cadence over time, stride/stance/swing times with variability and symmetry, time
    per portion, heel strikes and toe-offs, the timeline; with knee angles in the input - a
    C3D's Plug-in-Gait angles, a knee_angle column - left and right knee flexion per % gait
    cycle against a normative band, also as DIR/gait_cycle.png).
    """
    from kneectl.apps.recognize import summary, write_outputs
    from kneectl.cli.progress import progress
    from kneectl.resources import sample_path
    from kneectl.runtime.recognition import run_recognition

    path = input if input is not None else sample_path()
    win = parse_window(window) if window is not None else None
    band = _normative(normative)
    saved = None
    if calibration is not None:
        from kneectl.runtime.compose import load_calibration
        saved = load_calibration(calibration)
    with progress(path.name, 4) as step:
        run = run_recognition(path, format.value if format else None, layout, config,
                              nan_policy=nan.value, progress=step, time_unit=time_unit.value,
                              saved=saved)
        if win is not None:
            win = check_window(win, run.recording.t)
        step("writing outputs")
        written = write_outputs(run, out, plot=plot, window=win, band=band)
    s = summary(run)
    if s["repaired_samples"]:
        typer.echo(f"{path}: warning: {s['repaired_samples']} non-finite sample(s) held "
                   f"(first: {s['nonfinite_samples']['first']}); --nan error to stop instead",
                   err=True)
    for w in s["warnings"]:
        typer.echo(f"{path}: warning: {w}", err=True)
    cad = s["cadence_steps_per_min"]
    typer.echo(f"{path}: {s['duration_s']:.1f} s, cadence "
               f"{'n/a' if cad is None else f'{cad:.1f}'} steps/min, "
               f"{s['strides']['left']['heel_strikes']} left / "
               f"{s['strides']['right']['heel_strikes']} right heel strikes, "
               f"calibration {s['calibration']['method']}")
    for p in written:
        typer.echo(f"  wrote {p}")


@app.command()
def validate(
    data: Annotated[Path, typer.Option(help="The shared data folder.", file_okay=False)
                    ] = Path("../shared/data"),
    out: Annotated[Path, typer.Option(help="Markdown report to write.", writable=True,
                                      dir_okay=False)] = Path("docs/validation.md"),
) -> None:
    """Validate the PRM on every fitting record of the shared data; rewrite the report."""
    from kneectl.cli.progress import progress
    from kneectl.reports.validation import SECTIONS, write_validation_report

    with progress("validating", len(SECTIONS)) as step:
        text = write_validation_report(data, out, progress=step)
    typer.echo(text.split("\n## ")[0])
    typer.echo(f"wrote {out}")


study_app = typer.Typer(help="Design studies on the prosthesis model.", no_args_is_help=True)
app.add_typer(study_app, name="study")


class StudyMethod(StrEnum):
    paper = "paper"
    paper_hold = "paper-hold"
    horizon = "horizon"
    both = "both"
    all = "all"


class PlantKind(StrEnum):
    euler = "euler"
    rk4 = "rk4"


class PlantBody(StrEnum):
    deleva = "deleva"
    table1 = "table1"


@study_app.command("torque-limits")
def torque_limits(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.",
                                      writable=True, file_okay=False)] = Path("out/torque-limits"),
    limits: Annotated[str, typer.Option(
        help="Comma-separated torque limits (N·m), the same for knee and hip.")] = (
        "35,40,45,50,55,60,65,70,75,80"),
    method: Annotated[StudyMethod, typer.Option(
        help="paper = Appendix A optimal tracking as printed; paper-hold = the same with the "
             "hold prediction; horizon = receding-horizon QP; both = paper + horizon; all.")] = (
        StudyMethod.all),
    trial: Annotated[str, typer.Option(
        help="Trial giving the desired motion and inputs: walk1, walk2 (BMClab) or gait-pig "
             "(C3D.ORG).")] = "walk2",
    plant: Annotated[PlantKind, typer.Option(
        help="rk4 = continuous model, RK4; euler = the tracker's discrete model (Eq. A4).")] = (
        PlantKind.rk4),
    body: Annotated[PlantBody, typer.Option(
        help="Body of the plant: deleva = Table 1 rescaled to de Leva's segment parameters; "
             "table1 = the tracker's own.")] = PlantBody.deleva,
    data: Annotated[Path, typer.Option(help="The shared data folder.", file_okay=False)
                    ] = Path("../shared/data"),
    doc: Annotated[Path | None, typer.Option(
        help="Also rewrite this Markdown report (docs/popovic1991.md).", writable=True,
        dir_okay=False)] = None,
) -> None:
    """Popović et al. 1991's torque-limit study: tracking, saturation and joint energy
    (Eq. 17) per limit. Writes DIR/table.csv and Fig. 3-5 analogues (PNG)."""
    from kneectl.errors import InputError
    from kneectl.evaluation.popovic import run_study
    from kneectl.reports.popovic import plot_figures, table_csv, write_popovic_doc

    try:
        lims = tuple(float(v) for v in limits.split(",") if v.strip())
    except ValueError:
        raise InputError(f"--limits: not a comma-separated list of numbers: '{limits}'") from None
    if not lims or not all(math.isfinite(v) and v > 0 for v in lims):
        raise InputError(f"--limits: need finite positive torque limits (N·m), got '{limits}'")
    methods = {StudyMethod.both: ("paper", "horizon"),
               StudyMethod.all: ("paper", "paper-hold", "horizon")}.get(method, (method.value,))
    from kneectl.cli.progress import progress

    with progress("torque-limit study", len(lims) * len(methods)) as step:
        results, motion, seconds = run_study(data, lims, methods, trial, plant=plant.value,
                                             body=body.value, progress=step)
    out.mkdir(parents=True, exist_ok=True)
    from kneectl._io import atomic_write_bytes

    atomic_write_bytes(out / "table.csv", table_csv(results).encode())
    figs = plot_figures(results, out)
    typer.echo(f"{motion.source}: {len(results)} simulations in {seconds:.2f} s")
    typer.echo(f"  wrote {out / 'table.csv'}")
    for f in figs:
        typer.echo(f"  wrote {f}")
    if doc is not None:
        with progress(f"rewriting {doc}") as step:
            step("every study variant")
            write_popovic_doc(data, doc)
        typer.echo(f"  wrote {doc}")


table_app = typer.Typer(help="Trajectory Generator lookup tables.", no_args_is_help=True)
app.add_typer(table_app, name="table")


@table_app.command("build")
def table_build(
    out: Annotated[Path, typer.Option("--out", "-o", help="Table file to write (JSON).",
                                      writable=True, dir_okay=False)],
    sources: Annotated[list[str] | None, typer.Argument(
        help="Training data: bmclab (CC BY 4.0; the shipped default), bovi and schwartz "
             "(normative curves) and c3d (gait-pig.c3d); all but bmclab state no licence: "
             "local use only.",
        show_default=False)] = None,
    data: Annotated[Path, typer.Option(help="The shared data folder.", file_okay=False)
                    ] = Path("../shared/data"),
    phases: Annotated[int, typer.Option(min=1, max=100, help="Phases per gait cycle.")] = 25,
    order: Annotated[int, typer.Option(min=0, max=9,
                                       help="Polynomial order of the time equations.")] = 3,
    static_order: Annotated[int, typer.Option(
        min=1, max=9, help="Polynomial order per pressure of the static characteristics.")] = 1,
    linear_variant: Annotated[bool, typer.Option(
        help="Add FIG. 20-21's linear fits per binary pressure code.")] = True,
    align_knee_zero: Annotated[bool, typer.Option(
        help="Shift each source's knee angles so that its late-stance extension equals the "
             "first source's (marker protocols put the knee's zero elsewhere).")] = False,
) -> None:
    """Build a lookup table by regression (patent FIG. 19) from real gait data."""
    import time

    from kneectl.apps.trajectory import build
    from kneectl.cli.progress import progress

    t0 = time.perf_counter()
    with progress("table build", 4) as step:
        table = build(data, sources or ["bmclab"], out, phases, order, static_order,
                      linear_variant, align_knee_zero, progress=step)
    typer.echo(f"wrote {out}: {len(table.entries)} entries from "
               f"{sum(len(s.cycles) for s in table.sources)} cycles in "
               f"{time.perf_counter() - t0:.2f} s")


@table_app.command("thigh")
def table_thigh(
    out: Annotated[Path, typer.Option("--out", "-o", help="Template file to write (JSON).",
                                      writable=True, dir_okay=False)],
    data: Annotated[Path, typer.Option(help="The shared data folder.", file_okay=False)
                    ] = Path("../shared/data"),
    harmonics: Annotated[int, typer.Option(min=1, max=20,
                                           help="Fourier harmonics of the fit.")] = 6,
) -> None:
    """Build the thigh template the walking-leg simulation replays (`kneectl run --leg
    walking`), from the CC BY BMClab cycles of the default table."""
    from kneectl._io import atomic_write_bytes
    from kneectl.datasets.tg_cycles import bmclab_thigh_template

    tpl = bmclab_thigh_template(data, harmonics, f"kneectl {__version__} table thigh")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, (tpl.model_dump_json(indent=1) + "\n").encode())
    typer.echo(f"wrote {out}: {len(tpl.cos_rad)} harmonics from {len(tpl.cycles)} cycles, "
               f"fit RMSE {tpl.fit_rmse_rad:.4f} rad")


@table_app.command("show")
def table_show(
    table: Annotated[Path | None, typer.Argument(
        help="Table file; default: the packaged table.", show_default=False,
        dir_okay=False)] = None,
    portion: Annotated[str | None, typer.Option(help="Portion of the entry to print.")] = None,
    phase: Annotated[int, typer.Option(help="Phase of the entry to print.")] = 0,
) -> None:
    """Summary of a table and one entry."""
    from kneectl.apps.trajectory import show
    from kneectl.resources import default_table_path
    from kneectl.trajectory.table import load_table

    typer.echo(show(load_table(table or default_table_path()), portion, phase))


class TGMode(StrEnum):
    time = "time"
    static = "static"
    linear = "linear"


@app.command()
def trajectory(
    input: Annotated[Path, typer.Argument(help="Recording (any PRM format) or C3D trial.",
                                          dir_okay=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.",
                                      writable=True, file_okay=False)] = Path("out/trajectory"),
    table: Annotated[Path | None, typer.Option(help="Table (default: the packaged one).",
                                               dir_okay=False)] = None,
    side: Annotated[Side, typer.Option(help="Prosthetic side.")] = Side.right,
    mass: Annotated[float | None, typer.Option(
        help="Body mass (kg) for moments in N·m; default: the C3D file's (PROCESSING:Bodymass) "
             "when it has one.")] = None,
    format: Annotated[str | None, typer.Option("--format", "-f", help="Input format.")] = None,
    layout: Annotated[str | None, typer.Option(help="Sensor layout (PRM inputs).")] = None,
    mode: Annotated[TGMode, typer.Option(
        help="time-dependent equations, static characteristics or the FIG. 20-21 linear "
             "variant (the last two need pressures).")] = (
        TGMode.time),
    window: Annotated[str | None, typer.Option(
        "--window", help="Zoom window of report.html, START:END in s (default: the first "
                         "8 s; clipped to the recording).", show_default=False)] = None,
    time_unit: TimeUnitOption = TimeUnit.s,
    standing: Annotated[Path | None, typer.Option(
        "--standing", help="The user's quiet-standing trial (a static C3D trial with "
                           "Plug-in-Gait knee angles, of the --side knee): the knee offset "
                           "from it moves the table's zero to the user's.",
        show_default=False, dir_okay=False)] = None,
) -> None:
    """Knee angle and moment from the Trajectory Generator, per frame.

    Writes DIR/trajectory.parquet (t in s on the input's clock, portion, phase,
    cadence_steps_per_min, knee_angle_deg, knee_moment_nm_per_kg, flags),
    DIR/trajectory.png (predicted over measured where the input has them) and DIR/report.html
    (the gait report, the knee angle and moment over --window).
    """
    from kneectl.apps.trajectory import run_trajectory, write_trajectory
    from kneectl.sensing.recording import check_body_mass

    check_body_mass(mass)
    win = parse_window(window) if window is not None else None
    from kneectl.errors import InputError

    if mode != TGMode.time and (input.suffix.lower() == ".c3d" or format == "c3d"):
        raise InputError(f"--mode {mode.value}: needs plantar pressures; a C3D trial is run on "
                         "the time-dependent equations (--mode time) from its gait events")
    standing_deg = None
    if standing is not None:
        from kneectl.datasets.tg_cycles import c3d_standing_knee_deg

        try:
            standing_deg = c3d_standing_knee_deg(standing, side.value)
        except InputError as exc:
            raise InputError(f"--standing: {exc} (needs a static C3D trial with Plug-in-Gait "
                             "knee angles)") from None
    tr = run_trajectory(input, table, side.value, format, layout, mode.value, time_unit.value,
                        standing_deg)
    if win is not None:
        win = check_window(win, tr.t)
    mass_note = f"body mass {mass:g} kg (--mass)" if mass is not None else "no body mass"
    if mass is None and (input.suffix.lower() == ".c3d" or format == "c3d"):
        from kneectl.sensing.c3d import read_c3d

        d = read_c3d(input)
        if d.body_mass_kg is not None:
            mass = d.body_mass_kg
            mass_note = f"body mass {mass:g} kg (the file's {d.body_mass_source})"
    for w in tr.warnings:
        typer.echo(f"{input}: warning: {w}", err=True)
    for p in write_trajectory(tr, out, mass, mass_note, win):
        typer.echo(f"  wrote {p}")
    typer.echo(f"{input}: {tr.note}; {mass_note}")


class EvalMode(StrEnum):
    recognize = "recognize"
    trajectory = "trajectory"
    loop = "loop"


@app.command()
def evaluate(
    paths: Annotated[list[Path], typer.Argument(
        help="Recordings, folders (searched recursively) or quoted globs ('data/**/*.c3d').",
        show_default=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.",
                                      writable=True, file_okay=False)] = Path("out/evaluate"),
    mode: Annotated[EvalMode, typer.Option(
        help="recognize: the PRM; trajectory: + the TG; loop: + the closed loop.")] = (
        EvalMode.recognize),
    workers: Annotated[int, typer.Option(
        min=0, max=256, help="Local Dask worker processes; 0 = serial in this process.")] = 2,
    scheduler: Annotated[str | None, typer.Option(
        help="Address of an existing Dask scheduler (tcp://host:8786) instead of a local "
             "cluster.", show_default=False)] = None,
    nan: Annotated[NanPolicy, typer.Option(
        "--nan", help="Non-finite samples: 'hold' repeats the previous value (as recognize), "
                      "'error' fails that file.")] = NanPolicy.hold,
    time_unit: Annotated[TimeUnit, typer.Option(
        "--time-unit", help="Unit of the CSV/Parquet frame tables' t column (the schema's is "
                            "s; ms is converted).")] = TimeUnit.s,
    mass: Annotated[float | None, typer.Option(
        help="Body mass (kg) of the loop mode's runs; default: the file's where it states "
             "one, else 70 (83 for the bundled sample).", show_default=False)] = None,
    side: Annotated[Side | None, typer.Option(
        help="Prosthetic side of the trajectory and loop modes; default: prm.toml's (right).",
        show_default=False)] = None,
    keep_going: Annotated[bool, typer.Option(
        "--keep-going", help="Exit 0 even when some recordings failed (default: exit 1 when "
                             "any row has an error).")] = False,
) -> None:
    """Many recordings at once, in parallel with Dask.

    Writes DIR/evaluation.parquet (one row per recording: format, duration, cadence, strides,
    heel strikes, toe-offs, stride/stance times and symmetry, seconds per portion, the error
    of a file that failed, ...) and DIR/summary.md. One failing file never stops the others.
    Where a file carries a reference (a gaitndd .ts, gaitpdb's total force, a C3D's EVENT
    group or plates, a frame table's L_ref_strike/R_ref_strike columns) its row has the
    PRM's heel-strike recall, precision, median |dt| and cadence error, beside a fixed-
    threshold baseline; they are printed per record and pooled per group (dataset folder /
    format, length, trial type) in summary.md. --mode loop adds the buckle, flexion-under-
    load and swing-peak columns.

    Every file skipped in a folder is named with its reason. Exits 1 when any recording
    failed (--keep-going: 0), 130 on SIGINT and 143 on SIGTERM (one line; the workers are
    stopped and nothing is written).
    """
    import time

    from kneectl.apps.evaluate import (
        evaluate as run_eval,
    )
    from kneectl.apps.evaluate import (
        scan_recordings,
        score_text,
        skip_notes,
        summary_markdown,
        write_evaluation,
    )
    from kneectl.cli.progress import progress
    from kneectl.runtime.loop import StopRequest
    from kneectl.runtime.session import stop_on_signals
    from kneectl.sensing.recording import check_body_mass

    check_body_mass(mass)
    files, skipped_files = scan_recordings(paths)
    for f, reason in skipped_files:
        typer.echo(f"  skipped {f}: {reason}")
    skipped = skip_notes(skipped_files)
    if not files:
        raise typer.BadParameter("no recordings found", param_hint="'PATHS'")
    t0 = time.perf_counter()
    # SIGINT/SIGTERM only set a flag from here to the outputs written, read where stopping is
    # clean (no KeyboardInterrupt in the middle of Dask's import and start-up or of the
    # writing); the command stops before the next file, the cluster or the outputs
    stop = StopRequest()
    with stop_on_signals(stop):
        with progress(f"evaluating ({mode.value})", len(files) + 1) as step:
            step("starting")
            rows = run_eval(files, mode.value, workers, scheduler,
                            lambda row: step(Path(str(row.get("path", ""))).name), nan.value,
                            time_unit.value, mass, None if side is None else side.value, stop)
        wall = time.perf_counter() - t0
        md = summary_markdown(rows, skipped, mode.value, wall, workers, scheduler,
                              skipped_files)
        for line in score_text(rows):
            typer.echo(line)
        for p in write_evaluation(rows, md, out):
            typer.echo(f"  wrote {p}")
    if stop.reason:  # during the writing: the outputs are complete, the status is the signal's
        stop.raise_as_signal()
    n_bad = sum(not r.get("ok") for r in rows)
    typer.echo(f"{len(rows)} recordings, {len(rows) - n_bad} ok, {n_bad} failed, "
               f"{wall:.1f} s")
    if n_bad and not keep_going:
        typer.echo(f"kneectl: error: {n_bad} of {len(rows)} recordings failed (their errors in "
                   f"{out / 'summary.md'}; --keep-going exits 0)", err=True)
        raise typer.Exit(1)


class _NoFeed:
    """The dashboard's feed until the stream is found."""

    hello: dict[str, Any] = {"type": "hello", "source": "lsl", "running": False}
    end: dict[str, Any] | None = None

    def poll(self) -> dict[str, Any] | None:
        return None


@app.command()
def dashboard(
    lsl: Annotated[str, typer.Option(
        "--lsl", help="Name of the LSL outlet of a running `kneectl run --device lsl` "
        "(runtime.toml [lsl] outlet_stream: kneectl-state).")] = "kneectl-state",
    address: Annotated[str | None, typer.Option(
        "--address", metavar="HOST:PORT", help="Where the page is served (default "
        "127.0.0.1:8765; port 0: a free one, printed).", show_default=False)] = None,
    duration: Annotated[float | None, typer.Option(
        help="Seconds to serve; default: until Ctrl-C.", show_default=False)] = None,
    timeout: Annotated[float, typer.Option(
        help="Seconds to look for the stream before giving up.")] = 5.0,
) -> None:
    """The live dashboard, attached to a running kneectl's LSL state stream.

    The page of `kneectl run --dashboard` (kneectl[dashboard], kneectl[lsl]), fed from the
    outlet of a running `kneectl run --device lsl`: portion, phase, knee, set point, torque,
    cadence and the safe state, as the outlet carries them (no foot loads, hazards or
    lateness)."""
    import time

    from kneectl.dashboard.feed import LslFeed
    from kneectl.dashboard.server import DashboardServer, parse_address
    from kneectl.errors import InputError

    for name, v in (("--duration", duration), ("--timeout", timeout)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"{name}: need a positive number, got {v}")
    host, port = parse_address(address, "--address")
    server = DashboardServer(_NoFeed(), host, port, "--address")  # the address first
    try:
        server.feed = LslFeed(lsl, timeout)
    except BaseException:
        server.stop()
        raise
    with server:
        typer.echo(f"kneectl dashboard: {lsl} at {server.url}")
        sys.stdout.flush()
        end = None if duration is None else time.monotonic() + duration
        while end is None or time.monotonic() < end:
            time.sleep(0.1)


@app.command()
def version() -> None:
    """Print the kneectl version."""
    typer.echo(__version__)


def main() -> None:
    """Console entry point: one-line errors, exit 2 on bad input, no traceback (see
    :mod:`kneectl.cli._guard`; ``KNEECTL_DEBUG=1`` shows it)."""
    from kneectl.cli._guard import exit_with, run_app

    exit_with(run_app(app))


if __name__ == "__main__":  # pragma: no cover
    main()
