"""Terrain on the MuJoCo OSL (issue 20 item 3): the boxes in the model, the human side's
pattern solved from the footfalls, a walk up the stairs with an oracle knee, the truth's
``terrain_portion``, ``--terrain`` on the command line, and the planned sound knee against
Bovi 2011's stair curves (../shared/data; skipped without it).

Needs the ``mujoco`` extra (mujoco + myo-sim); skips with the reason where it is missing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kneectl.devices.device import Command, GaitState
from kneectl.plant.terrain import TERRAIN_KINDS, TERRAIN_PORTIONS, Terrain

mujoco = pytest.importorskip("mujoco", reason="the mujoco extra is not installed "
                                              "(pip install 'kneectl[mujoco]')")
pytest.importorskip("myo_sim", reason="myo-sim (the OSL model) is not installed")

from kneectl.devices import osl_mujoco as om  # noqa: E402

BOVI = "bovi2011-multitask-normative/bovi2011_mmc3.xls"
BOVI_RMSE_DEG = 15.0   # the bar, fixed before measuring: planned sound knee vs Bovi's mean


def _started(kind: str) -> om.OSLMuJoCo:
    dev = om.OSLMuJoCo(cfg=om.mujoco_config_for(kind))
    dev.start()
    return dev


@pytest.fixture(scope="module")
def stairs_up() -> om.OSLMuJoCo:
    """Up the stairs with an oracle knee (a PD on the pattern's nominal knee), 13 s."""
    dev = _started("stairs-up")
    assert isinstance(dev.pattern, om.TerrainPattern)
    for _ in range(13000):
        f = dev.read()
        target = dev.pattern.planned_knee_rad(dev._phase_cycles)
        tau = 300.0 * (target - f.knee_angle_rad) - 9.0 * f.knee_velocity_rad_s
        dev.write(Command(f.t, tau, target, target, 0.0, False, GaitState()))
    return dev


@pytest.fixture(scope="module")
def stairs_down() -> om.OSLMuJoCo:
    return _started("stairs-down")


@pytest.mark.parametrize("kind", TERRAIN_KINDS[1:])
def test_the_models_surface_is_the_terrain(kind: str) -> None:
    """A ray cast down onto the compiled model finds the terrain's height (forward is the
    world's -y; the boxes pitched the right way)."""
    cfg = om.mujoco_config_for(kind)
    m = om.build_model(cfg)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ter = Terrain(cfg.terrain)
    geomid = np.zeros(1, dtype=np.int32)
    checked = 0
    edges = [e for g in ter.segments[1:-1] for e in (
        [g.start_m, g.end_m] + ([g.start_m + k * cfg.terrain.stair_tread_m
                                 for k in range(cfg.terrain.steps)]
                                if g.kind.startswith("stairs") else []))]
    for s in np.linspace(0.2, ter.end_m + 1.0, 160).tolist():
        if min(abs(s - e) for e in edges) < 0.02:
            continue
        dist = mujoco.mj_ray(m, d, np.array([0.3, -s, 3.0]), np.array([0.0, 0.0, -1.0]),
                             None, 1, -1, geomid)
        assert 3.0 - dist == pytest.approx(ter.height_m(s), abs=1e-3), (kind, s)
        checked += 1
    assert checked > 60


def test_level_keeps_the_level_pattern() -> None:
    cfg = om.mujoco_config_for("level")
    assert cfg.terrain.kind == "level"
    assert om.mujoco_config_for(None) == om.load_mujoco_config()


def test_the_pattern_reaches_its_footfalls(stairs_up: om.OSLMuJoCo,
                                           stairs_down: om.OSLMuJoCo) -> None:
    """The solved pattern puts the feet where the footfalls want them: within 1 cm in half
    of the samples, 10 cm at worst (measured: the trailing leg at its knee's extension
    limit a few samples a stride)."""
    for dev in (stairs_up, stairs_down):
        p = dev.pattern
        assert isinstance(p, om.TerrainPattern)
        assert float(np.median(p.residual_m)) <= 0.01
        assert float(p.residual_m.max()) <= 0.10


def test_the_course_pattern_reaches_its_footfalls() -> None:
    """The course (every section in one walk) is solved as one pattern, as well as each
    section alone, and its truth names the sections in order."""
    dev = _started("course")
    p = dev.pattern
    assert isinstance(p, om.TerrainPattern)
    assert float(np.median(p.residual_m)) <= 0.01
    assert float(p.residual_m.max()) <= 0.10
    seen = [p.portion(k / 20.0) for k in range(20 * (p.span_start + p.span_cycles))]
    order = [w for i, w in enumerate(seen) if i == 0 or w != seen[i - 1]]
    assert order == ["standing", "level", "ramp_up", "level", "stairs_up", "level",
                     "stairs_down", "level", "ramp_down", "level"]


def test_up_the_stairs_with_an_oracle_knee(stairs_up: om.OSLMuJoCo) -> None:
    tr = stairs_up.truth()
    ter = stairs_up._terrain
    # it climbed: the pelvis ends the stairs' rise higher, never fell to its tread
    z_world = tr["pelvis_height_m"][-1] + ter.height_m(-float(stairs_up.data.xpos[
        stairs_up._pelvis][1]))
    assert z_world - tr["pelvis_height_m"][0] == pytest.approx(
        ter.end_height_m - ter.start_height_m, abs=0.08)
    assert float(tr["pelvis_height_m"].min()) > stairs_up.cfg.outcome.fall_height_m
    # what the user did, in order
    seq = [TERRAIN_PORTIONS[int(c)] for c in tr["terrain_portion_code"]]
    order = [k for i, k in enumerate(seq) if i == 0 or k != seq[i - 1]]
    assert order == ["standing", "level", "stairs_up", "level"]
    # both feet carried weight on the stairs (each foot on its treads)
    on = np.array([s == "stairs_up" for s in seq])
    assert float(tr["grf_left_n"][on].max()) > 0.5 * stairs_up.body_weight_n
    assert float(tr["grf_right_n"][on].max()) > 0.5 * stairs_up.body_weight_n
    # the stairs took a foot per tread: 6 risers, 3 cycles, the pelvis on its path
    t_on = tr["t"][on]
    cyc = tr["gait_cycles"][on]
    assert cyc[-1] - cyc[0] == pytest.approx(3.0, abs=0.55) and t_on.size > 0
    fwd = -float(stairs_up.data.qpos[1])
    assert fwd == pytest.approx(stairs_up.pattern.forward_m(stairs_up._phase_cycles)[0],
                                abs=0.05)


def _sound_stride_knee_deg(dev: om.OSLMuJoCo, portion: str) -> np.ndarray:
    """The planned sound knee (deg, the pattern on its surface, not the preloaded set
    points) over a stride between two sound footfalls of ``portion``, 101 points."""
    p = dev.pattern
    assert isinstance(p, om.TerrainPattern)
    sound = [f for f in p.plan if f.j % 2 and f.portion == portion]
    strides = [f for f in sound if any(g.j == f.j + 2 for g in sound)]
    mid = strides[len(strides) // 2]
    ph = mid.j / 2.0 + np.linspace(0.0, 1.0, 101)
    rows = (ph - p.span_start) * p.n
    return np.degrees(np.interp(rows, np.arange(p.table.shape[0]), p.table[:, 2]))


def _bovi_knee_deg(xls: Path, task: str) -> np.ndarray:
    """Bovi 2011's mean knee flexion (deg, 0-100 % of the cycle) for ``task``, the mean of
    its two age blocks (internal use: the file has no licence)."""
    xlrd = pytest.importorskip("xlrd", reason="xlrd reads Bovi 2011's .xls")
    sh = xlrd.open_workbook(str(xls)).sheet_by_name("Joint Rotations")
    col = [str(v) for v in sh.row_values(0)].index(task) + 1  # -SD, mean, +SD
    rows = [r for r in range(sh.nrows) if sh.cell_value(r, 0) == "Knee Flex/Extension"]
    assert len(rows) == 101
    return np.array([(float(sh.cell_value(r, col)) + float(sh.cell_value(r, col + 27))) / 2.0
                     for r in rows])


@pytest.mark.parametrize(("task", "portion"), [
    pytest.param("Ascending", "stairs_up", marks=pytest.mark.xfail(
        strict=True, reason="measured: RMSE 22.6 deg (r 0.70) > the 15 deg bar: the planned "
        "sound knee straightens to 0-10 deg in late stance (Bovi 19-20) and peaks at 93 deg "
        "at 80 % in swing (Bovi: 65 at 85 %)")),
    ("Descending", "stairs_down")])
def test_planned_sound_knee_on_stairs_is_near_bovi(shared_data: Path, stairs_up: om.OSLMuJoCo,
                                                   stairs_down: om.OSLMuJoCo, task: str,
                                                   portion: str) -> None:
    xls = shared_data / BOVI
    if not xls.is_file():
        pytest.skip(f"{xls} not found")
    dev = stairs_up if portion == "stairs_up" else stairs_down
    ours = _sound_stride_knee_deg(dev, portion)
    ref = _bovi_knee_deg(xls, task)
    rmse = float(np.sqrt(np.mean((ours - ref) ** 2)))
    print(f"{task}: planned sound knee vs Bovi 2011 mean: RMSE {rmse:.1f} deg, r "
          f"{np.corrcoef(ours, ref)[0, 1]:.2f}, peak {ours.max():.0f} at {ours.argmax()} % "
          f"(Bovi {ref.max():.0f} at {ref.argmax()} %)")
    assert rmse <= BOVI_RMSE_DEG


def _kneectl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=600, check=False)


@pytest.mark.parametrize(("args", "said"), [
    (["--device", "mujoco", "--terrain", "escalator"], "--terrain escalator: need one of"),
    (["--terrain", "stairs-up"], "--terrain stairs-up: only with --device mujoco"),
])
def test_cli_bad_terrain_is_one_line_exit_2(tmp_path: Path, args: list[str],
                                           said: str) -> None:
    r = _kneectl("run", *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert said in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_terrain_reaches_the_device(tmp_path: Path) -> None:
    out = tmp_path / "mj"
    r = _kneectl("run", "--device", "mujoco", "--terrain", "ramp-down", "--duration", "1",
                 "--out", str(out))
    assert r.returncode in (0, 3), r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["device"]["terrain"] == "ramp-down"
    s = json.loads((out / "summary.json").read_text())
    assert s["terrain_portions"]["truth_s"]["standing"] == pytest.approx(0.5, abs=0.01)
    assert math.isfinite(s["pelvis_min_height_m"])


def test_mujoco_doc_has_a_row_per_terrain() -> None:
    from kneectl.reports.mujoco import TERRAINS, terrain_config

    res = json.loads((Path(__file__).parents[1] / "docs" / "mujoco.json").read_text())
    assert [r["terrain"] for r in res["terrains"]] == list(TERRAINS)
    assert res["terrain_config"] == terrain_config()  # the parameters the text names
    kneectl_row = next(r for r in res["rows"] if r["controller"] == "kneectl")
    level = res["terrains"][0]
    # the level row is the kneectl and osl-fsm rows' runs
    assert (level["strides"], level["fell"]) == (kneectl_row["strides"], kneectl_row["fell"])
    fsm_row = next(r for r in res["rows"] if r["controller"] == "osl-fsm")
    assert (level["fsm_strides"], level["fsm_buckled"]) == (fsm_row["strides"],
                                                            fsm_row["buckled"])
    # the course: each of its runs has every stretch, in the course's order
    want = ["standing", "level", "ramp_up", "level", "stairs_up", "level", "stairs_down",
            "level", "ramp_down", "level"]
    for run in ("kneectl", "experimental", "osl_fsm"):
        segs = res["course"][run]["segments"]
        assert [g["portion"] for g in segs] == want, run
        assert res["course"][run]["buckled"] == any(g["buckles"] for g in segs), run


def test_swing_feet_clear_the_nosing(stairs_up: om.OSLMuJoCo, stairs_down: om.OSLMuJoCo) -> None:
    """The planned swing foot (heel and toe targets) stays above the highest surface under
    it, by the stairs' clearance at mid swing; and the solved pattern's foot sites (forward
    kinematics of its table) do not dip more than 2 cm into a step higher than the one it
    left, from 15 to 85 % of the swing (at its ends the foot is on its own tread or the
    next, within the pattern's reach)."""
    for dev in (stairs_up, stairs_down):
        p = dev.pattern
        assert isinstance(p, om.TerrainPattern)
        ter, g = p.terrain, p.g
        clear = ter.t.stair_clearance_m
        worst_mid = math.inf
        worst_solved = math.inf
        d = p.d
        for k in range(0, p.table.shape[0], 2):
            ph = p.span_start + k / p.n
            pelvis, _ = p.forward_m(ph)
            for f in (0, 1):
                land, nxt, u = p._landing(f, ph)
                if u < g.stance_share or not p._stairs(land, nxt):
                    continue
                w = (u - g.stance_share) / (1.0 - g.stance_share)
                heel, toe, stance = p._foot(f, u, ph)
                assert not stance
                lo_s, hi_s = pelvis + min(heel[0], toe[0]), pelvis + max(heel[0], toe[0])
                gap = min(heel[1], toe[1]) - ter.max_height_m(lo_s, hi_s)
                assert gap >= -1e-9, (ph, f, gap)
                if 0.4 <= w <= 0.6:
                    worst_mid = min(worst_mid, gap)
                if not 0.15 <= w <= 0.85:
                    continue
                # the solved pose's sites over the surface under each
                x = p.table[k]
                d.qpos[2] = x[0]
                for j, q in enumerate(p.jq):
                    d.qpos[q] = x[1 + j]
                d.qpos[p.knee_q] = p.planned_knee_rad(ph)
                p._couple()
                mujoco.mj_kinematics(p.m, d)
                for site in p.sites[f]:
                    s = pelvis - float(d.site_xpos[site][1])
                    if ter.height_m(s) > land.z_m + 0.01:  # a riser or nosing ahead
                        worst_solved = min(worst_solved,
                                           float(d.site_xpos[site][2]) - ter.height_m(s))
        assert worst_mid >= 0.8 * clear
        assert worst_solved >= -0.02  # inf: no site over a higher step (down the stairs)
