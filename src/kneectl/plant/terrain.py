"""Terrain for the MuJoCo Open-Source Leg: level ground, a ramp, a flight of stairs or a course
of them (``[terrain]`` of ``kneectl/data/mujoco.toml``, ``kneectl run --device mujoco
--terrain``).

Pure geometry, no MuJoCo: the surface's height along the walking direction (the forward
distance ``s``, m, from the pelvis's start; the world's -y), the static boxes that make it
(:meth:`Terrain.boxes`, added to the model at load by
:func:`kneectl.devices.osl_mujoco.build_model`) and the human side's footfalls on it
(:meth:`Terrain.footfalls`: one heel strike every half cycle, alternating feet, step-over-step
on stairs, one foot per tread) with what the user is doing at each (:data:`TERRAIN_PORTIONS`).

The surface is a sequence of :class:`Segment` (level, ramp up / down, stairs up / down), the
first reaching back behind the start, the last on for ever. The geometry (all lengths in m):

* ``level``: the floor (a plane at z = 0) only;
* ``ramp-up`` / ``ramp-down``: ``run_in_m`` of level, then a ramp of ``ramp_slope_deg`` over
  ``ramp_length_m`` (horizontal), then level for ever (for ``ramp-down`` the start is a
  platform at the ramp's rise and the ramp ends on the floor);
* ``stairs-up`` / ``stairs-down``: ``run_in_m`` of level, then ``steps`` risers of
  ``stair_rise_m`` with treads of ``stair_tread_m`` between them, then a landing for ever
  (``stairs-down``: from a platform ``steps`` risers high down to the floor);
* ``course`` (issue 20's course, without its sit and stand up): ``run_in_m`` of level, the
  ramp up, ``course_level_m`` of level at its top, the stairs up, a landing of
  ``landing_m``, the stairs down (back to the ramp's top), ``course_level_m`` of level, the
  ramp down to the floor, then level for ever. The ramp and stairs are the single kinds'
  (``ramp_*``, ``stair_*``, ``steps``). The course ends in level walking: it does not stop,
  sit or stand up.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Literal

from pydantic import Field

from kneectl._config import StrictModel
from kneectl.errors import ConfigError

TERRAIN_KINDS = ("level", "ramp-up", "ramp-down", "stairs-up", "stairs-down", "course")
TERRAIN_PORTIONS = ("standing", "level", "ramp_up", "ramp_down", "stairs_up", "stairs_down")
"""What the user is doing (the simulator's truth, ``terrain_portion``); a code is the index."""
LONG_M = 200.0        # the level beyond the terrain: longer than any run walks
WIDTH_M = 2.0         # the boxes' width (sideways, m)
RAMP_SLAB_M = 0.1     # a ramp's slab thickness under its surface (m)
STAIR_STEP_M = 0.08   # a height change above this between two footfalls is a stair step
BEHIND_M = -5.0       # a raised start's platform reaches this far behind the start (m)
TOE_MARGIN = 1.1      # the foot's length and a tenth of it clear of a riser ahead


class TerrainSection(StrictModel):
    """``[terrain]`` of ``mujoco.toml`` (lengths m, angles deg)."""

    kind: Literal["level", "ramp-up", "ramp-down", "stairs-up", "stairs-down",
                  "course"] = "level"
    run_in_m: float = Field(default=3.0, ge=0.5, le=20.0)
    ramp_slope_deg: float = Field(default=7.0, gt=0.0, le=15.0)
    ramp_length_m: float = Field(default=4.0, gt=0.5, le=30.0)
    stair_rise_m: float = Field(default=0.17, ge=0.05, le=0.22)
    stair_tread_m: float = Field(default=0.29, ge=0.22, le=0.40)
    steps: int = Field(default=6, ge=1, le=30)
    # the course: the level between its ramps and stairs, and the landing between its two
    # flights (m; long enough for two strides onto the next)
    course_level_m: float = Field(default=2.0, ge=1.0, le=20.0)
    landing_m: float = Field(default=2.0, ge=1.0, le=20.0)
    # where the heel lands on a tread, past the tread's start (its riser or nosing behind
    # it; m): the foot (23 cm) then fits on it
    heel_on_tread_m: float = Field(default=0.03, ge=0.01, le=0.1)
    # the foot's pitch at a stair landing (rad, toes up positive): flat going up, toes
    # first going down
    stairs_up_strike_pitch_rad: float = Field(default=0.0, ge=-0.4, le=0.3)
    stairs_down_strike_pitch_rad: float = Field(default=-0.25, ge=-0.4, le=0.3)
    # the swing foot's lowest point above the highest surface under it on stairs (m, at mid
    # swing; gait.clearance_m on level ground and ramps)
    stair_clearance_m: float = Field(default=0.05, ge=0.0, le=0.2)
    # the prosthetic knee's nominal curve on ramps and stairs, as gait.knee_knots (phase,
    # deg): the pattern is solved with it (the controller under test decides the real knee)
    ramp_up_knee_knots: list[tuple[float, float]] = Field(
        default=[(0.0, 30.0), (0.12, 30.0), (0.40, 12.0), (0.62, 14.0), (0.70, 40.0),
                 (0.77, 60.0), (0.88, 45.0), (0.98, 28.0)], min_length=2)
    ramp_down_knee_knots: list[tuple[float, float]] = Field(
        default=[(0.0, 5.0), (0.12, 20.0), (0.40, 25.0), (0.55, 30.0), (0.62, 32.0),
                 (0.70, 45.0), (0.77, 60.0), (0.88, 40.0), (0.98, 5.0)], min_length=2)
    stairs_up_knee_knots: list[tuple[float, float]] = Field(
        default=[(0.0, 65.0), (0.15, 60.0), (0.45, 12.0), (0.62, 15.0), (0.75, 85.0),
                 (0.88, 80.0)], min_length=2)
    stairs_down_knee_knots: list[tuple[float, float]] = Field(
        default=[(0.0, 10.0), (0.15, 35.0), (0.35, 45.0), (0.50, 85.0), (0.62, 95.0),
                 (0.72, 100.0), (0.88, 40.0)], min_length=2)


@dataclass(frozen=True)
class Segment:
    """One stretch of the surface: what it is (a :data:`TERRAIN_PORTIONS` name: ``level``,
    ``ramp_up``, ``ramp_down``, ``stairs_up``, ``stairs_down``), from ``start_m`` to ``end_m``
    forward (m; a flight of stairs ends at its last riser, where the landing begins; the
    first segment reaches back for ever, the last on for ever), its height (m) at either end
    (a flight's: the floor before its first riser, the landing after its last)."""

    kind: str
    start_m: float
    end_m: float
    start_height_m: float
    end_height_m: float


@dataclass(frozen=True)
class Footfall:
    """One heel strike: at half cycle ``j`` (time ``j / 2`` cycles; even: the prosthetic
    foot, odd: the sound one), the heel ``s_m`` forward of the pelvis's start, on a surface
    ``z_m`` high pitched ``pitch_rad`` (toes up positive), what the user is doing from it."""

    j: int
    s_m: float
    z_m: float
    pitch_rad: float
    portion: str


def _segments(t: TerrainSection) -> list[Segment]:
    """The surface of ``t`` as segments (see the module docstring)."""
    ramp_rise = t.ramp_length_m * math.tan(math.radians(t.ramp_slope_deg))
    flight = (t.steps - 1) * t.stair_tread_m
    stairs_rise = t.steps * t.stair_rise_m
    out: list[Segment] = []
    s = t.run_in_m
    z = 0.0

    def add(kind: str, length_m: float, z_end: float) -> None:
        nonlocal s, z
        out.append(Segment(kind, s, s + length_m, z, z_end))
        s, z = s + length_m, z_end

    if t.kind == "ramp-up":
        add("ramp_up", t.ramp_length_m, ramp_rise)
    elif t.kind == "ramp-down":
        z = ramp_rise
        add("ramp_down", t.ramp_length_m, 0.0)
    elif t.kind == "stairs-up":
        add("stairs_up", flight, stairs_rise)
    elif t.kind == "stairs-down":
        z = stairs_rise
        add("stairs_down", flight, 0.0)
    elif t.kind == "course":
        top = ramp_rise + stairs_rise
        add("ramp_up", t.ramp_length_m, ramp_rise)
        add("level", t.course_level_m, ramp_rise)
        add("stairs_up", flight, top)
        add("level", t.landing_m, top)
        add("stairs_down", flight, ramp_rise)
        add("level", t.course_level_m, ramp_rise)
        add("ramp_down", t.ramp_length_m, 0.0)
    first = out[0].start_height_m if out else 0.0
    return [Segment("level", -math.inf, t.run_in_m, first, first), *out,
            Segment("level", s, math.inf, z, z)]


class Terrain:
    """The surface of one ``[terrain]`` section (see the module docstring)."""

    def __init__(self, t: TerrainSection) -> None:
        self.t = t
        self.kind = t.kind
        self.segments = _segments(t)
        self._starts = [g.start_m for g in self.segments]
        self._slope = math.tan(math.radians(t.ramp_slope_deg))
        inner = self.segments[1:-1]
        self.start_m = inner[0].start_m if inner else t.run_in_m
        """Where the first segment that is not the run-in begins (m)."""
        self.end_m = inner[-1].end_m if inner else t.run_in_m
        """Where the last one ends (m): level for ever after it."""

    @property
    def start_height_m(self) -> float:
        return self.segments[0].start_height_m

    @property
    def end_height_m(self) -> float:
        return self.segments[-1].end_height_m

    def segment_at(self, s_m: float) -> Segment:
        """The segment under ``s_m`` (its start inclusive; of segments starting at one place,
        e.g. a one-riser flight of no length, the last)."""
        return self.segments[bisect.bisect_right(self._starts, s_m) - 1]

    def height_m(self, s_m: float) -> float:
        """The surface's height (m) at ``s_m`` forward of the pelvis's start."""
        g = self.segment_at(s_m)
        if g.kind == "level":
            return g.start_height_m
        if g.kind == "ramp_up":
            return g.start_height_m + (s_m - g.start_m) * self._slope
        if g.kind == "ramp_down":
            return g.start_height_m - (s_m - g.start_m) * self._slope
        t = self.t
        i = 1 + int((s_m - g.start_m) // t.stair_tread_m)   # the tread's number, 1 .. steps - 1
        if g.kind == "stairs_up":
            return g.start_height_m + i * t.stair_rise_m
        return g.end_height_m + (t.steps - i) * t.stair_rise_m

    def max_height_m(self, s0_m: float, s1_m: float) -> float:
        """The highest surface (m) between ``s0_m`` and ``s1_m`` (the corners and ends)."""
        lo, hi = min(s0_m, s1_m), max(s0_m, s1_m)
        pts = [lo, hi]
        for g in self.segments[1:-1]:
            pts += [g.start_m, g.end_m - 1e-9]
            if g.kind.startswith("stairs"):
                pts += [g.start_m + k * self.t.stair_tread_m - 1e-9 for k in range(self.t.steps)]
                pts += [g.start_m + k * self.t.stair_tread_m for k in range(self.t.steps)]
        return max(self.height_m(p) for p in pts if lo <= p <= hi)

    def boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float], float]]:
        """The static boxes on the floor: (centre (forward s, sideways, up) m, half sizes m,
        pitch about the sideways axis rad, toes-up positive): the ramps' slabs, then the
        blocks from the floor up (raised level, landings, treads) in walking order."""
        t = self.t
        slabs: list[tuple[tuple[float, float, float], tuple[float, float, float], float]] = []
        blocks: list[tuple[tuple[float, float, float], tuple[float, float, float], float]] = []
        half_w = WIDTH_M / 2.0

        def block(s0: float, s1: float, h: float) -> None:
            blocks.append((((s0 + s1) / 2.0, 0.0, h / 2.0), ((s1 - s0) / 2.0, half_w, h / 2.0),
                           0.0))

        last = len(self.segments) - 1
        for k, g in enumerate(self.segments):
            if g.kind == "level":
                if g.start_height_m > 0.0:
                    block(BEHIND_M if k == 0 else g.start_m,
                          g.start_m + LONG_M if k == last else g.end_m, g.start_height_m)
            elif g.kind.startswith("ramp"):
                rad = math.atan(self._slope)
                ln = t.ramp_length_m / math.cos(rad)
                pitch = rad if g.kind == "ramp_up" else -rad
                # a slab whose top face is the ramp's surface
                mid_s = g.start_m + t.ramp_length_m / 2.0
                mid_z = (g.start_height_m + g.end_height_m) / 2.0
                cs = (mid_s + RAMP_SLAB_M / 2.0 * math.sin(pitch),
                      0.0, mid_z - RAMP_SLAB_M / 2.0 * math.cos(pitch))
                slabs.append((cs, (ln / 2.0, half_w, RAMP_SLAB_M / 2.0), pitch))
            else:
                for i in range(1, t.steps):
                    s0 = g.start_m + (i - 1) * t.stair_tread_m
                    block(s0, s0 + t.stair_tread_m,
                          g.start_height_m + i * t.stair_rise_m if g.kind == "stairs_up"
                          else g.end_height_m + (t.steps - i) * t.stair_rise_m)
        return slabs + blocks

    def pitch_rad(self, heel_m: float, foot_m: float) -> float:
        """The pitch (rad, toes up positive) of a foot flat on the surface, its heel at
        ``heel_m``: the line from the heel's surface point to the toe's."""
        z0 = self.height_m(heel_m)
        p = 0.0
        for _ in range(3):  # the toe's place depends on the pitch (converged on a ramp)
            dx = foot_m * math.cos(p)
            p = math.atan2(self.height_m(heel_m + dx) - z0, dx)
        return p

    def footfalls(self, heel_strike_m: float, step_m: float, foot_m: float, first_j: int,
                  last_m: float) -> list[Footfall]:
        """The heel strikes from half cycle ``first_j`` (<= 0) on until the heel is ``last_m``
        forward (m): ``step_m`` apart on level ground and ramps (``heel_strike_m`` forward
        of the pelvis at half cycle 0, as on level ground); on stairs one tread each (the
        heel ``heel_on_tread_m`` behind a tread's front edge), the level steps before a
        flight (at most three) shortened evenly so that the next lands on its first tread."""
        if first_j > 0:
            raise ValueError(f"footfalls: first_j {first_j} > 0")
        t = self.t
        out: list[Footfall] = []
        flights = [g for g in self.segments if g.kind.startswith("stairs")]
        if flights:
            s_list = [heel_strike_m + step_m * j for j in range(first_j, 1)]
            for g in flights:
                first_tread = g.start_m + t.heel_on_tread_m
                ref = s_list[-1]
                gap = first_tread - ref  # from the last footfall before the flight
                n = max(1, math.ceil(gap / step_m))
                full = max(0, n - 3)  # level steps, then three shorter ones onto the stairs
                s_list += [ref + step_m * j for j in range(1, full + 1)]
                rest = gap - full * step_m
                s_list += [ref + full * step_m + rest * k / (n - full) for k in range(1, n - full)]
                # the last footfall before the flight with its toe short of the first riser
                if s_list[-1] + foot_m * TOE_MARGIN > g.start_m and s_list[-1] < g.start_m:
                    raise ConfigError(
                        f"[terrain]: the last step before the flight at {g.start_m:.2f} m "
                        f"lands {g.start_m - s_list[-1]:.2f} m before its riser, the toe on "
                        f"it (the foot: {foot_m:.2f} m): lengthen gait.stride_m or the level "
                        "before the flight (terrain.run_in_m, course_level_m or landing_m)")
                if t.steps > 1 and t.heel_on_tread_m + foot_m > t.stair_tread_m:
                    raise ConfigError(
                        f"[terrain] stair_tread_m: {t.stair_tread_m:g} m does not hold the foot "
                        f"({foot_m:.2f} m) {t.heel_on_tread_m:g} m past its riser "
                        "(terrain.heel_on_tread_m)")
                s_list += [first_tread + k * t.stair_tread_m for k in range(t.steps)]
            s = s_list[-1]
            while s < last_m:
                s += step_m
                s_list.append(s)
        else:
            s_list = [heel_strike_m + step_m * j
                      for j in range(first_j, int(math.ceil((last_m - heel_strike_m)
                                                             / step_m)) + 1)]
        # a stair step: a change of height from the last footfall, onto or off a flight (a
        # steep ramp's step changes the height as much)
        step_z = min(STAIR_STEP_M, 0.5 * t.stair_rise_m)
        prev_z = self.height_m(s_list[0])
        prev_s = s_list[0]
        for k, s in enumerate(s_list):
            z = self.height_m(s)
            p = self.pitch_rad(s, foot_m)
            flight = (self.segment_at(s).kind.startswith("stairs")
                      or self.segment_at(prev_s).kind.startswith("stairs"))
            if flight and z > prev_z + step_z:
                what = "stairs_up"
            elif flight and z < prev_z - step_z:
                what = "stairs_down"
            elif abs(p) > math.radians(1.0):
                what = "ramp_up" if p > 0.0 else "ramp_down"
            elif self.segment_at(s).kind.startswith("ramp"):
                what = self.segment_at(s).kind
            else:
                what = "level"
            out.append(Footfall(first_j + k, s, z, p, what))
            prev_z = z
            prev_s = s
        return out
