"""The fixed-rate control loop: read the device, step the controller, write the device.

::

    every period i (1 kHz by default):        t_i = t_0 + i / rate
        [realtime: sleep until t_i - spin_s, then spin until t_i]
        frame = device.read()
        command = controller.step(frame)      # PRM -> TG -> REG -> supervisor
        device.write(command)
        log.record(frame, command, timing)

``realtime`` paces the loop on the wall clock the way opensourceleg's ``SoftRealtimeLoop``
does (sleep, then busy-wait for the last ``spin_s``; the schedule is absolute, so lateness
does not accumulate as drift); ``fast`` (realtime off) runs the periods back to back - the
controller and a simulated device see the same frames, so the decisions are identical.

Every period's **compute time** (read + step + write + log) and **lateness** (how late it
started against its schedule) are measured. A **deadline miss** is a period whose command went
out after the next period was due (lateness + compute > period; realtime only; counted and
logged). The response time (lateness + compute: from when the period was due to when its
command went out) goes to the supervisor at the next period (``Controller.compute_s``), whose
``loop_overrun`` rule (``data/safety.toml``: more than ``overrun_budget`` periods above
``max_step_s`` within ``overrun_window_s``) brakes the knee - a loop starved by the operating
system is as late as a slow one; it is logged
(``supervised_compute_s``), so a replay gives the supervisor the same times.

The loop stops at the end of the duration (``duration``), when the device has no more frames
(``end_of_input``), when a simulated plant diverges (``plant_diverged``), or when
:class:`StopRequest` is set (the session's SIGINT/SIGTERM handlers).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from kneectl.devices.device import Command, Device, SensorFrame
from kneectl.errors import PlantDivergedError, Terminated
from kneectl.runtime.config import LoopConfig
from kneectl.runtime.controller import Controller
from kneectl.runtime.log import RunLog

_HIST_BINS = 20000  # lateness histogram: 1 us bins up to 20 ms (the last bin holds the rest)


@dataclass
class StopRequest:
    """Set ``reason`` (e.g. ``"SIGINT"``) to stop the loop after the current period."""

    reason: str = ""

    def raise_as_signal(self) -> None:
        """Raise what the signal in ``reason`` ends a command with: ``KeyboardInterrupt``
        for a SIGINT, :class:`~kneectl.errors.Terminated` for a SIGTERM."""
        raise Terminated() if self.reason == "SIGTERM" else KeyboardInterrupt()


@dataclass
class LoopStats:
    """What the loop measured (see the module docstring)."""

    rate_hz: float
    realtime: bool
    frames: int = 0
    deadline_misses: int = 0
    stop_detail: str = ""
    worst_late_us: float = 0.0
    worst_compute_us: float = 0.0
    wall_s: float = 0.0
    safe_periods: int = 0
    stop_reason: str = ""
    late_hist: np.ndarray = field(default_factory=lambda: np.zeros(_HIST_BINS, np.int64))
    compute_hist: np.ndarray = field(default_factory=lambda: np.zeros(_HIST_BINS, np.int64))

    @staticmethod
    def _pct(hist: np.ndarray, q: float) -> float:
        n = int(hist.sum())
        if n == 0:
            return math.nan
        return float(np.searchsorted(np.cumsum(hist), q / 100.0 * n))

    def late_us(self, q: float) -> float:
        """Percentile ``q`` of the lateness (us, 1 us resolution)."""
        return self._pct(self.late_hist, q)

    def compute_us(self, q: float) -> float:
        return self._pct(self.compute_hist, q)


def run_loop(controller: Controller, device: Device, n_periods: int | None,
             realtime: bool, cfg: LoopConfig, log: RunLog | None = None,
             stop: StopRequest | None = None,
             status: Callable[[SensorFrame, Command, LoopStats], None] | None = None,
             status_every: int = 100,
             compute_feed: Sequence[float] | None = None,
             stats: LoopStats | None = None) -> LoopStats:
    """Run the loop on a started device (see the module docstring).

    ``n_periods``: how many periods (None: until the device ends or a stop). ``status`` is
    called every ``status_every`` periods. ``compute_feed`` (replay): the compute time to give
    the supervisor at each period instead of the measured one. ``stats`` (optional) is filled
    in place, so that a caller has it even when a layer raises.
    """
    rate = controller.control_rate_hz
    period = 1.0 / rate
    stats = stats if stats is not None else LoopStats(rate, realtime)
    stop = stop or StopRequest()
    spin = cfg.spin_s
    clock = time.perf_counter
    sleep = time.sleep
    late_hist = stats.late_hist
    comp_hist = stats.compute_hist
    last_bin = _HIST_BINS - 1
    # what exists now (modules, tables, configuration) is never garbage: keep the collector's
    # full passes, which would walk it all, out of the control periods
    record = log.record if log is not None else None
    gc.collect()
    gc.freeze()
    t0 = clock()
    i = 0
    n = n_periods if n_periods is not None else -1
    try:
        while i != n and not stop.reason:
            due = t0 + i * period
            if realtime:
                wait = due - clock()
                if wait > spin:
                    sleep(wait - spin)
                while clock() < due:
                    pass
            start = clock()
            late = start - due if realtime else 0.0
            try:
                frame = device.read()
            except EOFError:
                stats.stop_reason = "end_of_input"
                break
            if compute_feed is not None:
                controller.compute_s = compute_feed[i]
            supervised = controller.compute_s
            try:
                cmd = controller.step(frame)
                device.write(cmd)
            except PlantDivergedError as exc:
                stats.stop_reason = "plant_diverged"
                stats.stop_detail = str(exc)
                break
            end = clock()
            compute = end - start
            miss = realtime and late + compute > period
            if miss:
                stats.deadline_misses += 1
            # the supervisor's overrun rule sees the previous period's response time (its
            # lateness + compute) in real time; a --fast run stays deterministic (0)
            controller.compute_s = late + compute if realtime else 0.0
            if record is not None:
                record(frame, cmd, compute, late, miss, supervised,
                       device.true_knee_angle_rad, end)
            if cmd.safe_state:
                stats.safe_periods += 1
            lu = late * 1e6
            cu = compute * 1e6
            if lu > stats.worst_late_us:
                stats.worst_late_us = lu
            if cu > stats.worst_compute_us:
                stats.worst_compute_us = cu
            late_hist[min(int(lu), last_bin)] += 1
            comp_hist[min(int(cu), last_bin)] += 1
            i += 1
            if status is not None and i % status_every == 0:
                status(frame, cmd, stats)
    finally:
        gc.unfreeze()
        stats.frames = i
        stats.wall_s = clock() - t0
        if not stats.stop_reason:
            stats.stop_reason = stop.reason or ("duration" if i == n else "error")
    return stats
