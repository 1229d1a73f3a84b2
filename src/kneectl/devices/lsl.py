"""Lab Streaming Layer (``pip install kneectl[lsl]``, pylsl): live insoles in, the controller out.

:class:`LslInsoles` reads plantar-pressure samples from an LSL inlet (a stream of at least 4
channels: f_r1..f_r4 = left heel, left MP, right heel, right MP, raw units; further channels are
read as knee angle (rad) and knee velocity (rad/s) when present). Samples are queued as they
arrive and handed to the controller one per control period, oldest first, so that none is lost
when several arrive between two periods.

:class:`LslDevice` is a :class:`~kneectl.devices.device.Device` around it. Where the knee's
readings come from (``knee_source``, also in ``summary.json`` and on the outlet):

* ``stream``: the stream's channels 5 and 6 (a knee angle and rate measured elsewhere);
* ``simulated``: a stream of insoles alone has no knee, and none is invented: the controller
  drives a simulated knee (:class:`~kneectl.devices.sim.SimulatedKnee`, the knee test rig of
  ``--device sim --leg rig`` stepped by the commanded torque once per control period), whose
  encoder, rate, load-cell moment and delivered torque are the frame's - so every hazard of
  the supervisor stays armed and means what it means on a plant. The outlet's ``knee_angle_rad``
  is then that simulation's, flagged by its channel ``knee_simulated`` = 1 and the stream's
  ``<kneectl><knee_source>`` description.

``knee`` chooses: ``"auto"`` (the default; ``runtime.toml`` ``[lsl] knee``) the stream's knee
when it has one, else the simulated one; ``"stream"`` refuses a stream without knee channels
(a lab that must not run on a simulation by mistake); ``"simulated"`` ignores the stream's knee.
(Earlier versions reported the last set point as the knee angle: an encoder reading nothing
measured, whose set-point steps read as ``encoder_jump``.)

After each pressure sample's first control period the device pushes the controller's state on
an outlet (:data:`OUTLET_CHANNELS`, one sample per input sample, stamped with the input's LSL
time), so a lab can stream a live insole and watch the controller.

pylsl is imported when a device is built, never by the core.
"""

from __future__ import annotations

import collections
import math
import os
import time
from typing import Any

from kneectl.devices.device import NAN, Command, Device, InsoleSource, SensorFrame
from kneectl.devices.sim import SimulatedKnee
from kneectl.errors import InputError

OUTLET_CHANNELS = ("pressure_seq", "torque_nm", "setpoint_rad", "tg_angle_rad", "safe_state",
                   "portion", "phase", "tg_phase", "cycle_fraction", "cadence_steps_per_min",
                   "knee_angle_rad", "engaged", "knee_simulated")
KNEE_MODES = ("auto", "stream", "simulated")


_LSL_QUIET = "[log]\nlevel = -2\n"  # liblsl's warnings and errors, not its INFO lines


def _pylsl() -> Any:
    try:
        import pylsl
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError(f"--device lsl needs pylsl (pip install 'kneectl[lsl]'): {exc}") from None
    # liblsl prints "Loaded default config" (INFO) on stderr at its first call, which breaks
    # the one-line errors of the CLI; a lab's own lsl_api.cfg (LSLAPICFG) still rules
    if "LSLAPICFG" not in os.environ and hasattr(pylsl, "set_config_content"):
        pylsl.set_config_content(_LSL_QUIET)
    return pylsl


class LslInsoles(InsoleSource):
    """Pressure samples from the first LSL stream with ``prop`` = ``value`` (e.g. name)."""

    def __init__(self, value: str = "kneectl-insoles", prop: str = "name",
                 timeout_s: float = 10.0, max_queue: int = 4096) -> None:
        self.value, self.prop, self.timeout_s = value, prop, timeout_s
        self._q: collections.deque[tuple[tuple[float, ...], float]] = collections.deque(
            maxlen=max_queue)
        self._inlet: Any = None
        self._rate = math.nan
        self._n = 0
        self._seq = -1
        self._last: tuple[float, float, float, float] = (NAN, NAN, NAN, NAN)
        self.knee: tuple[float, float] | None = None
        self.last_stamp = math.nan
        self.dropped = 0
        self.name = value

    @property
    def has_knee(self) -> bool:
        """The stream carries a knee angle and rate (channels 5 and 6); known once started."""
        return self._n >= 6

    def start(self) -> None:
        if self._inlet is not None:
            return
        lsl = _pylsl()
        found = lsl.resolve_byprop(self.prop, self.value, timeout=self.timeout_s)
        if not found:
            raise InputError(f"LSL: no stream with {self.prop} '{self.value}' within "
                             f"{self.timeout_s:g} s")
        info = found[0]
        if info.channel_count() < 4:
            raise InputError(f"LSL stream '{info.name()}': {info.channel_count()} channels, "
                             "need at least 4 pressures")
        self._n = info.channel_count()
        self.name = info.name()
        self._rate = float(info.nominal_srate()) or 100.0
        self._inlet = lsl.StreamInlet(info, max_buflen=60, recover=True)
        self._inlet.open_stream(timeout=self.timeout_s)

    def stop(self) -> None:
        if self._inlet is not None:
            self._inlet.close_stream()
            self._inlet = None

    @property
    def rate_hz(self) -> float:
        return self._rate

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return (True, True, True, True)

    def poll(self, t: float) -> tuple[tuple[float, float, float, float], int]:
        inlet = self._inlet
        if inlet is not None:
            chunk, stamps = inlet.pull_chunk(timeout=0.0)
            if chunk:
                if len(self._q) + len(chunk) > (self._q.maxlen or 0):
                    self.dropped += len(self._q) + len(chunk) - (self._q.maxlen or 0)
                for s, ts in zip(chunk, stamps, strict=True):
                    self._q.append((tuple(s), ts))
        if self._q:
            s, ts = self._q.popleft()
            self._last = (float(s[0]), float(s[1]), float(s[2]), float(s[3]))
            self.knee = (float(s[4]), float(s[5])) if self._n >= 6 else None
            self.last_stamp = ts
            self._seq += 1
        return self._last, self._seq


