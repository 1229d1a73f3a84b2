"""Runtime benchmarks (``make bench``): written to out/bench.json and docs/runtime.md.

* ``controller_step_us_p50`` / ``_p99``: one control period of the controller (a new pressure
  sample every 10th period, its work in ``[control] sample_slices`` slices, REG, supervisor)
  plus its log row (``RunLog.record``), without a plant: the logged sensor frames of a
  simulated run on the bundled real recording fed back one by one (40 000 periods), the
  collector's generations frozen as ``runtime/loop.py`` does; ``REPEATS`` passes, each
  statistic the median of the per-pass ones (``*_per_repeat``: each pass's p99, with the load
  average after it); ``*_2slices``: two slices, ``*_unsplit``: a sample's work in one period;
* ``controller_step_cpu_us_p50`` / ``_p99``: the same periods timed by the thread's CPU time
  (``time.thread_time_ns``), which the machine's preemptions do not advance;
* ``lines_on_hot_path`` (``bench/hot_path.py``): the code a control period runs;
* ``osl_fsm_update_us_p50``: opensourceleg's ``StateMachine.update()`` with two states and one
  transition whose criterion is false - what a user of the Open-Source Leg pays before any
  control - measured in the opensourceleg environment (``.venv-osl``, ``make osl-test``) when
  it exists;
* ``hour_500hz_fast_s`` and the resident memory before/after: one hour of the simulated walking
  leg at 500 Hz, ``--fast`` (the recording repeated), log written;
* ``realtime_1khz_late_p99_us``: lateness p99 of a 20 s ``--realtime`` run at 1 kHz;
* ``machine_stall_*``: the machine's own stalls (a tight loop reading the clock: every gap
  longer than ``STALL_US`` is time the process did not run - a virtual machine's timer tick,
  another job), and ``constant_work_us_p50`` / ``_p99``: a constant pure-Python workload of the
  controller step's mean cost timed the same way - the p99 this machine gives any step of that
  cost, the floor under ``controller_step_us_p99``.

The machine is shared (2 cores, several jobs): timings are noisy; the load average is recorded.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench.json"
DOC = ROOT / "docs" / "runtime.md"
DOC_JSON = ROOT / "docs" / "bench_runtime.json"

FSM_SCRIPT = """
import time, statistics
from opensourceleg.control.fsm import State, StateMachine
fsm = StateMachine()
a, b = State("a"), State("b")
fsm.add_states([a, b], initial_state_name="a")
fsm.add_transition(a, b, "go", criteria=lambda **kw: False)
fsm.start()
ns = time.perf_counter_ns
d = []
for _ in range(20000):
    t0 = ns(); fsm.update(); d.append(ns() - t0)
