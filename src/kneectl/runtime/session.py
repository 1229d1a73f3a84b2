"""A run with its outputs: the loop, the log, and a summary whatever stops it.

:func:`run_session` clears the previous run's outputs from the directory (every file a run or a
recognition may write: :data:`kneectl._io.RUN_FOLDER_OUTPUTS`), writes ``run.json``
(the controller's manifest), runs :func:`~kneectl.runtime.loop.run_loop` with the incremental
:class:`~kneectl.runtime.log.RunLog`, and on every stop - the end, SIGINT, SIGTERM, an exception
in any layer - closes the log (``loop.parquet`` holds every period up to the stop), and writes
``faults.jsonl`` and ``summary.json`` (``stop_reason``, ``rate_hz``, ``frames``,
``deadline_misses``, lateness, faults). SIGINT and SIGTERM stop the loop after the current
period (the knee is then left to the device's ``stop()``); an exception is re-raised after the
outputs are written.
"""

from __future__ import annotations

import json
import math
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from kneectl._io import RUN_FOLDER_OUTPUTS, atomic_write_bytes, clear_outputs, new_run_id
from kneectl.devices.device import Command, Device, SensorFrame
from kneectl.runtime.config import LoopConfig
from kneectl.runtime.controller import Controller
from kneectl.runtime.log import RunLog
from kneectl.runtime.loop import LoopStats, StopRequest, run_loop
from kneectl.sensing.thigh import SOURCE_NAMES

OUTPUTS = RUN_FOLDER_OUTPUTS  # cleared before a run writes anything (kneectl._io)


class Monitor(Protocol):
    """Something that watches a run live from its own thread (the dashboard,
    :mod:`kneectl.dashboard`): given the log, the controller and the loop's counters before
    the first period, the summary after the last output is written. It must not call into
    the loop; it reads (:meth:`RunLog.tail`, the supervisor's active codes)."""

    def attach(self, log: RunLog, controller: Controller, stats: LoopStats) -> None: ...

    def detach(self, summary: dict[str, Any]) -> None: ...


@contextmanager
def stop_on_signals(stop: StopRequest) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop.reason`` instead of killing the process (main thread); the
    first signal's name stays; one the process ignores (``SIG_IGN``) stays ignored. Nested (a
    closed loop inside ``kneectl evaluate``, which holds its own flag over the command), a
    signal sets the enclosing flags too: the loop stops at its period and the command after
    it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if not stop.reason:
            stop.reason = signal.Signals(signum).name
        up = old.get(signal.Signals(signum))  # the handler this one replaced
        if callable(up) and getattr(up, "_kneectl_stop_flag", False):
            up(signum, frame)

    handler._kneectl_stop_flag = True  # type: ignore[attr-defined]
    # a signal this process was started ignoring stays ignored (a shell's background job:
    # `kneectl ... &` is not for the terminal's Ctrl-C), as Python's own start-up leaves it
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)
           if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _num(v: float) -> float | None:
    return None if not math.isfinite(v) else round(v, 3)


