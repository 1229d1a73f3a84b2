"""The live terminal status of `kneectl run` (rich; refreshed from its own thread)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.table import Table

from kneectl.devices.device import Command, SensorFrame
from kneectl.runtime.loop import LoopStats

StatusCallback = Callable[[SensorFrame, Command, LoopStats], None]


def _fmt(v: float, spec: str) -> str:
    return "-" if not math.isfinite(v) else format(v, spec)


class _Status:
    def __init__(self) -> None:
        self.latest: tuple[SensorFrame, Command, LoopStats] | None = None

    def __call__(self, frame: SensorFrame, cmd: Command, stats: LoopStats) -> None:
        self.latest = (frame, cmd, stats)  # one assignment: the loop pays nothing more

    def __rich__(self) -> Table:
        t = Table.grid(padding=(0, 2))
        if self.latest is None:
            t.add_row("starting...")
            return t
        f, c, s = self.latest
        g = c.gait
        t.add_row("t", f"{f.t:9.2f} s", "portion", g.portion.name if g.engaged else
                  "start-up", "phase", f"{g.tg_phase:2d} ({g.cycle_fraction:.2f} of the cycle)",
                  "cadence", f"{_fmt(g.cadence_steps_per_min, '.0f')} steps/min")
        t.add_row("knee", f"{math.degrees(f.knee_angle_rad):6.1f} deg", "set point",
                  f"{math.degrees(c.setpoint_rad):6.1f} deg", "torque",
                  f"{c.torque_nm:6.1f} N·m", "state",
                  "[bold red]SAFE STATE[/]" if c.safe_state else "[green]ok[/]")
        t.add_row("loop", f"{s.rate_hz:g} Hz" + (" realtime" if s.realtime else " fast"),
                  "misses", f"{s.deadline_misses}", "worst late",
                  f"{s.worst_late_us:.0f} us", "worst compute", f"{s.worst_compute_us:.0f} us")
        return t


@contextmanager
def live_status(show: bool) -> Iterator[StatusCallback | None]:
    """A status callback for the loop while the block runs (None when not shown)."""
    if not show:
        yield None
        return
    from rich.console import Console
    from rich.live import Live

    st = _Status()
    with Live(st, console=Console(stderr=True), refresh_per_second=4, transient=True):
        yield st
