"""What the dashboard shows, as messages: read live from a run's log, or from kneectl's LSL
outlet.

A feed is polled by the server (:mod:`kneectl.dashboard.server`) about 25 times a second; each
:meth:`~LogFeed.poll` returns one ``"frames"`` message (a plain dict, JSON-ready) with the rows
logged since the last poll, decimated to at most :data:`PLOT_RATE_HZ`, and the state of the
latest period:

* ``t`` (s), ``setpoint_deg`` and ``knee_deg`` (deg, flexion +), ``torque_nm`` (N·m,
  flexion +), ``load_prosthetic_bw`` and ``load_sound_bw`` (heel + MP of each foot in body
  weights, from the supervisor's zero and weight; ``None`` until the calibration exists,
  ``state.calibrated``), ``late_us`` (the period's lateness, us);
* ``state``: portion (the patent's three-letter name, ``start-up`` until the controller
  engages), phase word (hex), TG phase and cycle fraction, cadence (steps/min), the safe
  state and the supervisor's mode, the hazards active now and the codes of those started so
  far, the loop's measured rate (periods per wall-clock second over the last
  :data:`RATE_WINDOW_S`),
  lateness p99 (us) and deadline misses.

:class:`LogFeed` is a :class:`kneectl.runtime.session.Monitor`: it reads the log's block
from the server's thread (:meth:`kneectl.runtime.log.RunLog.tail`) and never calls into the
loop, so the loop pays nothing per period for it. :class:`LslFeed` reads the
``KneectlState`` outlet of a running ``kneectl run --device lsl`` (its channels,
:data:`kneectl.devices.lsl.OUTLET_CHANNELS`: no foot loads, hazards or lateness there, so those
fields are ``None``).
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any

import numpy as np

from kneectl.devices.lsl import OUTLET_CHANNELS
from kneectl.recognition.portion import Portion
from kneectl.runtime.controller import Controller
from kneectl.runtime.log import NAMES, RunLog, TailState
from kneectl.runtime.loop import LoopStats
from kneectl.runtime.safety import SAFE_MODE_LABELS

__all__ = ["PLOT_RATE_HZ", "LogFeed", "LslFeed", "decimate"]

PLOT_RATE_HZ = 100.0  # the plotted traces: at most this many points a second
RATE_WINDOW_S = 1.0  # the loop rate shown: periods per wall-clock second over this span
STREAM_STALE_S = 2.0  # an LSL stream silent this long is shown as ended
RESOLVE_SLICE_S = 0.5  # the LSL stream search, in slices (signals are handled between)
_MODES = SAFE_MODE_LABELS
_PORTIONS = {int(p): p.name for p in Portion}
_COL = {n: i for i, n in enumerate(NAMES)}


def decimate(rows: np.ndarray, rate_hz: float, plot_rate_hz: float = PLOT_RATE_HZ,
             offset: int = 0) -> tuple[np.ndarray, int]:
    """Every k-th row (k = ``rate_hz / plot_rate_hz`` rounded up, at least 1: at most
    ``plot_rate_hz`` rows a second), counting from the row index ``offset`` so that
    consecutive calls keep one stride; returns the rows and the offset for the next call."""
    k = max(1, math.ceil(rate_hz / plot_rate_hz - 1e-9))
    first = (-offset) % k
    return rows[first::k], (offset + rows.shape[0]) % k


def _num(v: float, nd: int = 3) -> float | None:
    return round(float(v), nd) if math.isfinite(v) else None


def _series(v: np.ndarray, nd: int) -> list[float | None]:
    return [None if not math.isfinite(x) else round(x, nd) for x in v.tolist()]


class LogFeed:
    """The dashboard's messages from a run's log (a :class:`~kneectl.runtime.session.Monitor`).

    Parameters
    ----------
    plot_rate_hz : float
        Points per second of the plotted traces.
    """

    source = "run"

    def __init__(self, plot_rate_hz: float = PLOT_RATE_HZ) -> None:
        self.plot_rate_hz = plot_rate_hz
        self._lock = threading.Lock()
        self._log: RunLog | None = None
        self._ctrl: Controller | None = None
        self._stats: LoopStats | None = None
        self._next = 0
        self._tail: TailState | None = None
        self._phase = 0
        self._polls: collections.deque[tuple[float, int]] = collections.deque(maxlen=256)
        self.rows_seen = 0
        self.rows_skipped = 0  # rows flushed before a poll read them (a --fast run)
        self.end: dict[str, Any] | None = None
        self.hello: dict[str, Any] = {"type": "hello", "source": self.source,
                                      "running": False}

    # -- Monitor ----------------------------------------------------------------------------
    def attach(self, log: RunLog, controller: Controller, stats: LoopStats) -> None:
        with self._lock:
            self._log, self._ctrl, self._stats = log, controller, stats
            self._next = 0
            self._tail = None
            self._phase = 0
            self._polls.clear()
            self.end = None
            self.hello = {"type": "hello", "source": self.source, "running": True,
                          "rate_hz": controller.control_rate_hz,
                          "prosthetic_side": controller.prosthetic_side,
                          "realtime": stats.realtime, "mass_kg": controller.mass_kg}

    def detach(self, summary: dict[str, Any]) -> None:
        with self._lock:
            self.end = {"type": "end", "stop_reason": summary.get("stop_reason"),
                        "frames": summary.get("frames"),
                        "safe_state_s": summary.get("safe_state_s"),
                        "hazard_codes": summary.get("hazard_codes", [])}
            self.hello = {**self.hello, "running": False}

    # -- the messages -----------------------------------------------------------------------
    def poll(self) -> dict[str, Any] | None:
        """The rows since the last poll as one ``"frames"`` message (None before the run
        starts or when nothing new was logged)."""
        with self._lock:
            log, ctrl, stats = self._log, self._ctrl, self._stats
            if log is None or ctrl is None or stats is None:
                return None
            first, rows, self._tail = log.tail(self._next, self._tail)
            if first > self._next:
                self.rows_skipped += first - self._next
                self._phase = 0
            self._next = first + rows.shape[0]
            self.rows_seen += rows.shape[0]
            if rows.shape[0] == 0:
                return None
            now = time.perf_counter()
            rate = ctrl.control_rate_hz
            # the loop's rate over the last RATE_WINDOW_S of polls (one poll's 40 ms of rows
            # jitters by a flush's worth)
            self._polls.append((now, self._next))
            while len(self._polls) > 2 and now - self._polls[0][0] > RATE_WINDOW_S:
                self._polls.popleft()
            t_a, n_a = self._polls[0]
            measured = (self._next - n_a) / (now - t_a) if now > t_a else None
            plot, self._phase = decimate(rows, rate, self.plot_rate_hz, self._phase)
            return self._message(plot, rows[-1], ctrl, stats, measured)

    def _message(self, plot: np.ndarray, last: np.ndarray, ctrl: Controller,
                 stats: LoopStats, measured_hz: float | None) -> dict[str, Any]:
        c = _COL
        sup = ctrl.supervisor
        calibrated = ctrl.calibration_ is not None
        zero, w = sup.zero, sup.inv_weight
        hc, mc = (2, 3) if ctrl.prosthetic_side == "right" else (0, 1)
        oh, om = (0, 1) if hc == 2 else (2, 3)
        p = [plot[:, c[f"pressure_{j + 1}"]] for j in range(4)]
        if calibrated:
            load_p = _series((p[hc] - zero[hc] + p[mc] - zero[mc]) * w, 3)
            load_s = _series((p[oh] - zero[oh] + p[om] - zero[om]) * w, 3)
        else:  # raw units mean nothing on a plot in body weights: none until calibrated
            load_p = load_s = [None] * plot.shape[0]
        started = sorted({f.code for f in ctrl.faults if f.event == "start"})
        engaged = bool(last[c["engaged"]])
        portion = _PORTIONS.get(int(last[c["portion_code"]]), "?") if engaged else "start-up"
        mode = int(last[c["safe_mode"]])
        return {
            "type": "frames",
            "t": _series(plot[:, c["t"]], 3),
            "setpoint_deg": _series(np.degrees(plot[:, c["setpoint_rad"]]), 2),
            "knee_deg": _series(np.degrees(plot[:, c["knee_angle_rad"]]), 2),
            "torque_nm": _series(plot[:, c["torque_nm"]], 2),
            "load_prosthetic_bw": load_p,
            "load_sound_bw": load_s,
            "late_us": _series(plot[:, c["late_us"]], 1),
            "state": {
                "t_s": _num(last[c["t"]]),
                "portion": portion,
                "phase_hex": f"{int(last[c['phase']]):010x}",
                "tg_phase": int(last[c["tg_phase"]]),
                "cycle_fraction": _num(last[c["cycle_fraction"]]),
                "cadence_steps_per_min": _num(last[c["cadence_steps_per_min"]], 1),
                "safe": bool(last[c["safe"]]),
                "safe_mode": _MODES[mode] if 0 <= mode < len(_MODES) else str(mode),
                "hazards_active": sup.active_codes,
                "hazards_started": started,
                "calibrated": calibrated,
                "loop_rate_hz": None if measured_hz is None else round(measured_hz, 1),
                "late_us_p99": _num(stats.late_us(99), 1),
                "deadline_misses": stats.deadline_misses,
                "rows_skipped": self.rows_skipped,
            },
        }


class LslFeed:
    """The dashboard's messages from kneectl's ``KneectlState`` LSL outlet (``stream``: its
    name, ``runtime.toml`` ``[lsl] outlet_stream``; ``timeout_s``: how long to look for it).
    pylsl comes with ``kneectl[lsl]``."""

    source = "lsl"

    def __init__(self, stream: str, timeout_s: float = 5.0,
                 plot_rate_hz: float = PLOT_RATE_HZ) -> None:
        from kneectl.devices.lsl import _pylsl

        lsl = _pylsl()
        found: list[Any] = []
        end = time.monotonic() + timeout_s
        while not found and time.monotonic() < end:
            # in slices: a SIGINT/SIGTERM is handled between two (liblsl's wait is not
            # interruptible)
            found = lsl.resolve_byprop("name", stream, 1,
                                       min(RESOLVE_SLICE_S, max(end - time.monotonic(), 0.01)))
        if not found:
            from kneectl.errors import InputError

            raise InputError(f"--lsl {stream}: no LSL stream of that name found in "
                             f"{timeout_s:g} s (is kneectl run --device lsl running?)")
        inlet = lsl.StreamInlet(found[0], max_buflen=10)
        info = inlet.info(timeout_s)  # the full description (a resolved one has none)
        names = []
        ch = info.desc().child("channels").child("channel")
        while not ch.empty():
            names.append(ch.child_value("label"))
            ch = ch.next_sibling()
        if tuple(names[:len(OUTLET_CHANNELS)]) != OUTLET_CHANNELS:
            from kneectl.errors import InputError

            raise InputError(f"--lsl {stream}: not a kneectl state stream (its channels: "
                             f"{', '.join(names) or 'none'})")
        self._inlet = inlet
        self._col = {n: i for i, n in enumerate(OUTLET_CHANNELS)}
        self._t0: float | None = None
        self._last_sample = time.monotonic()
        self.stream = stream
        self.plot_rate_hz = plot_rate_hz
        self.end: dict[str, Any] | None = None
        self.hello: dict[str, Any] = {"type": "hello", "source": self.source, "running": True,
                                      "stream": stream}

    def poll(self) -> dict[str, Any] | None:
        samples, stamps = self._inlet.pull_chunk(timeout=0.0)
        now = time.monotonic()
        if not samples:
            if self.end is None and now - self._last_sample > STREAM_STALE_S:
                # the run stopped (or the network went): say so rather than show it live
                self.end = {"type": "end", "frames": None, "safe_state_s": None,
                            "stop_reason": f"the stream sent nothing for {STREAM_STALE_S:g} s",
                            "hazard_codes": []}
                self.hello = {**self.hello, "running": False}
            return None
        self._last_sample = now
        if self.end is not None:  # it came back
            self.end = None
            self.hello = {**self.hello, "running": True}
        a = np.asarray(samples, dtype=float)
        ts = np.asarray(stamps, dtype=float)
        if self._t0 is None:
            self._t0 = float(ts[0])
        c = self._col
        last = a[-1]
        nan = [None] * a.shape[0]
        engaged = bool(last[c["engaged"]])
        portion = _PORTIONS.get(int(last[c["portion"]]), "?") if engaged else "start-up"
        return {
            "type": "frames",
            "t": _series(ts - self._t0, 3),
            "setpoint_deg": _series(np.degrees(a[:, c["setpoint_rad"]]), 2),
            "knee_deg": _series(np.degrees(a[:, c["knee_angle_rad"]]), 2),
            "torque_nm": _series(a[:, c["torque_nm"]], 2),
            "load_prosthetic_bw": nan, "load_sound_bw": nan, "late_us": nan,
            "state": {
                "t_s": _num(float(ts[-1] - self._t0)),
                "portion": portion,
                "phase_hex": f"{int(last[c['phase']]):010x}",
                "tg_phase": int(last[c["tg_phase"]]),
                "cycle_fraction": _num(last[c["cycle_fraction"]]),
                "cadence_steps_per_min": _num(last[c["cadence_steps_per_min"]], 1),
                "safe": bool(last[c["safe_state"]]),
                "safe_mode": "safe" if last[c["safe_state"]] else "ok",
                "hazards_active": None, "hazards_started": None, "calibrated": None,
                "loop_rate_hz": None, "late_us_p99": None, "deadline_misses": None,
                "rows_skipped": 0,
                "knee_simulated": bool(last[c["knee_simulated"]]),
            },
        }