def run_session(controller: Controller, device: Device, out_dir: Path,
                manifest: dict[str, Any], n_periods: int | None, realtime: bool,
                cfg: LoopConfig, status: Callable[[SensorFrame, Command, LoopStats], None]
                | None = None, compute_feed: Sequence[float] | None = None,
                extra: dict[str, Any] | None = None,
                status_every: int = 100, monitor: Monitor | None = None) -> dict[str, Any]:
    """Run ``controller`` on ``device`` into ``out_dir``; the summary (also ``summary.json``).
    The folder's earlier outputs (:data:`OUTPUTS`) are removed first; ``run.json`` and the
    summary carry the run's ``run_id`` and ``started_utc`` (:func:`kneectl._io.new_run_id`).
    ``monitor``: watches the run live (attached before the first period, detached at the
    end, whatever stops the run)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    # every file an earlier run (or recognition) may have left, before this one writes any:
    # a run stopped anywhere leaves its own files only, all carrying its run_id
    clear_outputs(out_dir, OUTPUTS)
    ident = new_run_id()
    manifest = {**ident, **{k: v for k, v in manifest.items() if k not in ident}}
    atomic_write_bytes(out_dir / "run.json", (json.dumps(manifest, indent=1) + "\n").encode())
    log = RunLog(out_dir, cfg.log_batch_rows, cfg.log_flush_s)
    stop = StopRequest()
    stats = LoopStats(controller.control_rate_hz, realtime)
    error: BaseException | None = None
    if monitor is not None:
        monitor.attach(log, controller, stats)
    # the signal handler stays until the last output is written: a SIGINT/SIGTERM while the
    # log is converted or the summary written only sets the (already decided) stop reason
    with stop_on_signals(stop):
        try:
            with device:
                run_loop(controller, device, n_periods, realtime, cfg, log, stop, status,
                         status_every, compute_feed=compute_feed, stats=stats)
        except BaseException as exc:
            error = exc
            stats.stop_reason = f"error: {type(exc).__name__}: {exc}"
        # the hazards still active at the end get a record
        controller.supervisor.close(max(stats.frames - 1, 0) / controller.control_rate_hz)
        try:
            log.close()
        except BaseException as exc:
            if error is None:
                error = exc
                stats.stop_reason = f"error: {type(exc).__name__}: {exc}"
        summary = {**ident, **summarize(controller, device, stats, extra)}
        late_signal = stop.reason if stop.reason != stats.stop_reason else ""
        if late_signal:
            # a SIGINT/SIGTERM after the loop had ended (while the log was converted): the run
            # is whole, and says so; the signal is delivered once its files are written
            summary["signal_after_loop"] = late_signal
        faults = "".join(json.dumps(f) + "\n" for f in summary["faults"])
        atomic_write_bytes(out_dir / "faults.jsonl", faults.encode())
        atomic_write_bytes(out_dir / "summary.json",
                           (json.dumps(summary, indent=2) + "\n").encode())
        if monitor is not None:
            monitor.detach(summary)
    if error is not None:
        raise error
    if stop.reason and stop.reason != stats.stop_reason:
        # a signal after the loop (while its files were written): the command ends as the
        # signal ends it (130/143, one line), not with exit 0 and its figures drawn (red
        # team: swallowed before)
        stop.raise_as_signal()
    return summary


def _shares(counts: list[int]) -> dict[str, float]:
    n = sum(counts)
    return {k: (round(c / n, 4) if n else 0.0)
            for k, c in zip(SOURCE_NAMES, counts, strict=True)}


def summarize(controller: Controller, device: Device, stats: LoopStats,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    cal = controller.calibration_
    s: dict[str, Any] = {
        "stop_reason": stats.stop_reason,
        "stop_detail": stats.stop_detail,
        "device": device.tag, "input": device.source,
        "rate_hz": stats.rate_hz, "realtime": stats.realtime,
        "frames": stats.frames, "duration_s": round(stats.frames / stats.rate_hz, 6),
        "wall_s": round(stats.wall_s, 3),
        "deadline_misses": stats.deadline_misses,
        "worst_late_us": round(stats.worst_late_us, 1),
        "late_us_p50": _num(stats.late_us(50)), "late_us_p99": _num(stats.late_us(99)),
        "worst_compute_us": round(stats.worst_compute_us, 1),
        "compute_us_p50": _num(stats.compute_us(50)),
        "compute_us_p99": _num(stats.compute_us(99)),
        "regulator": controller.regulator.name,
        "safe_state_s": round(stats.safe_periods / stats.rate_hz, 6),
        "calibration": None if cal is None else {
            "method": cal.method, "weight": cal.weight, "zero": list(cal.zero),
            "span_s": list(cal.span_s),
            "online": controller.calibrates_online,
            "done_at_s": _num(controller.calibrated_at_s),
            "engaged_at_s": _num(controller.engaged_at_s)},
        "calibration_error": controller.calibration_error_ or None,
        # where the TG's swing rule got the thigh rate from (shares of the pressure samples):
        # the gyro, the thigh angle's rate, none (the rule off)
        "thigh_rate_source": _shares(controller.thigh.counts),
        "hazards_started": sum(1 for f in controller.faults if f.event == "start"),
        "hazard_codes": sorted({f.code for f in controller.faults if f.event == "start"}),
        "faults": [f.as_dict() for f in controller.faults],
    }
    if extra:
        s.update(extra)
    return s