class LslDevice(Device):
    """Insoles from LSL, the controller's state out on LSL (see the module docstring).

    Parameters
    ----------
    insoles : LslInsoles
    outlet_name : str
        Name of the outlet stream (type ``KneectlState``).
    knee : {"auto", "stream", "simulated"}
        Where the knee's readings come from (see the module docstring).
    simulated_knee : SimulatedKnee, optional
        The knee driven when the stream has none (``auto``, ``simulated``); required then.
    """

    tag = "lsl"

    def __init__(self, insoles: LslInsoles, outlet_name: str = "kneectl-state",
                 knee: str = "auto", simulated_knee: SimulatedKnee | None = None) -> None:
        super().__init__()
        if knee not in KNEE_MODES:
            raise InputError(f"LSL: unknown knee mode '{knee}' (known: {', '.join(KNEE_MODES)})")
        self.insoles = insoles
        self.outlet_name = outlet_name
        self.knee_mode = knee
        self.sim = simulated_knee
        self.knee_source = ""           # "stream" or "simulated", decided at start
        self._outlet: Any = None
        self._t0 = 0.0
        self._theta = NAN
        self._pushed = -1
        self.pushed = 0

    def start(self) -> None:
        if self.is_started:
            return
        lsl = _pylsl()
        self.insoles.start()
        try:
            self.knee_source = self._decide_knee()
        except BaseException:
            self.insoles.stop()
            raise
        info = lsl.StreamInfo(self.outlet_name, "KneectlState", len(OUTLET_CHANNELS),
                              lsl.IRREGULAR_RATE, lsl.cf_double64, f"kneectl-{self.outlet_name}")
        chans = info.desc().append_child("channels")
        for c in OUTLET_CHANNELS:
            chans.append_child("channel").append_child_value("label", c)
        k = info.desc().append_child("kneectl")
        k.append_child_value("knee_source", self.knee_text)
        self._outlet = lsl.StreamOutlet(info)
        self._t0 = time.perf_counter()
        super().start()

    def stop(self) -> None:
        try:
            self.insoles.stop()
        finally:
            self._outlet = None
            super().stop()

    @property
    def pressure_rate_hz(self) -> float:
        return self.insoles.rate_hz

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return self.insoles.available

    @property
    def source(self) -> str:
        sim = "+simulated-knee" if self.knee_source == "simulated" else ""
        return f"lsl:{self.insoles.prop}={self.insoles.value}{sim}"

    @property
    def knee_text(self) -> str:
        """Where the knee's readings come from, for the logs (``summary.json``)."""
        if self.knee_source == "stream":
            return f"stream: channels 5-6 of LSL stream '{self.insoles.name}'"
        if self.knee_source == "simulated":
            return SimulatedKnee.text
        return ""

    @property
    def true_knee_angle_rad(self) -> float:
        if self.knee_source == "simulated" and self.sim is not None:
            return self.sim.true_knee_angle_rad
        return NAN

    def _decide_knee(self) -> str:
        has = self.insoles.has_knee
        if self.knee_mode == "stream" or (self.knee_mode == "auto" and has):
            if not has:
                raise InputError(f"LSL stream '{self.insoles.name}': no knee channels (5: "
                                 "angle, 6: rate) and knee = 'stream' ([lsl] knee in "
                                 "runtime.toml: 'auto' or 'simulated' drive a simulated knee)")
            return "stream"
        if self.sim is None:
            raise InputError(f"LSL stream '{self.insoles.name}': no knee channels and no "
                             "simulated knee given")
        return "simulated"

    def read(self) -> SensorFrame:
        t = time.perf_counter() - self._t0
        p, seq = self.insoles.poll(t)
        if self.knee_source == "simulated" and self.sim is not None:
            th, dth, moment, tau = self.sim.read()
            self._theta = th
            return SensorFrame(t, p, seq, th, dth, moment, tau)
        # the stream's knee (before its first sample: 0 rad, 0 rad/s, as the loop has always
        # started a streamed knee; the supervisor judges every reading after it)
        knee = self.insoles.knee
        th, dth = knee if knee is not None else (0.0, 0.0)
        self._theta = th
        return SensorFrame(t, p, seq, th, dth)

    def write(self, command: Command) -> None:
        g = command.gait
        if self.knee_source == "simulated" and self.sim is not None:
            self.sim.write(command.torque_nm, command.brake)
        if g.seq != self._pushed and g.seq >= 0 and self._outlet is not None:
            self._pushed = g.seq
            self._outlet.push_sample(
                [float(g.seq), command.torque_nm, command.setpoint_rad, command.tg_angle_rad,
                 float(command.safe_state), float(int(g.portion)), float(g.phase),
                 float(g.tg_phase), g.cycle_fraction, g.cadence_steps_per_min, self._theta,
                 float(g.engaged), float(self.knee_source == "simulated")],
                self.insoles.last_stamp)
            self.pushed += 1