d.sort()
print(d[len(d) // 2] / 1000.0, d[int(len(d) * 0.99)] / 1000.0)
"""


SRT_SCRIPT = """
import time
from opensourceleg.utilities.softrealtimeloop import SoftRealtimeLoop
loop = SoftRealtimeLoop(dt=0.001, report=False, maintain_original_phase=True)
late = []
t0 = None
for t in loop:
    now = time.monotonic()
    if t0 is None:
        t0 = now - t
    late.append(now - (t0 + t))
    if len(late) >= 20000:
        loop.stop()
late = sorted(late[1:])
print(late[len(late) // 2] * 1e6, late[int(len(late) * 0.99)] * 1e6, late[-1] * 1e6)
"""


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def machine() -> dict[str, Any]:
    cpu = "unknown"
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "os": f"{platform.system()} {platform.release()}",
            "load_average_1min": round(os.getloadavg()[0], 2)}


REPEATS = 5  # controller step: repeats of the whole recording; the median of their statistics


def _recorded_frames(d: Path) -> tuple[Any, list[Any]]:
    """The sensor frames of a simulated run on the bundled real recording (its log read back),
    and the device they came from."""
    from kneectl.runtime.compose import Insoles, build_controller, sim_device
    from kneectl.runtime.config import LoopConfig
    from kneectl.runtime.log import INPUT_COLUMNS, read_log
    from kneectl.runtime.replay import LogReplay
    from kneectl.runtime.session import run_session

    src = d / "sim"
    dev = sim_device(Insoles(None), "walking", 83.0, 1000.0)
    ctrl, m = build_controller(dev, 1000.0, mass_kg=83.0)
    run_session(ctrl, dev, src, m, None, False, LoopConfig())
    tab = read_log(src)
    cols = {n: tab.column(n).to_numpy() for n in INPUT_COLUMNS}
    return dev, list(LogReplay(cols, 100.0, dev.available, str(src))._frames)


def _step_times(dev: Any, frames: list[Any], d: Path, control: Any,
                clock: Any = time.perf_counter_ns) -> np.ndarray:
    """One pass over ``frames``: each period's controller step plus its log row (us), timed
    the way ``runtime/loop.py`` runs it (the collector's permanent generation frozen);
    ``clock``: the wall clock, or ``time.thread_time_ns`` for the thread's CPU time."""
    import gc

    from kneectl.runtime.compose import build_controller
    from kneectl.runtime.config import RuntimeConfig
    from kneectl.runtime.log import RunLog

    ctrl, _ = build_controller(dev, 1000.0, mass_kg=83.0, runtime=RuntimeConfig(control=control))
    d.mkdir(parents=True, exist_ok=True)
    log = RunLog(d, 1000, 0.5)
    ns = clock
    dt = np.empty(len(frames))
    step = ctrl.step
    record = log.record
    nan = float("nan")
    gc.collect()
    gc.freeze()
    try:
        for i, f in enumerate(frames):
            t0 = ns()
            cmd = step(f)
            record(f, cmd, 0.0, 0.0, False, 0.0, nan, 0.0)
            dt[i] = ns() - t0
    finally:
        gc.unfreeze()
        log.close()
    return dt / 1e3


def controller_step(split: bool = True, slices: int | None = None,
                    repeats: int = REPEATS, cpu: bool = False) -> dict[str, Any]:
    """One control step on a recorded run's frames; ``split``: the sample's work over
    ``slices`` periods (``[control] split_sample_work``, ``sample_slices``; None: the
    default) or all in one (the baseline). ``repeats`` passes over the recording; every
    statistic is the median of the per-pass ones (the per-pass p99s are kept too).
    ``cpu``: as many passes again timed by the thread's CPU time (``time.thread_time_ns``,
    which a preemption of the process does not advance; one pair of its reads costs
    ``thread_clock_pair_us_p50``, included in each figure): ``controller_step_cpu_us_*``."""
    from kneectl.runtime.config import ControlConfig

    kw: dict[str, Any] = {"split_sample_work": split}
    if slices is not None and "sample_slices" in ControlConfig.model_fields:
        kw["sample_slices"] = slices
    control = ControlConfig(**kw)
    with tempfile.TemporaryDirectory() as d:
        dev, frames = _recorded_frames(Path(d))
        new = np.zeros(len(frames), dtype=bool)
        last = -2
        for i, f in enumerate(frames):
            new[i] = f.pressure_seq != last
            last = f.pressure_seq
        passes = []
        loads = []
        fastest = np.full(len(frames), np.inf)
        for r in range(repeats):
            us = _step_times(dev, frames, Path(d) / f"log{r}", control)
            np.minimum(fastest, us, out=fastest)
            loads.append(os.getloadavg()[0])
            passes.append({"controller_step_us_mean": float(np.mean(us)),
                           "controller_step_us_p50": float(np.percentile(us, 50)),
                           "controller_step_us_p99": float(np.percentile(us, 99)),
                           "controller_step_sample_us_p50": float(np.percentile(us[new], 50)),
                           "controller_step_sample_us_p99": float(np.percentile(us[new], 99)),
                           "controller_step_between_us_p99":
                               float(np.percentile(us[~new], 99))})
    out: dict[str, Any] = {k: round(float(np.median([p[k] for p in passes])), 2)
                           for k in passes[0]}
    out["controller_step_repeats"] = repeats
    # each period's fastest pass: the work's own cost with most of the machine's preemptions
    # filtered out (a period is the same work in every pass) - for comparing versions on a
    # loaded machine, not the real-time figure
    out["controller_step_fastest_us_p99"] = round(float(np.percentile(fastest, 99)), 2)
    out["controller_step_us_p99_per_repeat"] = [round(p["controller_step_us_p99"], 2)
                                                for p in passes]
    out["controller_step_load_average_1min"] = [round(v, 2) for v in loads]
    if cpu:
        with tempfile.TemporaryDirectory() as d:
            cpu_passes = [_step_times(dev, frames, Path(d) / f"cpu{r}", control,
                                      time.thread_time_ns) for r in range(repeats)]
        for q in (50, 99):
            per = [float(np.percentile(us, q)) for us in cpu_passes]
            out[f"controller_step_cpu_us_p{q}"] = round(float(np.median(per)), 2)
        out["controller_step_cpu_us_p99_per_repeat"] = [
            round(float(np.percentile(us, 99)), 2) for us in cpu_passes]
        out["thread_clock_pair_us_p50"] = thread_clock_pair()
    return out


def thread_clock_pair(n: int = 20000) -> float:
    """The median cost (us) of two back-to-back ``time.thread_time_ns`` reads: what the
    clock itself adds to each ``controller_step_cpu_us`` figure (a system call, ~0.7 us here)."""
    tt = time.thread_time_ns
    d = np.empty(n)
    for i in range(n):
        t0 = tt()
        d[i] = tt() - t0
    return round(float(np.percentile(d, 50)) / 1e3, 2)


STALL_US = 8.0  # a gap between two clock reads longer than this is a stall (a read: ~0.3 us)


def machine_stalls(seconds: float = 2.0) -> dict[str, float]:
    """The machine's stalls: ``seconds`` of a tight loop reading ``perf_counter_ns``; every gap
    between two reads longer than :data:`STALL_US` is time this process did not run (on a
    virtual machine the host's timer tick; other jobs). Returns their rate (1/s), median and
    p99 duration (us), median interval between two (us) and the share of the time lost."""
    ns = time.perf_counter_ns
    thr = int(STALL_US * 1e3)
    starts: list[int] = []
    lengths: list[int] = []
    last = t0 = ns()
    end = t0 + int(seconds * 1e9)
    while last < end:
        now = ns()
        if now - last > thr:
            starts.append(last)
            lengths.append(now - last)
        last = now
    span = (last - t0) / 1e9
    d = np.asarray(lengths, dtype=np.float64) / 1e3
    gaps = np.diff(np.asarray(starts, dtype=np.float64)) / 1e3
    return {"machine_stall_threshold_us": STALL_US,
            "machine_stalls_per_s": round(len(d) / span, 1),
            "machine_stall_us_p50": round(float(np.median(d)), 1) if len(d) else 0.0,
            "machine_stall_us_p99": round(float(np.percentile(d, 99)), 1) if len(d) else 0.0,
            "machine_stall_interval_us_p50":
                round(float(np.median(gaps)), 1) if len(gaps) else float("inf"),
            "machine_stolen_share": round(float(d.sum() / 1e6 / span), 4)}


def _work(k: int) -> float:
    s = 0.0
    for i in range(k):
        s = s * 0.5 + i
    return s


def constant_work(mean_us: float, n: int = 40000) -> dict[str, float]:
    """A constant pure-Python workload of ``mean_us`` (its loop count scaled until the median
    of 500 calls, each timed, is ``mean_us``: a median, so that a stall during the calibration
    does not shorten the workload; the machine's speed drifts, so the mean it then had is
    reported too), timed ``n`` times as :func:`_step_times` times the controller: what the
    machine's stalls alone make of a step of that cost."""
    import gc

    ns = time.perf_counter_ns
    k = 64
    cal = np.empty(500)
    for _ in range(8):
        for j in range(cal.size):
            t0 = ns()
            _work(k)
            cal[j] = ns() - t0
        per_us = float(np.median(cal)) / 1e3
        k = max(1, int(round(k * mean_us / per_us)))
    dt = np.empty(n)
    gc.collect()
    gc.freeze()
    try:
        for i in range(n):
            t0 = ns()
            _work(k)
            dt[i] = ns() - t0
    finally:
        gc.unfreeze()
    dt /= 1e3
    return {"constant_work_us_mean": round(float(np.mean(dt)), 2),
            "constant_work_us_p50": round(float(np.percentile(dt, 50)), 2),
            "constant_work_us_p99": round(float(np.percentile(dt, 99)), 2)}


def osl_fsm() -> float | None:
    py = ROOT / ".venv-osl" / "bin" / "python"
    if not py.exists():
        return None
    r = subprocess.run([str(py), "-c", FSM_SCRIPT], capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        return None
    return float(r.stdout.split()[0])


def osl_softrealtime() -> dict[str, float | None]:
    """The same machine's baseline: opensourceleg's SoftRealtimeLoop at 1 kHz, 20 s, an empty
    body (its lateness against its own schedule)."""
    py = ROOT / ".venv-osl" / "bin" / "python"
    none: dict[str, float | None] = {"osl_softrealtime_1khz_late_p50_us": None,
                                     "osl_softrealtime_1khz_late_p99_us": None,
                                     "osl_softrealtime_1khz_worst_late_us": None}
    if not py.exists():
        return none
    r = subprocess.run([str(py), "-c", SRT_SCRIPT], capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        return none
    p50, p99, worst = (float(v) for v in r.stdout.split()[-3:])
    return {"osl_softrealtime_1khz_late_p50_us": round(p50, 1),
            "osl_softrealtime_1khz_late_p99_us": round(p99, 1),
            "osl_softrealtime_1khz_worst_late_us": round(worst, 1)}


def hour_fast() -> dict[str, float]:
    """One hour at 500 Hz, --fast. Memory: the process before the run, after its first
    simulated minute (imports, pools and buffers warmed up) and at the end of the loop (before
    the log's conversion to Parquet); the growth is the last minus the first-minute figure."""
    from kneectl.runtime.compose import Insoles, build_controller, sim_device
    from kneectl.runtime.config import LoopConfig
    from kneectl.runtime.session import run_session

    marks: dict[str, float] = {}

    def status(f: Any, c: Any, st: Any) -> None:
        if "minute" not in marks and f.t >= 60.0:
            marks["minute"] = rss_mb()
        marks["end"] = rss_mb()

    with tempfile.TemporaryDirectory() as d:
        ins = Insoles(None)
        dev = sim_device(ins, "walking", 83.0, 500.0, repeat=True)
        ctrl, m = build_controller(dev, 500.0, mass_kg=83.0)
        before = rss_mb()
        t0 = time.perf_counter()
        s = run_session(ctrl, dev, Path(d), m, 3600 * 500, False, LoopConfig(), status,
                        status_every=5000)
        wall = time.perf_counter() - t0
        after = rss_mb()
        size = (Path(d) / "loop.parquet").stat().st_size / 2**20
    return {"hour_500hz_fast_s": round(wall, 1), "hour_500hz_rss_before_mb": round(before, 1),
            "hour_500hz_rss_1min_mb": round(marks["minute"], 1),
            "hour_500hz_rss_end_mb": round(marks["end"], 1),
            "hour_500hz_rss_after_mb": round(after, 1),
            "hour_500hz_rss_growth_mb": round(marks["end"] - marks["minute"], 1),
            "hour_500hz_frames": s["frames"], "hour_500hz_hazards": s["hazard_codes"],
            "hour_500hz_log_mb": round(size, 1),
            "hour_500hz_load_average_1min": round(os.getloadavg()[0], 2)}


def realtime_1khz() -> dict[str, float]:
    from kneectl.runtime.compose import Insoles, build_controller, sim_device
    from kneectl.runtime.config import LoopConfig
    from kneectl.runtime.session import run_session

    with tempfile.TemporaryDirectory() as d:
        dev = sim_device(Insoles(None), "walking", 83.0, 1000.0)
        ctrl, m = build_controller(dev, 1000.0, mass_kg=83.0)
        s = run_session(ctrl, dev, Path(d), m, 20 * 1000, True, LoopConfig())
    return {"realtime_1khz_late_p50_us": s["late_us_p50"],
            "realtime_1khz_late_p99_us": s["late_us_p99"],
            "realtime_1khz_worst_late_us": s["worst_late_us"],
            "realtime_1khz_deadline_misses": s["deadline_misses"],
            "realtime_1khz_compute_p99_us": s["compute_us_p99"],
            "realtime_1khz_faults": s["hazard_codes"],
            "realtime_1khz_load_average_1min": round(os.getloadavg()[0], 2)}


def run_table() -> list[dict[str, Any]]:
    """`kneectl run` on the bundled sample per regulator: online calibration + simulated
    sensors (the default) against the whole-recording calibration + ideal sensors (what the
    loop did before the device interface, reproduced bit for bit for pid)."""
    from kneectl.evaluation.closed_loop import run_closed_loop
    from kneectl.runtime.compose import Insoles, calibration_of, write_calibration
    from kneectl.runtime.config import RuntimeConfig, SimSensorConfig

    ideal = RuntimeConfig(sim=SimSensorConfig(encoder_bits=0, velocity_noise_rad_s=0.0,
                                              moment_noise_nm=0.0, force_noise_n=0.0))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        cal = Path(d) / "calib.toml"
        write_calibration(calibration_of(Insoles(None)), cal)
        for reg in ("pid", "adaptive", "measured-moment", "impedance"):
            for mode, kw in (("online", {}), ("whole", {"calibration": cal, "runtime": ideal})):
                _, s = run_closed_loop(None, None, None, regulator=reg, **kw)  # type: ignore[arg-type]
                rows.append({"regulator": reg, "calibration": mode,
                             "rms_deg": s["knee_rms_error_deg"],
                             "rms_vs_tg_deg": s["knee_rms_error_vs_tg_deg"],
                             "max_deg": s["knee_max_error_deg"],
                             "saturated_s": s["knee_torque_saturated_s"],
                             "hazards": ", ".join(s["hazard_codes"]) or "-",
                             "engaged_at_s": s["calibration"]["engaged_at_s"]})
    return rows


def render(b: dict[str, Any]) -> str:
    """The benchmark section of docs/runtime.md (tests/test_docs_runtime.py keeps it in sync
    with docs/bench_runtime.json)."""
    m = b["machine"]
    fsm = b["osl_fsm_update_us_p50"]
    ratio = (f"{fsm / b['controller_step_us_p50']:.1f}x" if fsm is not None else "n/a")
    lines = [
        "<!-- bench:begin (generated by bench/bench_runtime.py from docs/bench_runtime.json; "
        "do not edit) -->",
        f"Measured on {m['cpu']}, {m['cores']} cores, {m['os']}, Python {m['python']}, "
        f"NumPy {m['numpy']}, load average {m['load_average_1min']} (a shared machine: "
        "noisy), on " + b["date"] + f"; controller step figures: the median over "
        f"{b.get('controller_step_repeats', 1)} passes of the per-pass statistic:",
        "",
        "| benchmark | value | target |",
        "|---|---|---|",
        f"| controller step p50 (PRM + TG + REG + supervisor + log row, no plant; a sample's "
        f"work in three slices) | {b['controller_step_us_p50']:.1f} us | <= 5 us |",
        f"| controller step p99 (per pass: "
        f"{' / '.join(f'{v:.1f}' for v in b.get('controller_step_us_p99_per_repeat', []))} us;"
        f" load average after each: "
        f"{' / '.join(f'{v:.1f}' for v in b.get('controller_step_load_average_1min', []))}) | "
        f"{b['controller_step_us_p99']:.1f} us | <= 20 us |",
        *([f"| ... the same periods timed by the thread's CPU time (`time.thread_time_ns`: a "
           f"preemption does not advance it; its own pair of reads, included, costs "
           f"{b['thread_clock_pair_us_p50']:.2f} us) p50 / p99 (per pass: "
           f"{' / '.join(f'{v:.1f}' for v in b['controller_step_cpu_us_p99_per_repeat'])} us)"
           f" | {b['controller_step_cpu_us_p50']:.1f} / {b['controller_step_cpu_us_p99']:.1f} us"
           " | - |"] if "controller_step_cpu_us_p99" in b else []),
        *([f"| code a control period runs (bench/hot_path.py: kneectl's functions called in "
           f"{b['hot_path_periods']} periods of steady walking, their lines without blanks, "
           f"comments and docstrings; lines that ran) | {b['functions_on_hot_path']} functions,"
           f" {b['lines_on_hot_path']} lines ({b['lines_run_on_hot_path']} ran) | "
           "<= 879 lines (30 % under the 1,256 this script counts on f98ae47, 2026-12-25) |"]
          if "lines_on_hot_path" in b else []),
        *([f"| ... the machine's floor: a constant pure-Python workload of the step's mean cost"
           f" ({b['controller_step_us_mean']:.1f} us; the workload's mean when timed "
           f"{b['constant_work_us_mean']:.1f} us) timed the same way, p50 / p99 | "
           f"{b['constant_work_us_p50']:.1f} / {b['constant_work_us_p99']:.1f} us | - |",
           f"| ... the machine's stalls (gaps over {b.get('machine_stall_threshold_us', 8.0):g}"
           f" us between two clock reads in a tight loop): rate, duration p50 / p99, interval "
           f"p50, time lost | {b['machine_stalls_per_s']:.0f} per s, "
           f"{b['machine_stall_us_p50']:.1f} / {b['machine_stall_us_p99']:.1f} us, every "
           f"{b['machine_stall_interval_us_p50']:.0f} us, "
           f"{100 * b['machine_stolen_share']:.1f} % | - |"]
          if "constant_work_us_p99" in b else []),
        f"| ... periods with a new pressure sample (its first slice; 1 in 10) p50 / p99 | "
        f"{b['controller_step_sample_us_p50']:.1f} / {b['controller_step_sample_us_p99']:.1f} us "
        "| - |",
        "| baseline: two slices (the PRM, then the TG and the set point), step p50 / p99; the "
        "sample periods p50 / p99 | " + (
            f"{b['controller_step_us_p50_2slices']:.1f} / "
            f"{b['controller_step_us_p99_2slices']:.1f} us; "
            f"{b['controller_step_sample_us_p50_2slices']:.1f} / "
            f"{b['controller_step_sample_us_p99_2slices']:.1f} us"
            if "controller_step_us_p99_2slices" in b else "not measured") + " | - |",
        "| baseline: a sample's whole work (PRM + TG) in its arrival period, step p50 / p99; "
        "the sample periods p50 / p99 | "
        f"{b['controller_step_us_p50_unsplit']:.1f} / {b['controller_step_us_p99_unsplit']:.1f}"
        f" us; {b['controller_step_sample_us_p50_unsplit']:.1f} / "
        f"{b['controller_step_sample_us_p99_unsplit']:.1f} us | - |",
        f"| ... the periods without a new sample (REG + supervisor + log row; two in nine also "
        f"the PRM's second half or the TG) p99 | "
        f"{b['controller_step_between_us_p99']:.1f} us | - |",
        "| opensourceleg `StateMachine.update()` p50 (2 states, 1 transition) | "
        + (f"{fsm:.1f} us" if fsm is not None else "not measured (no .venv-osl)")
        + f" | our whole step >= 12x faster: {ratio}; our step's p99 below a third of it: "
        + (f"{b['controller_step_us_p99']:.1f} vs {fsm / 3:.1f} us" if fsm is not None
           else "n/a") + " |",
        f"| one hour of the walking leg at 500 Hz, --fast | {b['hour_500hz_fast_s']:.0f} s "
        f"({b['hour_500hz_frames']} periods, log {b['hour_500hz_log_mb']:.0f} MB"
        + (f"; load average {b['hour_500hz_load_average_1min']}"
           if "hour_500hz_load_average_1min" in b else "") + ") | - |",
        f"| resident memory: before the run / after its first minute / at the end of the loop "
        f"/ after the log's conversion | {b['hour_500hz_rss_before_mb']:.0f} / "
        f"{b['hour_500hz_rss_1min_mb']:.0f} / {b['hour_500hz_rss_end_mb']:.0f} / "
        f"{b['hour_500hz_rss_after_mb']:.0f} MB (growth over the hour "
        f"{b['hour_500hz_rss_growth_mb']:+.1f} MB) | growth <= 10 MB |",
        f"| 20 s --realtime at 1 kHz: lateness p50 / p99 / worst | "
        f"{b['realtime_1khz_late_p50_us']} / {b['realtime_1khz_late_p99_us']} / "
        f"{b['realtime_1khz_worst_late_us']} us ({b['realtime_1khz_deadline_misses']} deadline "
        f"misses; hazards: {', '.join(b['realtime_1khz_faults']) or 'none'}"
        + (f"; load average {b['realtime_1khz_load_average_1min']}"
           if "realtime_1khz_load_average_1min" in b else "") + ") | - |",
        "| baseline: opensourceleg `SoftRealtimeLoop`, 1 kHz, empty body, 20 s: lateness p50 / "
        "p99 / worst | " + (
            f"{b['osl_softrealtime_1khz_late_p50_us']} / {b['osl_softrealtime_1khz_late_p99_us']}"
            f" / {b['osl_softrealtime_1khz_worst_late_us']} us"
            if b.get("osl_softrealtime_1khz_late_p99_us") is not None
            else "not measured (no .venv-osl)") + " | - |",
        "",
        "`kneectl run` on the bundled sample (walking leg, 83 kg), per regulator: **online** = "
        "the default (start-up calibration on the first 5 s, simulated sensors); **whole** = "
        "the whole-recording calibration (`kneectl calibrate`, `--calibration`) and ideal "
        "sensors, as the loop ran before the device interface. Tracking once per pressure "
        "sample, while the TG drives the knee; hazards: the supervisor's (docs/safety.md; "
        "`implausible_event` = a rejected TG event, control goes on):",
        "",
        "| regulator | calibration | knee RMS (deg) | vs TG angle (deg) | largest error (deg) | "
        "at the torque limit (s) | hazards | TG drives the knee from (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    if "controller_step_fastest_us_p99_unsplit" in b:
        lines.insert(lines.index("|---|---|---|") + 3, (
            "| ... each period's fastest of the passes (its own work, most of the machine's "
            "preemptions filtered out; for comparing versions, not a real-time figure) p99 | "
            f"{b['controller_step_fastest_us_p99']:.1f} us; two slices "
            f"{b['controller_step_fastest_us_p99_2slices']:.1f}, unsplit "
            f"{b['controller_step_fastest_us_p99_unsplit']:.1f} us | - |"))
    for r in b["run_table"]:
        lines.append(f"| {r['regulator']} | {r['calibration']} | {r['rms_deg']} | "
                     f"{r['rms_vs_tg_deg']} | {r['max_deg']} | {r['saturated_s']} | "
                     f"{r['hazards']} | {r['engaged_at_s']} |")
    lines.append("<!-- bench:end -->")
    return "\n".join(lines)


def write_doc(b: dict[str, Any]) -> None:
    text = DOC.read_text()
    a = text.index("<!-- bench:begin")
    z = text.index("<!-- bench:end -->") + len("<!-- bench:end -->")
    DOC.write_text(text[:a] + render(b) + text[z:])


def main() -> int:
    b: dict[str, Any] = {"machine": machine(),
                         "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    st = machine_stalls()
    b.update(st)
    print(f"machine stalls: {st}")
    cs = controller_step(cpu=True)
    b.update(cs)
    print(f"controller step: {cs} (target p50 5 us, p99 20 us)")
    cw = constant_work(cs["controller_step_us_mean"])
    b.update(cw)
    print(f"a constant workload of the step's mean cost: {cw}")
    two = controller_step(slices=2)
    b.update({f"{k}_2slices": v for k, v in two.items()})
    print(f"controller step, a sample's work in two slices: {two}")
    one = controller_step(split=False)
    b.update({f"{k}_unsplit": v for k, v in one.items()})
    print(f"controller step, a sample's work in one period: {one}")
    fsm = osl_fsm()
    b["osl_fsm_update_us_p50"] = None if fsm is None else round(fsm, 2)
    print(f"opensourceleg StateMachine.update p50: {fsm} us")
    rt = realtime_1khz()
    b.update(rt)
    srt = osl_softrealtime()
    b.update(srt)
    print(f"opensourceleg SoftRealtimeLoop, empty body, 1 kHz: {srt}")
    print(f"20 s realtime at 1 kHz: {rt}")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from hot_path import hot_path

    hp = hot_path()
    b.update({k: v for k, v in hp.items() if k != "hot_path_largest_functions"})
    print(f"hot path: {hp['functions_on_hot_path']} functions, {hp['lines_on_hot_path']} "
          f"lines ({hp['lines_run_on_hot_path']} ran)")
    b["run_table"] = run_table()
    h = hour_fast()
    b.update(h)
    print(f"one hour at 500 Hz --fast: {h}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(b, indent=1) + "\n")
    DOC_JSON.write_text(json.dumps(b, indent=1) + "\n")
    write_doc(b)
    print(f"wrote {OUT}, {DOC_JSON}, {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
