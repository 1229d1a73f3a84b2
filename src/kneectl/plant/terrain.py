"""Terrain for the MuJoCo Open-Source Leg: level ground, a ramp or a flight of stairs
(``[terrain]`` of ``kneectl/data/mujoco.toml``, ``kneectl run --device mujoco --terrain``).

Pure geometry, no MuJoCo: the surface's height along the walking direction (the forward
distance ``s``, m, from the pelvis's start; the world's -y), the static boxes that make it
(:meth:`Terrain.boxes`, added to the model at load by
:func:`kneectl.plant.osl_mujoco.build_model`) and the human side's footfalls on it
(:meth:`Terrain.footfalls`: one heel strike every half cycle, alternating feet, step-over-step
on stairs, one foot per tread) with what the user is doing at each (:data:`TERRAIN_PORTIONS`).

The geometry (all lengths in m):

* ``level``: the floor (a plane at z = 0) only;
* ``ramp-up`` / ``ramp-down``: ``run_in_m`` of level, then a ramp of ``ramp_slope_deg`` over
  ``ramp_length_m`` (horizontal), then level for ever (for ``ramp-down`` the start is a
  platform at the ramp's rise and the ramp ends on the floor);
* ``stairs-up`` / ``stairs-down``: ``run_in_m`` of level, then ``steps`` risers of
  ``stair_rise_m`` with treads of ``stair_tread_m`` between them, then a landing for ever
  (``stairs-down``: from a platform ``steps`` risers high down to the floor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from pydantic import Field

from kneectl._config import StrictModel

TERRAIN_KINDS = ("level", "ramp-up", "ramp-down", "stairs-up", "stairs-down")
TERRAIN_PORTIONS = ("standing", "level", "ramp_up", "ramp_down", "stairs_up", "stairs_down")
"""What the user is doing (the simulator's truth, ``terrain_portion``); a code is the index."""
LONG_M = 200.0        # the level beyond the terrain: longer than any run walks
WIDTH_M = 2.0         # the boxes' width (sideways, m)
RAMP_SLAB_M = 0.1     # a ramp's slab thickness under its surface (m)
STAIR_STEP_M = 0.08   # a height change above this between two footfalls is a stair step


class TerrainSection(StrictModel):
    """``[terrain]`` of ``mujoco.toml`` (lengths m, angles deg)."""

    kind: Literal["level", "ramp-up", "ramp-down", "stairs-up", "stairs-down"] = "level"
    run_in_m: float = Field(default=3.0, ge=0.5, le=20.0)
    ramp_slope_deg: float = Field(default=7.0, gt=0.0, le=15.0)
    ramp_length_m: float = Field(default=4.0, gt=0.5, le=30.0)
    stair_rise_m: float = Field(default=0.17, ge=0.05, le=0.22)
    stair_tread_m: float = Field(default=0.29, ge=0.22, le=0.40)
    steps: int = Field(default=6, ge=1, le=30)
    # where the heel lands on a tread, past the tread's start (its riser or nosing behind
    # it; m): the foot (23 cm) then fits on it
    heel_on_tread_m: float = Field(default=0.03, ge=0.0, le=0.1)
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
class Footfall:
    """One heel strike: at half cycle ``j`` (time ``j / 2`` cycles; even: the prosthetic
    foot, odd: the sound one), the heel ``s_m`` forward of the pelvis's start, on a surface
    ``z_m`` high pitched ``pitch_rad`` (toes up positive), what the user is doing from it."""

    j: int
    s_m: float
    z_m: float
    pitch_rad: float
    portion: str


class Terrain:
    """The surface of one ``[terrain]`` section (see the module docstring)."""

    def __init__(self, t: TerrainSection) -> None:
        self.t = t
        self.kind = t.kind
        self.start_m = t.run_in_m
        rad = math.radians(t.ramp_slope_deg)
        if t.kind.startswith("ramp"):
            self.rise_m = t.ramp_length_m * math.tan(rad)
            self.end_m = t.run_in_m + t.ramp_length_m
        elif t.kind.startswith("stairs"):
            self.rise_m = t.steps * t.stair_rise_m
            self.end_m = t.run_in_m + (t.steps - 1) * t.stair_tread_m
        else:
            self.rise_m = 0.0
            self.end_m = t.run_in_m
        self.down = t.kind.endswith("down")
        self._slope = math.tan(rad)

    @property
    def start_height_m(self) -> float:
        return self.rise_m if self.down else 0.0

    @property
    def end_height_m(self) -> float:
        return 0.0 if self.down else self.rise_m

    def height_m(self, s_m: float) -> float:
        """The surface's height (m) at ``s_m`` forward of the pelvis's start."""
        t = self.t
        if self.kind == "level":
            return 0.0
        a, e = self.start_m, self.end_m
        if s_m < a:
            return self.start_height_m
        if s_m >= e:
            return self.end_height_m
        if self.kind.startswith("ramp"):
            up = (s_m - a) * self._slope
            return self.rise_m - up if self.down else up
        i = 1 + int((s_m - a) // t.stair_tread_m)   # the tread's number, 1 .. steps - 1
        return (t.steps - i) * t.stair_rise_m if self.down else i * t.stair_rise_m

    def max_height_m(self, s0_m: float, s1_m: float) -> float:
        """The highest surface (m) between ``s0_m`` and ``s1_m`` (the corners and ends)."""
        lo, hi = min(s0_m, s1_m), max(s0_m, s1_m)
        pts = [lo, hi, self.start_m, self.end_m - 1e-9]
        if self.kind.startswith("stairs"):
            pts += [self.start_m + k * self.t.stair_tread_m - 1e-9 for k in range(self.t.steps)]
            pts += [self.start_m + k * self.t.stair_tread_m for k in range(self.t.steps)]
        return max(self.height_m(p) for p in pts if lo <= p <= hi)

    def boxes(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float], float]]:
        """The static boxes on the floor: (centre (forward s, sideways, up) m, half sizes m,
        pitch about the sideways axis rad, toes-up positive)."""
        t = self.t
        out: list[tuple[tuple[float, float, float], tuple[float, float, float], float]] = []
        half_w = WIDTH_M / 2.0

        def block(s0: float, s1: float, h: float) -> None:
            out.append((((s0 + s1) / 2.0, 0.0, h / 2.0), ((s1 - s0) / 2.0, half_w, h / 2.0),
                        0.0))

        if self.kind == "level":
            return out
        behind = -5.0  # the platform reaches behind the start
        if self.kind.startswith("ramp"):
            rad = math.atan(self._slope)
            ln = t.ramp_length_m / math.cos(rad)
            pitch = -rad if self.down else rad
            # a slab whose top face is the ramp's surface
            mid_s = self.start_m + t.ramp_length_m / 2.0
            mid_z = self.rise_m / 2.0
            cs = (mid_s + RAMP_SLAB_M / 2.0 * math.sin(pitch),
                  0.0, mid_z - RAMP_SLAB_M / 2.0 * math.cos(pitch))
            out.append((cs, (ln / 2.0, half_w, RAMP_SLAB_M / 2.0), pitch))
            if self.down:
                block(behind, self.start_m, self.rise_m)
            else:
                block(self.end_m, self.end_m + LONG_M, self.rise_m)
            return out
        if self.down:
            block(behind, self.start_m, self.rise_m)
            for i in range(1, t.steps):
                s0 = self.start_m + (i - 1) * t.stair_tread_m
                block(s0, s0 + t.stair_tread_m, (t.steps - i) * t.stair_rise_m)
        else:
            for i in range(1, t.steps):
                s0 = self.start_m + (i - 1) * t.stair_tread_m
                block(s0, s0 + t.stair_tread_m, i * t.stair_rise_m)
            block(self.end_m, self.end_m + LONG_M, self.rise_m)
        return out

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
        """The heel strikes from half cycle ``first_j`` on until the heel is ``last_m``
        forward (m): ``step_m`` apart on level ground and ramps (``heel_strike_m`` forward
        of the pelvis at half cycle 0, as on level ground); on stairs one tread each (the
        heel ``heel_on_tread_m`` behind a tread's front edge), the level steps before them
        before them (at most three) shortened evenly so that the next lands on the first tread."""
        t = self.t
        out: list[Footfall] = []
        if self.kind.startswith("stairs"):
            first_tread = self.start_m + t.heel_on_tread_m
            gap = first_tread - heel_strike_m  # from the strike at half cycle 0
            n = max(1, math.ceil(gap / step_m))
            full = max(0, n - 3)  # level steps, then three shorter ones onto the stairs
            s_list = [heel_strike_m + step_m * j for j in range(first_j, full + 1)]
            rest = gap - full * step_m
            s_list += [heel_strike_m + full * step_m + rest * k / (n - full)
                       for k in range(1, n - full)]
            s_list += [first_tread + k * t.stair_tread_m for k in range(t.steps)]
            s = s_list[-1]
            while s < last_m:
                s += step_m
                s_list.append(s)
        else:
            s_list = [heel_strike_m + step_m * j
                      for j in range(first_j, int(math.ceil((last_m - heel_strike_m)
                                                             / step_m)) + 1)]
        prev_z = self.height_m(s_list[0])
        for k, s in enumerate(s_list):
            z = self.height_m(s)
            p = self.pitch_rad(s, foot_m)
            if z > prev_z + STAIR_STEP_M:
                what = "stairs_up"
            elif z < prev_z - STAIR_STEP_M:
                what = "stairs_down"
            elif abs(p) > math.radians(1.0) or (self.kind.startswith("ramp")
                                                and self.start_m <= s < self.end_m):
                what = "ramp_down" if self.down else "ramp_up"
            else:
                what = "level"
            out.append(Footfall(first_j + k, s, z, p, what))
            prev_z = z
        return out
