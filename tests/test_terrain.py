"""Terrain for the MuJoCo OSL without MuJoCo: the geometry (kneectl.plant.terrain), its
configuration's errors, and the PRM portion scoring (kneectl.evaluation.terrain)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kneectl.errors import ConfigError
from kneectl.evaluation.terrain import portion_family, score_portions
from kneectl.plant.terrain import TERRAIN_KINDS, Terrain, TerrainSection

HEEL_M = 0.146   # the level pattern's heel strike ahead of the pelvis (about)
FOOT_M = 0.23


def test_stairs_up_heights_and_footfalls_one_tread_each() -> None:
    t = TerrainSection(kind="stairs-up", run_in_m=3.0, stair_rise_m=0.17, stair_tread_m=0.29,
                       steps=6)
    ter = Terrain(t)
    assert ter.height_m(2.99) == 0.0
    assert ter.height_m(3.01) == pytest.approx(0.17)
    assert ter.height_m(3.0 + 4 * 0.29 + 0.01) == pytest.approx(5 * 0.17)
    assert ter.height_m(50.0) == pytest.approx(6 * 0.17)
    plan = ter.footfalls(HEEL_M, 0.45, FOOT_M, -2, 12.0)
    stairs = [f for f in plan if f.portion == "stairs_up"]
    assert len(stairs) == 6                       # one footfall per riser
    assert [f.j for f in stairs] == list(range(stairs[0].j, stairs[0].j + 6))  # alternating
    for f in stairs:
        # heel and toe on the same tread (or the landing): the foot fits
        assert ter.height_m(f.s_m) == ter.height_m(f.s_m + FOOT_M) == pytest.approx(f.z_m)
    steps = np.diff([f.s_m for f in plan])
    assert steps.max() == pytest.approx(0.45) and steps.min() >= 0.29 - 1e-9


def test_stairs_down_and_ramps_end_where_they_should() -> None:
    down = Terrain(TerrainSection(kind="stairs-down", steps=4, stair_rise_m=0.15))
    assert down.start_height_m == pytest.approx(0.6) and down.end_height_m == 0.0
    assert [f.portion for f in down.footfalls(HEEL_M, 0.45, FOOT_M, -2, 10.0)].count(
        "stairs_down") == 4
    up = Terrain(TerrainSection(kind="ramp-up", ramp_slope_deg=7.0, ramp_length_m=4.0))
    assert up.end_height_m == pytest.approx(4.0 * math.tan(math.radians(7.0)))
    assert up.height_m(up.start_m + 2.0) == pytest.approx(up.end_height_m / 2.0)
    plan = up.footfalls(HEEL_M, 0.45, FOOT_M, -2, 12.0)
    on_ramp = [f for f in plan if up.start_m < f.s_m < up.end_m - FOOT_M]
    assert on_ramp and all(f.portion == "ramp_up" for f in on_ramp)
    assert all(f.pitch_rad == pytest.approx(math.radians(7.0)) for f in on_ramp)
    assert plan[-1].portion == "level"
    lvl = Terrain(TerrainSection())
    assert lvl.boxes() == [] and {f.portion for f in lvl.footfalls(HEEL_M, 0.45, FOOT_M, -2,
                                                                   5.0)} == {"level"}


@pytest.mark.parametrize("kind", TERRAIN_KINDS[1:])
def test_boxes_make_the_surface(kind: str) -> None:
    """The top of the boxes is the surface height_m describes (sampled along the walk)."""
    ter = Terrain(TerrainSection(kind=kind))
    boxes = ter.boxes()

    def top(s: float) -> float:
        best = 0.0  # the floor
        for (cs, _cx, cz), (hs, _hx, hz), pitch in boxes:
            # the box's top face along its pitched length
            ts = cs - hz * math.sin(pitch)  # the top face's centre
            tz = cz + hz * math.cos(pitch)
            u = (s - ts) / math.cos(pitch)
            if abs(u) <= hs:
                best = max(best, tz + u * math.sin(pitch))
        return best

    edges = [e for g in ter.segments[1:-1] for e in (
        [g.start_m, g.end_m] + ([g.start_m + k * ter.t.stair_tread_m for k in range(ter.t.steps)]
                                if g.kind.startswith("stairs") else []))]
    for s in np.linspace(0.1, ter.end_m + 2.0, 400).tolist():
        if min(abs(s - e) for e in edges) < 0.02:
            continue  # at an edge
        assert top(s) == pytest.approx(ter.height_m(s), abs=1e-6), (kind, s)


def test_the_course_is_its_sections_in_order_and_closes_on_the_floor() -> None:
    t = TerrainSection(kind="course", run_in_m=3.0, ramp_slope_deg=7.0, ramp_length_m=4.0,
                       steps=6, stair_rise_m=0.17, stair_tread_m=0.29, course_level_m=2.0,
                       landing_m=2.0)
    ter = Terrain(t)
    kinds = [g.kind for g in ter.segments]
    assert kinds == ["level", "ramp_up", "level", "stairs_up", "level", "stairs_down", "level",
                     "ramp_down", "level"]
    ramp = 4.0 * math.tan(math.radians(7.0))
    tops = [g.start_height_m for g in ter.segments]
    assert tops == pytest.approx([0.0, 0.0, ramp, ramp, ramp + 1.02, ramp + 1.02, ramp, ramp,
                                  0.0])
    for a, b in zip(ter.segments[:-1], ter.segments[1:], strict=True):
        assert a.end_m == b.start_m and a.end_height_m == b.start_height_m  # contiguous
        # the surface meets itself at each joint but for a flight's first and last risers
        jump = ter.height_m(b.start_m) - ter.height_m(b.start_m - 1e-6)
        rises = {"stairs_up": 0.17, "stairs_down": -0.17}
        want = rises.get(b.kind, rises.get(a.kind, 0.0))
        assert jump == pytest.approx(want, abs=1e-5), b
    assert ter.end_height_m == 0.0 and ter.height_m(ter.end_m + 5.0) == 0.0
    plan = ter.footfalls(HEEL_M, 0.6, FOOT_M, -2, ter.end_m + 5.0)
    order = [p for i, p in enumerate(f.portion for f in plan)
             if i == 0 or p != plan[i - 1].portion]
    assert order == ["level", "ramp_up", "level", "stairs_up", "level", "stairs_down", "level",
                     "ramp_down", "level"]
    assert [f.portion for f in plan].count("stairs_up") == 6
    assert [f.portion for f in plan].count("stairs_down") == 6
    for f in plan:
        if f.portion.startswith("stairs"):  # heel and toe on one tread (or a landing)
            assert ter.height_m(f.s_m) == ter.height_m(f.s_m + FOOT_M) == pytest.approx(f.z_m)
    assert np.diff([f.s_m for f in plan]).min() >= 0.29 - 1e-9


def test_single_kinds_are_one_segment_between_two_levels() -> None:
    for kind in TERRAIN_KINDS[1:-1]:
        ter = Terrain(TerrainSection(kind=kind))
        assert [g.kind for g in ter.segments] == ["level", kind.replace("-", "_"), "level"]
        assert ter.segment_at(-100.0) is ter.segments[0]
        assert ter.segment_at(ter.start_m) is ter.segments[1]
        assert ter.segment_at(ter.end_m + 1.0) is ter.segments[-1]
    assert [g.kind for g in Terrain(TerrainSection()).segments] == ["level", "level"]
    with pytest.raises(ValueError, match="first_j"):
        Terrain(TerrainSection()).footfalls(HEEL_M, 0.6, FOOT_M, 1, 5.0)


def test_segment_outcomes_per_stretch() -> None:
    from kneectl.evaluation.terrain import segment_outcomes

    truth = ["standing"] * 10 + ["level"] * 40 + ["stairs_up"] * 30 + ["level"] * 20
    n = len(truth)
    t = np.arange(n) * 0.05
    cycles = np.arange(n) * 0.1
    buckled = np.zeros(n, dtype=bool)
    buckled[[55, 56, 57, 58, 59]] = True   # two runs 0.15 s apart: one buckle ...
    buckled[[52]] = True
    buckled[[75]] = True                    # ... and another 0.8 s later
    fallen = np.zeros(n, dtype=bool)
    fallen[85] = True
    pred = ["standing"] * 10 + ["level"] * 60 + ["stairs_up"] * 30
    rows = segment_outcomes(truth, t, cycles, buckled, fallen, pred)
    assert [r["portion"] for r in rows] == ["standing", "level", "stairs_up", "level"]
    assert [r["buckles"] for r in rows] == [0, 0, 2, 0]
    assert [r["fell"] for r in rows] == [False, False, False, True]
    assert [r["completed"] for r in rows] == [True, True, False, False]
    # from one stride (1 cycle = 10 frames) after each start
    assert rows[1]["agreement"] == 1.0 and rows[2]["agreement"] == pytest.approx(10 / 20)
    assert rows[3]["agreement"] == 0.0
    last = segment_outcomes(["level"] * 5, t[:5], cycles[:5], buckled[:5] * False,
                            fallen[:5] * False)
    assert last[0]["completed"] is None and "agreement" not in last[0]  # the run ended on it
    with pytest.raises(ValueError, match="one value per frame"):
        segment_outcomes(truth, t[:-1], cycles, buckled, fallen)


def test_terrain_config_errors_name_file_and_field(tmp_path: Path) -> None:
    from kneectl.devices.osl_mujoco import load_mujoco_config

    bad = tmp_path / "mj.toml"
    for text, field in (("[terrain]\nkind = \"escalator\"\n", "terrain.kind"),
                        ("[terrain]\nstair_rise_m = 0.5\n", "terrain.stair_rise_m"),
                        ("[terrain]\nramp_slope_deg = 30\n", "terrain.ramp_slope_deg"),
                        ("[terrain]\nstairs_up_knee_knots = [[0.5, 3.0], [0.1, 5.0]]\n",
                         "terrain.stairs_up_knee_knots")):
        bad.write_text(text)
        with pytest.raises(ConfigError, match=rf"mj\.toml: field '{field}'"):
            load_mujoco_config(bad)


def test_portion_scoring_on_a_synthetic_sequence() -> None:
    # 10 frames a cycle; truth: standing 0-1, level 1-4, stairs up 4-7, level 7-10
    cycles = np.arange(100) / 10.0
    truth = np.array(["standing"] * 10 + ["level"] * 30 + ["stairs_up"] * 30 + ["level"] * 30,
                     dtype=object)
    names = (["STA"] * 15 + ["BTW"] * 5 + ["CTW"] * 20       # level 0.5 cycle late
             + ["CTW"] * 15 + ["CGU"] * 15                   # stairs up 1.5 cycles late
             + ["CGU"] * 2 + ["SIT"] * 3 + ["CTW"] * 25)     # a false sit, level 0.5 late
    pred = portion_family(names)
    assert list(pred[:3]) == ["standing"] * 3 and pred[15] == "level"
    s = score_portions(truth, pred, cycles)
    assert [tr["to"] for tr in s.transitions] == ["level", "stairs_up", "level"]
    assert [tr["delay_strides"] for tr in s.transitions] == [0.5, 1.5, 0.5]
    assert s.max_delay_strides == 1.5
    # scored: frames outside one cycle after each change (0-9, 20-39, 50-69, 80-99)
    assert s.frames_scored == 70
    # wrong among them: 50-54 (still level on the stairs)
    assert s.agreement == pytest.approx(65 / 70)
    # the changes to a wrong family: SIT at 72 (the others land on the truth's)
    assert s.false_transitions == 1
    assert s.by_portion == pytest.approx({"standing": 1.0, "level": 1.0, "stairs_up": 15 / 20})
    # a change never recognized
    never = score_portions(truth, portion_family(["STA"] * 10 + ["CTW"] * 90), cycles)
    assert never.transitions[1]["delay_strides"] is None and never.max_delay_strides is None
    with pytest.raises(ValueError, match="one value per frame"):
        score_portions(truth, pred[:-1], cycles)


def test_steep_ramps_are_ramps_and_low_stairs_are_stairs() -> None:
    """A stair step is a change of height onto or off a flight: a 12-15 deg ramp's steps
    change the height by more than the 8 cm a stair step needs, and 5-7 cm risers less."""
    for slope in (12.0, 15.0):
        ter = Terrain(TerrainSection(kind="course", ramp_slope_deg=slope))
        seen = {f.portion for f in ter.footfalls(HEEL_M, 0.45, FOOT_M, -2, ter.end_m + 5.0)
                if ter.segment_at(f.s_m).kind.startswith("ramp")}
        assert seen <= {"ramp_up", "ramp_down"}, (slope, seen)
    low = Terrain(TerrainSection(kind="stairs-up", stair_rise_m=0.06, steps=5))
    plan = low.footfalls(HEEL_M, 0.45, FOOT_M, -2, low.end_m + 3.0)
    assert [f.portion for f in plan].count("stairs_up") == 5


@pytest.mark.parametrize(("section", "step_m", "said"), [
    ({"kind": "course", "landing_m": 1.0}, 0.32, "lands 0.20 m before its riser"),
    ({"kind": "stairs-up", "stair_tread_m": 0.24}, 0.45, "stair_tread_m: 0.24 m does not hold"),
])
def test_geometry_the_foot_cannot_take_is_one_clear_error(section: dict[str, object],
                                                          step_m: float, said: str) -> None:
    ter = Terrain(TerrainSection.model_validate(section))
    with pytest.raises(ConfigError, match=said) as got:
        ter.footfalls(HEEL_M, step_m, FOOT_M, -2, ter.end_m + 3.0)
    assert "\n" not in str(got.value)
    with pytest.raises(ValueError, match="heel_on_tread_m"):
        TerrainSection(heel_on_tread_m=0.0)  # a heel on the riser's edge: which tread?


def test_segment_buckles_are_the_body_metrics_buckle() -> None:
    """Red-team: the stretches' buckles were decided on the whole run and then cut at the
    start ramp, the run's on the cut run: a knee held flexed across the cut was a buckle for
    one and not the other."""
    from kneectl.evaluation.mujoco_outcomes import body_metrics, truth_segments

    n = 2000
    t = (np.arange(n) + 1) * 0.001
    knee = np.full(n, np.radians(5.0))
    knee[(t >= 0.96) & (t <= 1.04)] = np.radians(45.0)   # held flexed across skip_s = 1.0
    truth = {"t": t, "knee_true_rad": knee, "grf_right_n": np.full(n, 700.0),
             "grf_left_n": np.zeros(n), "pelvis_height_m": np.full(n, 0.9),
             "knee_torque_applied_nm": np.zeros(n), "gait_cycles": t,
             "terrain_portion_code": np.ones(n)}
    for skip in (0.0, 1.0, 1.02):
        body = body_metrics(truth, 700.0, 20.0, skip)["buckled"]
        segs = truth_segments(truth, 700.0, 0.65, skip)
        assert body == any(g["buckles"] for g in segs), skip
    assert body_metrics(truth, 700.0, 20.0, 0.0)["buckled"]      # 80 ms held
    assert not body_metrics(truth, 700.0, 20.0, 1.0)["buckled"]  # 40 ms of it scored
