"""Trajectory Generator: table format, evaluation, streaming generator, building, CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from kneectl.errors import ConfigError
from kneectl.recognition.portion import Portion
from kneectl.resources import default_table_path
from kneectl.trajectory.build import TrainingCycle, build_table
from kneectl.trajectory.foot_model import cycle_pressures, split_heel_mp
from kneectl.trajectory.generator import TGOutput, TrajectoryGenerator, generate_batch
from kneectl.trajectory.table import (
    FALLBACK_ENTRY,
    NO_GAIT_EVENT,
    SPEED_CLAMPED,
    CompiledTable,
    Source,
    TableFile,
    load_table,
    table_json,
)

SRC = Source(name="synthetic", files=[], licence="test", citation="test", cycles=[])


def synthetic(cadence: float, amp: float) -> TrainingCycle:
    c = np.linspace(0, 1, 101)
    ang = amp * np.sin(np.pi * c) ** 2
    mom = 0.1 * np.cos(2 * np.pi * c)
    fz = np.where(c < 0.6, np.sin(np.pi * c / 0.6), 0.0)
    return TrainingCycle(f"syn{cadence}", "CTW", cadence, c, ang, mom,
                         cycle_pressures(c, fz, 0.6, 0.5))


@pytest.fixture
def table() -> CompiledTable:
    return CompiledTable(build_table([synthetic(90.0, 50.0), synthetic(120.0, 60.0)], [SRC]))


def test_time_equations_reproduce_training_curve(table: CompiledTable) -> None:
    for c in np.linspace(0.01, 0.99, 37):
        ph = int(c * 25)
        a, m, f = table.evaluate(Portion.CTW, ph, c * 25 - ph, 90.0)
        assert a == pytest.approx(50.0 * np.sin(np.pi * c) ** 2, abs=0.05)
        assert m == pytest.approx(0.1 * np.cos(2 * np.pi * c), abs=1e-3)
        assert f == 0


def test_speed_interpolates_between_bins_and_clamps_outside(table: CompiledTable) -> None:
    a90, _, _ = table.evaluate(Portion.CTW, 12, 0.5, 90.0)
    a120, _, _ = table.evaluate(Portion.CTW, 12, 0.5, 120.0)
    a105, _, f = table.evaluate(Portion.CTW, 12, 0.5, 105.0)
    assert a105 == pytest.approx(0.5 * (a90 + a120)) and f == 0
    a200, _, f = table.evaluate(Portion.CTW, 12, 0.5, 200.0)
    assert a200 == pytest.approx(a120) and f & SPEED_CLAMPED
    _, _, f = table.evaluate(Portion.CTW, 12, 0.5, 60.0)
    assert f & SPEED_CLAMPED


def test_portions_without_data_fall_back_never_to_zero(table: CompiledTable) -> None:
    a, _, f = table.evaluate(Portion.BTW, 12, 0.5, 90.0)
    assert f & FALLBACK_ENTRY and a == pytest.approx(table.evaluate(Portion.CTW, 12, 0.5, 90.0)[0])
    a, _, f = table.evaluate(Portion.STA, 12, 0.5, 90.0)  # holds phase 0
    assert f & FALLBACK_ENTRY and a == pytest.approx(table.evaluate(Portion.CTW, 0, 0.0, 90.0)[0])


def test_static_characteristics(table: CompiledTable) -> None:
    cyc = synthetic(90.0, 50.0)
    k = 30  # mid stance
    pos = cyc.cycle[k] * 25
    ph = int(pos)
    p = tuple(cyc.pressures[k])  # type: ignore[index]
    a, _, f = table.evaluate(Portion.CTW, ph, pos - ph, 90.0, p, "static")  # type: ignore[arg-type]
    assert f == 0 and a == pytest.approx(cyc.knee_angle_deg[k], abs=3.0)
    _, _, f = table.evaluate(Portion.CTW, ph, pos - ph, 90.0, None, "static")
    assert f  # no pressures: time equations, flagged


def test_generator_phase_from_heel_strikes(table: CompiledTable) -> None:
    fs = 100.0
    tg = TrajectoryGenerator(table, fs, "right")
    out = tg.step(int(Portion.CTW), False, float("nan"))
    assert out.flags & NO_GAIT_EVENT
    tg.step(int(Portion.CTW), True, 120.0)      # heel strike: stride 1 s at 120 steps/min
    for _ in range(50):  # 50 frames after the strike: half of the 100-frame stride
        o = tg.step(int(Portion.CTW), False, 120.0)
    assert o.cycle_fraction == pytest.approx(0.5)
    assert o.phase == 12
    a, _, _ = table.evaluate(Portion.CTW, 12, 0.5, 120.0)
    assert o.knee_angle_deg == pytest.approx(a)


def test_batch_against_an_independent_computation() -> None:
    """generate_batch on the packaged table against numpy's own evaluation of the table's
    polynomials: the cycle fraction from the strikes and cadence, the phase and tau, linear
    interpolation between the two speed bins around the cadence, and the knee floor."""
    t = load_table(default_table_path())
    ct = CompiledTable(t)
    fs, cad, stride = 100.0, 95.0, 120  # a stride of 1.263 s at 95 steps/min: 126.3 frames
    n = 400
    hs = np.zeros(n, dtype=bool)
    hs[[10, 10 + stride, 10 + 2 * stride]] = True
    # the table's own clock, without the packaged swing floor (tests/test_tg_user_timing.py
    # checks the floor and the user's timing)
    from kneectl.trajectory.config import TGConfig

    out = generate_batch(ct, fs, np.full(n, int(Portion.CTW)), hs, np.full(n, cad),
                         config=TGConfig())
    speeds = sorted({e.speed_steps_per_min for e in t.entries if e.portion == "CTW"})
    lo = max(s for s in speeds if s <= cad)
    hi = min(s for s in speeds if s >= cad)
    w = (cad - lo) / (hi - lo)
    coef = {(e.phase, e.speed_steps_per_min): e.time.angle for e in t.entries
            if e.portion == "CTW"}
    last = None
    checked = 0
    for k in range(n):
        if hs[k]:
            last = k
        if last is None:
            continue
        frac = (k - last) / fs * cad / 120.0
        if frac >= 1.0:  # past the expected stride: held (phase_overrun), not checked here
            continue
        ph = int(frac * 25)
        tau = frac * 25 - ph
        y = ((1 - w) * np.polyval(coef[(ph, lo)][::-1], tau)
             + w * np.polyval(coef[(ph, hi)][::-1], tau))
        assert out["phase"][k] == ph
        assert out["knee_angle_deg"][k] == pytest.approx(max(y, t.knee_floor_deg or 0.0),
                                                         abs=1e-9)
        checked += 1
    assert checked > 300
    # the interpolation between bins matters here: the two bins' angles differ
    gap = [abs(np.polyval(coef[(ph, lo)][::-1], 0.5) - np.polyval(coef[(ph, hi)][::-1], 0.5))
           for ph in range(25)]
    assert max(gap) > 1.0


def test_foot_model_split() -> None:
    h, m = split_heel_mp(np.array([1.0, 1.0, 1.0]), np.array([0.14, 0.45, 0.9]))
    assert h.tolist() == pytest.approx([1.0, 0.5, 0.0])
    assert (h + m).tolist() == pytest.approx([1.0, 1.0, 1.0])


def test_packaged_table_is_valid_and_licensed() -> None:
    t = load_table(default_table_path())
    assert all("CC BY" in s.licence for s in t.sources)
    assert t.n_phases == 25 and len(t.entries) >= 25
    assert not any(e.fallback for e in t.entries)


def test_bad_table_errors_name_file_and_field(tmp_path: Path) -> None:
    data = json.loads(default_table_path().read_text())
    data["entries"][0]["time"]["angle"] = [1.0]
    p = tmp_path / "t.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"t.json: field"):
        load_table(p)
    p.write_text("{")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_table(p)


def kneectl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=300)


def test_table_show_cli() -> None:
    r = kneectl("table", "show", "--portion", "CTW", "--phase", "3")
    assert r.returncode == 0, r.stderr
    assert "CC BY 4.0" in r.stdout and "entry CTW phase 3" in r.stdout


def test_trajectory_cli_on_bundled_sample(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from kneectl.resources import sample_path

    r = kneectl("trajectory", str(sample_path()), "--out", str(tmp_path), "--mass", "70")
    assert r.returncode == 0, r.stderr
    t = pq.read_table(tmp_path / "trajectory.parquet").to_pandas()
    for col in ("t", "portion", "phase", "cadence_steps_per_min", "knee_angle_deg",
                "knee_moment_nm_per_kg", "flags", "knee_moment_nm"):
        assert col in t.columns
    walking = t[t.portion == "CTW"]
    assert walking.knee_angle_deg.max() > 40 and walking.knee_angle_deg.min() < 15
    assert (tmp_path / "trajectory.png").exists()
    bad = kneectl("trajectory", str(sample_path()), "--out", str(tmp_path), "--mass", "-1")
    assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1


def test_trajectory_cli_on_c3d(tmp_path: Path, shared_data: Path) -> None:
    import pyarrow.parquet as pq

    r = kneectl("trajectory", str(shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"),
                "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    t = pq.read_table(tmp_path / "trajectory.parquet").to_pandas()
    assert t.t.iloc[1] - t.t.iloc[0] == pytest.approx(1 / 50)  # the C3D point clock
    assert "measured_knee_angle_deg" in t.columns
    cyc = t[(t.t >= 1.04) & (t.t < 2.0)]
    err = cyc.knee_angle_deg - cyc.measured_knee_angle_deg
    assert (err - err.mean()).abs().mean() < 5.0  # shape agrees (offset is the subject's)
    # the measured moment only where the right foot's stance is on a plate (1.04-2.00 s)
    assert cyc.measured_knee_moment_nm_per_kg.notna().mean() > 0.9
    assert t[t.t < 1.0].measured_knee_moment_nm_per_kg.isna().all()
    # the knee offset learned on the first complete stride, and the angle with it
    assert "knee offset learned on the first stride" in r.stdout
    shift = t.knee_angle_deg_first_stride_offset - t.knee_angle_deg
    assert float(shift.max() - shift.min()) < 1e-9 and abs(shift.iloc[0]) < 15


def test_a_standing_knee_moves_the_tgs_zero() -> None:
    """``standing_knee_deg`` (a standing calibration): the TG's knee angle is the same curve
    moved by the knee in quiet standing less the table's standing reference, exactly through
    stance (in swing the toe-clearance floor, tg.toml swing_peak_min_deg, scales less a curve
    already higher)."""
    from kneectl.apps.trajectory import run_trajectory
    from kneectl.resources import sample_path
    from kneectl.trajectory.knee_zero import table_standing_reference_deg

    ref = table_standing_reference_deg(load_table(default_table_path()))
    a = run_trajectory(sample_path(), None, "right", None, None)
    b = run_trajectory(sample_path(), None, "right", None, None, standing_knee_deg=ref + 4.5)
    d = b.out["knee_angle_deg"] - a.out["knee_angle_deg"]
    stance = a.out["phase"] < 13  # the first half of the cycle's 25 phases
    assert stance.mean() > 0.4 and np.allclose(d[stance], 4.5, atol=1e-9)
    assert np.all(d > 0.0) and np.all(d <= 4.5 + 1e-9)
    assert "knee offset +4.50 deg from the standing trial" in b.note
    assert "standing" not in a.note


def test_trajectory_cli_with_a_static_trial(tmp_path: Path, shared_data: Path) -> None:
    """``kneectl trajectory --standing STATIC.c3d``: the subject's Plug-in-Gait static trial
    gives the knee offset; a walking trial, or a file without the knee angles, is refused in
    one line."""
    import pyarrow.parquet as pq

    from kneectl.datasets.tg_cycles import c3d_standing_knee_deg
    from kneectl.trajectory.knee_zero import table_standing_reference_deg

    zoo = shared_data / "biomechzoo-turning-gait"
    walk, static = zoo / "Straight_HC033A10.c3d", zoo / "Static_HC033A01.c3d"
    r0 = kneectl("trajectory", str(walk), "--out", str(tmp_path / "a"))
    r1 = kneectl("trajectory", str(walk), "--out", str(tmp_path / "b"), "--standing", str(static))
    assert r0.returncode == 0 and r1.returncode == 0, r1.stderr
    a = pq.read_table(tmp_path / "a" / "trajectory.parquet").to_pandas()
    b = pq.read_table(tmp_path / "b" / "trajectory.parquet").to_pandas()
    want = (c3d_standing_knee_deg(static, "right")
            - table_standing_reference_deg(load_table(default_table_path())))
    d = (b.knee_angle_deg - a.knee_angle_deg).to_numpy()
    stance = a.phase.to_numpy() < 13
    assert stance.mean() > 0.4 and np.allclose(d[stance], want, atol=1e-9)
    assert f"knee offset {want:+.2f} deg from the standing trial" in r1.stdout
    bad = kneectl("trajectory", str(walk), "--out", str(tmp_path / "c"), "--standing",
                  str(shared_data / "c3d-org-gait-samples" / "gait-raw.c3d"))
    assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1
    assert "KneeAngles" in bad.stderr and "--standing" in bad.stderr
    folder = kneectl("trajectory", str(walk), "--out", str(tmp_path / "d"), "--standing",
                     str(tmp_path))
    assert folder.returncode == 2 and "--standing" in folder.stderr
    assert len(folder.stderr.strip().splitlines()) == 1


def test_table_build_cli(tmp_path: Path, shared_data: Path) -> None:
    out = tmp_path / "t.json"
    r = kneectl("table", "build", "--out", str(out), "bmclab", "--data", str(shared_data))
    assert r.returncode == 0, r.stderr
    assert load_table(out).entries
    r = kneectl("table", "build", "--out", str(out), "nope", "--data", str(shared_data))
    assert r.returncode != 0 and "unknown table source" in r.stderr


def test_packaged_table_matches_a_fresh_build(tmp_path: Path, shared_data: Path) -> None:
    out = tmp_path / "t.json"
    r = kneectl("table", "build", "--out", str(out), "--data", str(shared_data), "bmclab",
                "wbds")
    assert r.returncode == 0, r.stderr
    fresh = json.loads(out.read_text())
    shipped = json.loads(default_table_path().read_text())

    def same(a: object, b: object) -> bool:
        # equal up to the last bits of the regression (BLAS and NumPy versions differ)
        if isinstance(a, dict) and isinstance(b, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        if isinstance(a, list) and isinstance(b, list):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
        if isinstance(a, float) and isinstance(b, float):
            return abs(a - b) <= 1e-7 * max(1.0, abs(a), abs(b))
        return a == b

    assert same(fresh, shipped), "the packaged table is stale: run `make table`"


@pytest.fixture(scope="module")
def tg_res():  # type: ignore[no-untyped-def]
    from kneectl.evaluation.tg import tg_results

    from .conftest import SHARED_DATA

    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    return tg_results(SHARED_DATA)


def test_tg_validation_targets(tg_res) -> None:  # type: ignore[no-untyped-def]
    """The pre-registered targets (tg_validation.ANGLE_TARGET_DEG, MOMENT_TARGET,
    UNSEEN_ANGLE_TARGET_DEG) where they are met; the gait-lab moment (and the protocols where
    the TG does not beat a baseline) are reported as missed in docs/validation.md, not
    asserted with a loosened threshold."""
    from kneectl.evaluation.tg import (
        ANGLE_TARGET_DEG,
        MOMENT_TARGET,
        UNSEEN_ANGLE_TARGET_DEG,
    )

    st = tg_res.summary
    assert st["bovi_angle_tg_mean"] <= ANGLE_TARGET_DEG
    assert st["bovi_moment_tg_mean"] <= MOMENT_TARGET
    assert st["bovi_angle_tg_mean"] < st["bovi_angle_mean_mean"]
    assert st["cross_angle_shape_tg_mean"] <= ANGLE_TARGET_DEG
    assert st["cross_angle_tg_mean"] < min(st["cross_angle_mean_mean"],
                                           st["cross_angle_nearest_mean"])
    # gait-lab leave-one-subject-out, once the user's offset is removed: the shipped TG (the
    # packaged tg.toml's user_split timing, streamed) below both baselines. The table's own
    # clock no longer is once the Turn trials are in the pool (docs/validation.md says so)
    from kneectl.evaluation.tg import USER_TIMED, method_scores

    sc = {m.method: m for m in method_scores(tg_res.folds)}
    assert sc[USER_TIMED].shape_mean_deg <= ANGLE_TARGET_DEG
    assert sc[USER_TIMED].shape_mean_deg < min(sc["mean curve"].shape_mean_deg,
                                               sc["nearest curve"].shape_mean_deg)
    assert st["gaitlab_angle_shape_mean_mean"] == sc["mean curve"].shape_mean_deg
    # the shipped table on unseen gait-lab trials, with the user's offset
    assert st["unseen_first_stride_cycles"] >= 3 and st["unseen_standing_cycles"] >= 4
    assert st["unseen_first_stride_tg_worst"] <= UNSEEN_ANGLE_TARGET_DEG
    assert st["unseen_standing_tg_worst"] <= UNSEEN_ANGLE_TARGET_DEG
    assert st["unseen_standing_tg_mean"] < st["unseen_no_tg_mean"]
    # modelled cadences beat the clamped nearest entries (angle shape) on curves they were not
    # fitted to
    assert st["modelled_curves"] >= 5
    assert st["modelled_angle_modelled entries_mean"] < min(
        st["modelled_angle_clamped nearest entry (pooled)_mean"],
        st["modelled_angle_clamped nearest entry (per-cycle bins)_mean"])


def test_table_choice_scores_each_non_bmclab_subject_on_its_fold_curves(tg_res) -> None:  # type: ignore[no-untyped-def]
    """Issue 24's 'more people in the table', measured: one row per gait-lab subject outside
    BMClab, every curve of it scored by both tables and the mean curve, and the mean curve's
    RMSEs those of the LOSO folds (the same baseline)."""
    from kneectl.evaluation.tg import GAITLAB, TABLE_CHOICES

    folds = [f for f in tg_res.folds if f.protocol == GAITLAB]
    subjects = [s for s in dict.fromkeys(f.subject for f in folds) if not s.startswith("bmclab")]
    assert [tc.subject for tc in tg_res.table_choice] == subjects
    for tc in tg_res.table_choice:
        mine = [f for f in folds if f.subject == tc.subject]
        assert tc.curves == len(mine)
        for k in TABLE_CHOICES:
            assert len(tc.per_curve[k]) == tc.curves
            assert tc.rmse_deg[k] == pytest.approx(float(np.mean(tc.per_curve[k])))
        assert sorted(tc.per_curve["mean curve"]) == pytest.approx(
            sorted(f.angle["mean curve"] for f in mine))


def test_folds_leave_whole_subjects_out(tg_res) -> None:  # type: ignore[no-untyped-def]
    from kneectl.datasets.tg_cycles import subject_of

    assert subject_of("bmclab:walk1:R") == subject_of("bmclab:walk2:L") == "bmclab:pilot"
    assert subject_of("Straight_HC002D06.c3d:left:1.35-2.27s") == "HC002D"
    assert subject_of("bmclab:BiomecII2018_gait_n:limb") != "bmclab:pilot"
    protos = {f.protocol for f in tg_res.folds}
    assert len(protos) == 4
    bovi = [f for f in tg_res.folds if f.protocol.startswith("Bovi") and f.portion == "CTW"]
    # adult Natural and S (near duplicates) are both held out by the adult fold: neither is
    # predicted from a table holding the other, so their TG errors are not the in-sample ~0.6
    nat = next(f for f in bovi if f.label.endswith("adult:Natural"))
    s_ = next(f for f in bovi if f.label.endswith("adult:S"))
    assert nat.angle["TG"] > 1.5 and s_.angle["TG"] > 1.5


def test_baselines_on_a_synthetic_fold() -> None:
    from kneectl.evaluation.tg import _fold, _normative_table

    # amplitude linear in cadence: the inner CV picks a line, which predicts 100 steps/min
    train = [synthetic(90.0, 50.0), synthetic(110.0, 60.0), synthetic(130.0, 70.0)]
    held = synthetic(100.0, 55.0)
    tab = _normative_table(train)
    assert tab.table.speed_fit is not None
    assert next(i for i in tab.table.speed_fit if i.quantity == "angle").chosen.startswith(
        "linear k=1")
    f = _fold("syn", held, tab, train)
    rms = float(np.sqrt(np.mean(np.sin(np.pi * held.cycle) ** 4)))  # RMS of sin^2
    assert f.angle["TG"] < 0.1
    assert f.angle["nearest curve"] == pytest.approx(5.0 * rms, rel=1e-6)
    assert f.angle["mean curve"] == pytest.approx((60.0 - 55.0) * rms, rel=1e-6)
    assert f.moment["mean curve"] == pytest.approx(0.0, abs=1e-12)  # same moment everywhere
    assert f.angle_shape["nearest curve"] < f.angle["nearest curve"]


def test_schwartz_reader(shared_data: Path) -> None:
    from kneectl.datasets.normative import load_schwartz

    f = shared_data / "schwartz2008-speed-normative" / "Schwartz2008.xls"
    a = load_schwartz(f, 0.74)
    b = load_schwartz(f, 0.74 * 4)
    cad = np.array([c.cadence_steps_per_min for c in a])
    assert np.all(np.diff(cad) > 0)  # very slow ... very fast
    assert 110 < a[2].cadence_steps_per_min < 135  # free walking of a 10-year-old
    # cadence ~ L^-1/2: a leg four times as long halves every cadence, ratios unchanged
    assert np.allclose([c.cadence_steps_per_min for c in b], cad / 2)
    for c in a:
        assert c.cycle.size == 51 and c.cycle[0] == 0.0 and c.cycle[-1] == 1.0
        assert 0.55 <= c.foot_off_fraction <= 0.7
        assert 40 < c.knee_angle_deg.max() < 70  # swing flexion, degrees
        assert 0.9 < c.grf_vertical_bw.max() < 1.5  # body weights
    # sagittal moment (extension positive): extensor peak in loading response grows with speed
    early = [float(c.knee_moment_nm_per_kg[3:10].max()) for c in a]
    assert early[-1] > early[0] + 0.2


def test_normative_reader_errors_are_one_line(tmp_path: Path) -> None:
    from kneectl.datasets.normative import load_bovi, load_schwartz
    from kneectl.errors import InputError

    bad = tmp_path / "not.xls"
    bad.write_text("not a workbook")
    for reader in (load_bovi, load_schwartz):
        with pytest.raises(InputError, match="not.xls: cannot read the workbook"):
            reader(bad)


def test_inverse_dynamics_follows_plug_in_gait(shared_data: Path) -> None:
    from kneectl.evaluation.tg import inverse_dynamics_check

    for _, corr, mass_kg, _ in inverse_dynamics_check(shared_data):
        assert corr > 0.95
        assert 50.0 < mass_kg < 90.0  # an adult's mass: N·m over N·m/kg


def test_c3d_moment_reference_only_on_plates(shared_data: Path) -> None:
    from kneectl.datasets.c3d import read_c3d_trial
    from kneectl.datasets.tg_cycles import c3d_cycles

    f = shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"
    left = read_c3d_trial(f, "left")
    ok = left.moment_reference_valid()
    # left strikes 0.57 (plate 1), 1.52 (no plate), 2.48: only the first cycle is valid
    assert ok[(left.t >= 0.58) & (left.t < 1.52)].all()
    assert not ok[left.t >= 1.52].any() and not ok[left.t < 0.56].any()
    cycles = c3d_cycles(f)
    assert [c.knee_moment_nm_per_kg is not None for c in cycles] == [True, True, False]


def test_build_with_angle_only_and_partial_cycles() -> None:
    full = synthetic(100.0, 50.0)
    # the same motion recorded only over 0-70 % of the cycle, no moment, at another cadence
    c = full.cycle[full.cycle <= 0.7]
    part = TrainingCycle("part", "CTW", 110.0, c, 50.0 * np.sin(np.pi * c) ** 2, None, None)
    t = build_table([full, part], [SRC])
    ct = CompiledTable(t)
    at110 = [e for e in t.entries if e.speed_steps_per_min == 110.0]
    # no moment in the 110 bin: taken from the 100 bin, marked
    assert all(e.fallback and "moment from 100.0" in e.fallback for e in at110)
    # phases beyond 70 % had no samples: marked, never extrapolated from the last sample
    late = [e for e in at110 if e.phase >= 18]
    assert late and all("too few samples" in (e.fallback or "") for e in late)
    a, m, f = ct.evaluate(Portion.CTW, 5, 0.5, 110.0, None, "time")
    assert f & FALLBACK_ENTRY
    assert a == pytest.approx(50.0 * np.sin(np.pi * 5.5 / 25) ** 2, abs=0.05)
    assert m == pytest.approx(0.1 * np.cos(2 * np.pi * 5.5 / 25), abs=0.01)


def test_linear_variant_fits_per_binary_code() -> None:
    # a curve whose relation to the pressures changes with the contralateral foot's contact:
    # the FIG. 20-21 breakdown by binary code fits it where one linear law cannot
    c = np.linspace(0, 1, 401)
    fz = np.where(c < 0.6, np.sin(np.pi * c / 0.6), 0.0)
    p = cycle_pressures(c, fz, 0.6, 0.5)
    contra_on = (p[:, 2] + p[:, 3]) >= 0.02
    ang = np.where(contra_on, 40.0 * p[:, 0], 5.0 + 10.0 * p[:, 1])
    cyc = TrainingCycle("pw", "CTW", 100.0, c, ang, np.zeros_like(c), p)
    t = build_table([cyc], [SRC], n_phases=1, linear_variant=True, min_code_samples=5)
    e = t.entries[0]
    assert e.by_code is not None and len(e.by_code) >= 2
    ct = CompiledTable(t)
    err_static, err_linear = [], []
    for k in range(0, 401, 7):
        pr = tuple(float(v) for v in p[k])
        a_s, _, _ = ct.evaluate(Portion.CTW, 0, c[k], 100.0, pr, "static")  # type: ignore[arg-type]
        a_l, _, _ = ct.evaluate(Portion.CTW, 0, c[k], 100.0, pr, "linear")  # type: ignore[arg-type]
        err_static.append(abs(a_s - ang[k]))
        err_linear.append(abs(a_l - ang[k]))
    assert np.mean(err_linear) < 0.5 * np.mean(err_static)


def test_table_rejects_bad_binary_code(tmp_path: Path) -> None:
    data = json.loads(default_table_path().read_text())
    e = next(x for x in data["entries"] if x.get("by_code"))
    e["by_code"]["99"] = next(iter(e["by_code"].values()))
    p = tmp_path / "t.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="not a 4-bit code"):
        load_table(p)


def test_c3d_strikes_from_force_plates_match_events(shared_data: Path) -> None:
    from kneectl.datasets.c3d import read_c3d_trial

    f = shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"
    ev = read_c3d_trial(f, "right", "event")
    pl = read_c3d_trial(f, "right", "plates")
    assert pl.strike_source == "force-plate contacts"
    for side in ("left", "right"):
        assert pl.strikes[side].size >= 1
        for t in pl.strikes[side]:
            assert np.min(np.abs(ev.strikes[side] - t)) <= 1.0 / 50  # within a point frame


def test_trajectory_cli_on_c3d_without_events(tmp_path: Path, shared_data: Path) -> None:
    r = kneectl("trajectory", str(shared_data / "c3d-org-gait-samples" / "gait-raw.c3d"),
                "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "force-plate contacts" in r.stdout


def test_bmclab_single_limb_cycle(shared_data: Path) -> None:
    from kneectl.datasets.gait_input import load_bmclab_limb_cycle
    from kneectl.errors import InputError

    d = shared_data / "bmclab-bmc-gait"
    lc = load_bmclab_limb_cycle(d / "BiomecII2018_gait_n.txt")
    m = lc.motion
    assert "LE alone" in m.source  # the medial epicondyle marker is not rigid in _n
    assert 105 < 120.0 / m.period_s < 118  # steps/min
    assert 55 < lc.body_mass_kg < 90 and 0.55 < lc.foot_off_fraction < 0.68
    knee = np.degrees(m.cycle(m.phi_t) - m.cycle(m.phi_s))
    # a whole cycle: back near the strike's angle at the next strike, swing peak at 65-80 %
    assert abs(knee[-1] - knee[0]) < 5.0
    assert 0.65 < np.argmax(knee) / knee.size < 0.8
    with pytest.raises(InputError, match="ends before the next heel strike"):
        load_bmclab_limb_cycle(d / "BiomecII2018_gait_d.txt")


def _gate_tg(table: CompiledTable) -> TrajectoryGenerator:
    return TrajectoryGenerator(table, 100.0, "right")


def test_contact_gate_holds_stance_until_the_foot_unloads(table: CompiledTable) -> None:
    from kneectl.trajectory.table import STANCE_HELD, SWING_EARLY

    tg = _gate_tg(table)
    por = int(Portion.CTW)
    # stride 1 s at 120 steps/min: 100 frames; the foot stays loaded for 150 frames in single
    # support (a long stop on the prosthesis): the phase waits at terminal stance
    tg.step(por, True, 120.0, None, (True, False), 1.0)
    fr = [tg.step(por, False, 120.0, None, (True, False), 1.0) for _ in range(149)]
    assert fr[-1].cycle_fraction == pytest.approx(0.45, abs=1e-6)
    assert fr[-1].flags & STANCE_HELD and not fr[30].flags & STANCE_HELD
    # the other foot lands: pre-swing only as far as the prosthetic foot unloads
    half = [tg.step(por, False, 120.0, None, (True, True), 0.5) for _ in range(30)]
    assert half[-1].cycle_fraction == pytest.approx(0.45 + 0.15 * 0.5, abs=1e-6)
    back = tg.step(por, False, 120.0, None, (True, True), 0.9)  # the weight comes back
    assert back.cycle_fraction == pytest.approx(0.45 + 0.15 * 0.1, abs=1e-6)
    # toe-off before the end of stance: the swing starts at the stance's end
    off = tg.step(por, False, 120.0, None, (False, True), 0.0)
    assert off.cycle_fraction == pytest.approx(0.6) and off.flags & SWING_EARLY
    nxt = tg.step(por, False, 120.0, None, (False, True), 0.0)
    assert nxt.cycle_fraction == pytest.approx(0.61)


def test_contact_gate_landing_and_cadence_rejection(table: CompiledTable) -> None:
    from kneectl.trajectory.table import CADENCE_REJECTED, STRIKE_FROM_CONTACT

    tg = _gate_tg(table)
    por = int(Portion.CTW)
    tg.step(por, True, 120.0, None, (True, False), 1.0)
    for _ in range(40):
        tg.step(por, False, 120.0, None, (True, True), 1.0)
    for _ in range(55):
        o = tg.step(por, False, 120.0, None, (False, True), 0.0)
    assert 0.9 < o.cycle_fraction < 1.0
    # the foot lands without a detected heel strike, in terminal swing: a new cycle
    land = tg.step(por, False, 120.0, None, (True, True), 0.2)
    assert land.cycle_fraction == 0.0 and land.flags & STRIKE_FROM_CONTACT
    # two strikes 50 ms apart give 1200 steps/min: rejected, the last plausible one is used
    o = tg.step(por, False, 1200.0, None, (True, True), 0.5)
    assert o.flags & CADENCE_REJECTED and o.cadence_steps_per_min == 120.0
    assert o.cycle_fraction == pytest.approx(0.01)


def test_no_swing_after_a_stance_that_never_took_the_landing_load(
        table: CompiledTable) -> None:
    """A heel strike found in the noise of a foot in the air (its load stays below
    ``landing_load``) starts a cycle, but no second swing: the knee stays at its stance
    angle for the real landing. A real stance (the foot loaded) then swings as before."""
    tg = _gate_tg(table)
    por = int(Portion.CTW)
    tg.step(por, True, 120.0, None, (True, False), 0.1)
    for _ in range(20):
        tg.step(por, False, 120.0, None, (True, True), 0.1)
    for _ in range(30):
        o = tg.step(por, False, 120.0, None, (False, True), 0.05)
        assert o.cycle_fraction <= tg.stance
    tg.step(por, True, 120.0, None, (True, False), 0.8)
    for _ in range(30):
        tg.step(por, False, 120.0, None, (True, True), 0.9)
    o = tg.step(por, False, 120.0, None, (False, True), 0.05)
    assert o.cycle_fraction >= tg.stance


def test_the_clock_does_not_carry_an_unconfirmed_stance_into_swing(
        table: CompiledTable) -> None:
    """A strike in the air, its contact gone again with no toe-off accepted (stress noise5 on
    GaCo01_01: the clock then ran the knee to 58 deg of swing flexion just as the real foot
    landed): the fraction waits at terminal stance, the knee near extension."""
    from kneectl.trajectory.table import STANCE_HELD

    por = int(Portion.CTW)
    tg = _gate_tg(table)
    tg.step(por, True, 120.0, None, (True, False), 0.05)
    for _ in range(10):
        tg.step(por, False, 120.0, None, (True, False), 0.05)
    # the contact ends; for a whole stride the clock alone would reach 0.11 + 0.99
    fr = [tg.step(por, False, 120.0, None, (False, False), 0.0) for _ in range(89)]
    assert fr[20].cycle_fraction == pytest.approx(0.31) and not fr[20].flags & STANCE_HELD
    assert all(o.cycle_fraction == pytest.approx(0.45, abs=1e-6) and o.flags & STANCE_HELD
               for o in fr[40:])
    # a stance that carried weight and toed off early swings as before (SWING_EARLY)
    tg = _gate_tg(table)
    tg.step(por, True, 120.0, None, (True, False), 0.9)
    for _ in range(30):
        tg.step(por, False, 120.0, None, (True, False), 0.9)
    o = tg.step(por, False, 120.0, None, (False, False), 0.0)
    assert o.cycle_fraction == pytest.approx(0.6)


def test_single_noisy_samples_are_no_stance(table: CompiledTable) -> None:
    """A strike in the noise of a foot in the air whose load reaches the landing load only in
    single samples (5 % sensor noise: stress variant noise5, which buckled 9 of 12 further
    records) starts no second swing; ``landing_hold_s`` of load does."""
    por = int(Portion.CTW)
    for run, swings in ((1, False), (4, False), (5, True)):
        tg = _gate_tg(table)
        tg.step(por, True, 120.0, None, (True, False), 0.1)
        for k in range(40):  # noisy contact: `run` samples above the landing load, then below
            ld = 0.3 if k % 10 < run else 0.05
            tg.step(por, False, 120.0, None, (True, True), ld)
        o = tg.step(por, False, 120.0, None, (False, True), 0.05)
        assert (o.cycle_fraction >= tg.stance) is swings, run


def test_no_swing_before_the_shortest_stance(table: CompiledTable) -> None:
    """A toe-off sooner than ``min_stance_s`` after the strike (here 0.14 s, a fully loaded
    foot that then unloads: a strike and a toe-off found in 5 % sensor noise, the stress
    variant noise5) starts no swing until ``min_stance_s`` has passed; at 0.25 s it does."""
    for min_stance_s, swings_at in ((0.25, 25), (0.0, 14)):
        tg = TrajectoryGenerator(table, 100.0, "right", min_stance_s=min_stance_s)
        por = int(Portion.CTW)
        tg.step(por, True, 120.0, None, (True, False), 0.1)
        fr = [tg.step(por, False, 120.0, None, (True, False), 0.9) for _ in range(13)]
        fr += [tg.step(por, False, 120.0, None, (False, True), 0.05) for _ in range(20)]
        first = next(k for k, o in enumerate(fr) if o.cycle_fraction >= tg.stance) + 1
        assert first == swings_at, (min_stance_s, first)
    with pytest.raises(ValueError, match="min_stance_s"):
        TrajectoryGenerator(table, 100.0, "right", min_stance_s=-1.0)


def test_align_knee_zero_matches_late_stance_extension() -> None:
    from kneectl.trajectory.build import align_knee_zero, terminal_stance_extension_deg

    a = [synthetic(100.0, 50.0), synthetic(110.0, 55.0)]
    b = [dataclasses.replace(c, label=c.label + "b",
                             knee_angle_deg=c.knee_angle_deg + 7.0) for c in a]
    cycles, offsets = align_knee_zero([a, b])
    assert offsets[0] == 0.0 and offsets[1] == pytest.approx(-7.0)
    assert terminal_stance_extension_deg(cycles[2:]) == pytest.approx(
        terminal_stance_extension_deg(a))
    assert np.allclose(cycles[2].knee_angle_deg, a[0].knee_angle_deg)
    assert cycles[2].knee_moment_nm_per_kg is b[0].knee_moment_nm_per_kg  # untouched
    with pytest.raises(ValueError, match="no level-walking cycle"):
        align_knee_zero([a, [dataclasses.replace(a[0], portion="CGU")]])


def test_table_build_align_knee_zero_cli(tmp_path: Path, shared_data: Path) -> None:
    out = tmp_path / "t.json"
    r = kneectl("table", "build", "--out", str(out), "bmclab", "bovi", "--align-knee-zero",
                "--data", str(shared_data))
    assert r.returncode == 0, r.stderr
    src = {s.name.split(",")[0]: s.knee_offset_deg for s in load_table(out).sources}
    assert src["BMClab BMC repository"] == 0.0
    assert -10.0 < src["Bovi et al. 2011 (Gait & Posture 33:6-13)"] < -4.0


def test_knee_floor_and_user_offset() -> None:
    from kneectl.trajectory.table import KNEE_FLOORED

    c = np.linspace(0, 1, 101)
    cyc = TrainingCycle("neg", "CTW", 100.0, c, 40.0 * np.sin(np.pi * c) ** 2 - 8.0,
                        np.zeros_like(c), None)
    t = build_table([cyc], [SRC])
    assert t.knee_floor_deg == 0.0
    a, _, f = CompiledTable(t).evaluate(Portion.CTW, 0, 0.0, 100.0)
    assert a == 0.0 and f & KNEE_FLOORED  # -8 deg in the data: floored, flagged
    a, _, f = CompiledTable(t, knee_offset_deg=-3.0).evaluate(Portion.CTW, 0, 0.0, 100.0)
    assert a == -3.0 and f & KNEE_FLOORED  # the floor moves with the user's zero
    a, _, f = CompiledTable(t, knee_offset_deg=2.0).evaluate(Portion.CTW, 12, 0.5, 100.0)
    assert a == pytest.approx(40.0 * np.sin(np.pi * 12.5 / 25) ** 2 - 8.0 + 2.0, abs=0.05)
    assert not f & KNEE_FLOORED
    none = CompiledTable(t.model_copy(update={"knee_floor_deg": None}))
    assert none.evaluate(Portion.CTW, 0, 0.0, 100.0)[0] == pytest.approx(-8.0, abs=0.05)


def test_packaged_table_never_commands_hyperextension() -> None:
    ct = CompiledTable(load_table(default_table_path()))
    angles = [ct.evaluate(Portion.CTW, ph, tau, cad)[0] for ph in range(25)
              for tau in (0.0, 0.5, 0.99) for cad in (70.0, 84.0, 100.0, 113.0, 126.0, 150.0)]
    assert min(angles) >= 0.0 and max(angles) > 40.0


def test_knee_offset_from_strides_streaming_equals_batch() -> None:
    from kneectl.trajectory.knee_zero import StrideOffsetLearner, offset_from_strides

    rng = np.random.default_rng(1)
    n = 500
    table_deg = 30 + 20 * np.sin(np.arange(n) / 15.0)
    measured = table_deg + 4.5 + rng.normal(0, 1, n)
    hs = np.zeros(n, dtype=bool)
    hs[[20, 130, 245, 360]] = True
    ln = StrideOffsetLearner(n_strides=2)
    out = [ln.update(float(measured[k]), float(table_deg[k]), bool(hs[k])) for k in range(n)]
    assert np.isnan(out[244]) and np.isfinite(out[245])  # learned at the third strike
    assert out[245] == pytest.approx(offset_from_strides(measured[20:245], table_deg[20:245]),
                                     abs=1e-12)
    assert out[-1] == out[245] and abs(out[-1] - 4.5) < 0.3
    with pytest.raises(ValueError):
        StrideOffsetLearner(0)


def test_knee_offset_from_standing() -> None:
    from kneectl.trajectory.knee_zero import offset_from_standing, table_standing_reference_deg

    c = np.linspace(0, 1, 101)
    ang = 5.0 + 40.0 * np.sin(np.pi * c) ** 8  # least angle 5 deg, away from late stance's end
    t = build_table([TrainingCycle("s", "CTW", 100.0, c, ang, np.zeros_like(c), None)], [SRC])
    ref = table_standing_reference_deg(t)
    lo = float(ang[(c >= 0.3) & (c <= 0.55)].min())
    assert ref == pytest.approx(lo, abs=0.1)
    assert offset_from_standing(-2.0, t) == pytest.approx(-2.0 - ref)
    with pytest.raises(ValueError):
        offset_from_standing(float("nan"), t)


def test_tg_config_knee_field(tmp_path: Path) -> None:
    from kneectl.trajectory.config import load_tg_config

    assert load_tg_config().knee.offset_deg == 0.0
    p = tmp_path / "tg.toml"
    p.write_text("[knee]\noffset_deg = 99.0\n")
    with pytest.raises(ConfigError, match="offset_deg"):
        load_tg_config(p)


def test_speed_model_recovers_a_known_slope() -> None:
    from kneectl.trajectory.build import (
        dimensionless_cadence,
        fit_speed_model,
        modelled_cycles,
        pooled_cycle,
    )

    c = np.linspace(0, 1, 101)
    shape = np.sin(np.pi * c) ** 2
    xs = [0.3, 0.4, 0.55, 0.7]
    curves = [TrainingCycle(f"v{x}", "CTW", 100.0, c, 10.0 + 30.0 * x * shape,
                            0.2 * x * np.cos(2 * np.pi * c), None) for x in xs]
    m = fit_speed_model(curves, xs, "syn", "test")
    assert np.allclose(m.angle_slope_deg, 30.0 * np.interp(m.grid, c, shape), atol=0.05)
    base = pooled_cycle([curves[1]], "base")
    leg = 0.9
    x0 = dimensionless_cadence(base.cadence_steps_per_min, leg)
    target = 100.0 * 0.55 / x0 * x0  # any cadence; check against the linear law
    (mod,) = modelled_cycles(base, m, [target], leg)
    d = dimensionless_cadence(target, leg) - x0
    assert np.allclose(mod.knee_angle_deg, base.knee_angle_deg
                       + 30.0 * np.interp(base.cycle, c, shape) * d, atol=0.05)


def test_packaged_table_modelled_entries_are_marked() -> None:
    t = load_table(default_table_path())
    assert t.speed_model is not None
    speeds = sorted({e.speed_steps_per_min for e in t.entries if e.portion == "CTW"})
    assert speeds[0] <= 84.0 and speeds[-1] >= 126.0
    mod = set(t.speed_model.modelled_speeds_steps_per_min)
    for e in t.entries:
        assert (e.modelled is not None) == (e.speed_steps_per_min in mod)
    assert t.speed_model.measured_speed_steps_per_min not in mod
    r = kneectl("table", "show", "--portion", "CTW", "--phase", "0")
    assert r.returncode == 0 and "(modelled)" in r.stdout and "speed model" in r.stdout


def test_user_table_takes_the_offset_from_the_config(table: CompiledTable) -> None:
    from kneectl.trajectory.config import KneeZeroConfig, TGConfig
    from kneectl.trajectory.knee_zero import user_table

    t = table.table
    base = CompiledTable(t).evaluate(Portion.CTW, 12, 0.5, 100.0)[0]
    cfg = TGConfig(knee=KneeZeroConfig(offset_deg=4.0))
    assert user_table(t, cfg).evaluate(Portion.CTW, 12, 0.5, 100.0)[0] == pytest.approx(base + 4.0)
    assert (user_table(t, cfg, -1.0).evaluate(Portion.CTW, 12, 0.5, 100.0)[0]
            == pytest.approx(base - 1))


def test_tg_report_section_in_sync(tg_res) -> None:  # type: ignore[no-untyped-def]
    """docs/validation.md's TG section is what the code computes now (regenerate with `make
    validate` when this fails)."""
    from kneectl.reports.tg import render_tg
    from kneectl.reports.validation import committed_section

    doc = (Path(__file__).resolve().parents[1] / "docs" / "validation.md").read_text()
    fresh = "\n".join(render_tg(tg_res)).strip()
    committed = committed_section(doc, "tg")
    assert committed is not None, "docs/validation.md has no section 'tg'"
    assert "\n".join(committed).strip() == fresh, (
        "docs/validation.md's TG section is stale: run `make validate`")


def test_table_takes_the_portion_enum_not_its_name(table: CompiledTable) -> None:
    from kneectl.trajectory.table import FLAG_NAMES, TGFlag, flag_names

    # the PRM's integer code of a portion finds the same cell as the enum member
    assert table.evaluate(2, 12, 0.5, 90.0) == table.evaluate(Portion.CTW, 12, 0.5, 90.0)
    with pytest.raises(TypeError, match="Portion"):
        table.evaluate("CTW", 12, 0.5, 90.0)  # type: ignore[arg-type]
    assert all(isinstance(k, Portion) for k, _ in table.cells)
    # TG flags: one IntFlag; the names and the plain-int aliases derive from it
    assert TGFlag(SPEED_CLAMPED | FALLBACK_ENTRY) == TGFlag.SPEED_CLAMPED | TGFlag.FALLBACK_ENTRY
    assert type(SPEED_CLAMPED) is int
    assert flag_names(int(TGFlag.NO_CADENCE | TGFlag.STRIKE_FROM_LOAD)) == \
        "no_cadence|strike_from_load"
    assert list(FLAG_NAMES) == [int(f) for f in TGFlag]


# --- the speed dimension by regression, chosen by inner CV (docs/trajectory.md) ------------


def _noisy_curves(rng: np.random.Generator, slope_deg: float, noise_deg: float,
                  cadences: Sequence[float] = tuple(np.linspace(85.0, 135.0, 8)),
                  subject: str = "s") -> list[TrainingCycle]:
    """Curves whose angle changes by ``slope_deg`` x sin^2 per steps/min around 110, plus a
    smooth random error of four harmonics per curve (the between-curve scatter)."""
    c = np.linspace(0, 1, 101)
    out = []
    for cad in cadences:
        e = sum(rng.standard_normal() * np.sin((h + 1) * np.pi * c) for h in range(4))
        e = e * noise_deg / 2
        ang = (40 * np.sin(np.pi * c) ** 2 + slope_deg * (cad - 110) * np.sin(np.pi * c) ** 2
               + e)
        mom = 0.1 * np.cos(2 * np.pi * c) + 0.005 * e
        out.append(TrainingCycle(f"{subject}:{cad:.1f}", "CTW", float(cad), c, ang, mom, None))
    return out


def _table_slope(t: TableFile, lo: float = 95.0, hi: float = 125.0) -> float:
    """The table's angle change per steps/min at mid-stance of the cycle (phase 12, tau 0.5),
    divided by sin^2 there (the synthetic effect's shape)."""
    ct = CompiledTable(t)
    a = [ct.evaluate(Portion.CTW, 12, 0.5, x)[0] for x in (lo, hi)]
    return (a[1] - a[0]) / (hi - lo) / float(np.sin(np.pi * 0.5) ** 2)


def test_speed_fit_recovers_a_linear_cadence_effect() -> None:
    rng = np.random.default_rng(1)
    t = build_table(_noisy_curves(rng, 0.3, 0.5), [SRC])
    assert t.speed_fit is not None
    info = {i.quantity: i for i in t.speed_fit}
    assert info["angle"].chosen.startswith("linear k=1")
    assert info["angle"].grouping == "speed bin" and info["angle"].inner_folds == 8
    # the true slope within the scatter's uncertainty (about 0.01 per steps/min here), and
    # the plain least-squares line through the curves
    cs = _noisy_curves(np.random.default_rng(1), 0.3, 0.5)
    x = np.array([c.cadence_steps_per_min for c in cs])
    y = np.array([np.interp(0.5, c.cycle, c.knee_angle_deg) for c in cs])
    assert _table_slope(t) == pytest.approx(0.3, rel=0.1)
    assert _table_slope(t) == pytest.approx(float(np.polyfit(x, y, 1)[0]), rel=0.02)
    # the line beat the constant and the per-bin fits in the inner CV
    sc = info["angle"].scores
    assert sc[info["angle"].chosen] < min(sc["constant"], sc["bins"])


def test_speed_fit_selects_the_constant_for_pure_noise() -> None:
    """No cadence effect, only between-curve scatter: the constant is the inner CV's most
    frequent choice, and the table's slopes are shrunk toward 0 against plain lines."""
    from collections import Counter

    choices: Counter[str] = Counter()
    tab_slopes, ols_slopes = [], []
    for seed in range(20):
        cs = _noisy_curves(np.random.default_rng(seed), 0.0, 2.0)
        t = build_table(cs, [SRC])
        assert t.speed_fit is not None
        chosen = next(i for i in t.speed_fit if i.quantity == "angle").chosen
        choices[chosen] += 1
        tab_slopes.append(abs(_table_slope(t)))
        if chosen == "constant":  # every bin holds the same curve
            assert tab_slopes[-1] == pytest.approx(0.0, abs=1e-9)
        x = np.array([c.cadence_steps_per_min for c in cs])
        y = np.array([np.interp(0.5, c.cycle, c.knee_angle_deg) for c in cs])
        ols_slopes.append(abs(float(np.polyfit(x, y, 1)[0])))
    assert choices.most_common(1)[0][0] == "constant", choices
    assert choices["constant"] >= 8
    assert np.mean(tab_slopes) < 0.5 * np.mean(ols_slopes)


def test_speed_fit_extrapolates_only_when_chosen_and_marks_it() -> None:
    rng = np.random.default_rng(1)
    t = build_table(_noisy_curves(rng, 0.3, 0.5), [SRC])
    assert t.speed_fit is not None
    chosen = next(i for i in t.speed_fit if i.quantity == "angle").chosen
    speeds = sorted({e.speed_steps_per_min for e in t.entries})
    extra = [e for e in t.entries if e.modelled]
    if chosen.endswith("extrapolated"):
        assert speeds[0] == pytest.approx(65.0) and speeds[-1] == pytest.approx(155.0)
        assert extra and all("inner CV" in (e.modelled or "") for e in extra)
        assert {e.n_cycles for e in extra} == {0}
        ct = CompiledTable(t)
        # inside the extrapolated span: the line, not flagged; beyond it: clamped and flagged
        a140, _, f = ct.evaluate(Portion.CTW, 12, 0.5, 145.0)
        a125 = ct.evaluate(Portion.CTW, 12, 0.5, 125.0)[0]
        assert (a140 - a125) / 20.0 == pytest.approx(_table_slope(t), rel=1e-6) and f == 0
        assert ct.evaluate(Portion.CTW, 12, 0.5, 170.0)[2] & SPEED_CLAMPED
    else:
        assert not extra and speeds[0] == pytest.approx(85.0)
    # a clamped choice: no extrapolation entries
    for seed in range(20):
        t0 = build_table(_noisy_curves(np.random.default_rng(seed), 0.0, 2.0), [SRC])
        assert t0.speed_fit is not None
        if not any(i.chosen.endswith("extrapolated") for i in t0.speed_fit):
            assert not [e for e in t0.entries if e.modelled]
            break
    else:
        raise AssertionError("no clamped choice in 20 noise sets")


def test_speed_fit_inner_folds_by_subject_and_too_few_folds() -> None:
    rng = np.random.default_rng(3)
    cs = []
    for j, subj in enumerate(("a", "b", "c", "d")):
        cs += _noisy_curves(rng, 0.3, 0.5, (95.0 + 10 * j, 100.0 + 10 * j), subject=subj)
    t = build_table(cs, [SRC], group_of=lambda c: c.label.split(":")[0])
    assert t.speed_fit is not None
    info = t.speed_fit[0]
    assert info.grouping == "subject" and info.inner_folds == 4
    assert info.chosen.startswith("linear")
    # two bins: no evidence either way, the per-bin fits stay and the choice says so
    two = build_table([synthetic(90.0, 50.0), synthetic(120.0, 60.0)], [SRC])
    assert two.speed_fit is not None
    assert {(i.chosen, i.grouping) for i in two.speed_fit} == {("bins", "none")}
    bins = build_table([synthetic(90.0, 50.0), synthetic(120.0, 60.0)], [SRC], speed_fit="bins")
    assert [e.time for e in bins.entries] == [e.time for e in two.entries]
    assert bins.speed_fit is None
    with pytest.raises(ValueError, match="speed_fit"):
        build_table(cs, [SRC], speed_fit="nearest")
    # the choice is part of the file and survives a round trip; files without it still load
    again = TableFile.model_validate_json(table_json(t))
    assert again.speed_fit == t.speed_fit
    assert '"speed_fit"' not in table_json(bins)
    from kneectl.apps.trajectory import show

    text = show(t)
    assert "speed fit CTW angle: linear" in text and "4 folds by subject" in text
    assert "too few to choose" in show(two)


def test_speed_fit_config_is_data_and_validated(tmp_path: Path) -> None:
    from kneectl.trajectory.config import load_tg_config

    b = load_tg_config().build
    assert b.slope_shrinkage == [0.25, 0.5, 0.75, 1.0]
    assert b.extrapolation_steps_per_min == 20.0
    bad = tmp_path / "tg.toml"
    bad.write_text("[build]\nslope_shrinkage = [0.5, 1.5]\n")
    with pytest.raises(ConfigError, match=r"tg.toml: field 'build'"):
        load_tg_config(bad)


def test_no_swing_without_the_thigh_swinging(table: CompiledTable) -> None:
    """A foot lifted while the thigh stands still or moves back (GaCo07_01 at 95 kg, 49.5 s:
    a 0.19 s "swing" after a 0.36 s stance, the thigh moving back at 0.9 rad/s; the swing
    started on it put the knee at 51 deg when the foot came down under the body) starts no
    swing: the fraction waits at terminal stance. The swing starts once the thigh swings
    forward at ``toe_off_thigh_rate_rad_s`` in two samples in a row, within
    ``toe_off_thigh_window_s`` of the contact's end; without a rate (NaN) as before."""
    from kneectl.trajectory.table import STANCE_HELD

    por = int(Portion.CTW)

    def lifted(rate: float) -> TrajectoryGenerator:
        tg = _gate_tg(table)
        tg.step(por, True, 120.0, None, (True, False), 0.9, rate)
        for _ in range(40):
            tg.step(por, False, 120.0, None, (True, True), 0.9, rate)
        return tg

    for rate, starts in ((-0.9, False), (0.0, False), (0.29, False), (0.3, True),
                         (2.0, True), (math.nan, True)):
        tg = lifted(rate)
        fr = [tg.step(por, False, 120.0, None, (False, True), 0.0, rate) for _ in range(20)]
        if starts:
            assert fr[0].cycle_fraction == pytest.approx(0.6), rate
            assert fr[-1].cycle_fraction > 0.6, rate
        else:
            assert all(o.cycle_fraction <= 0.45 for o in fr), rate
            assert all(o.cycle_fraction == pytest.approx(0.45, abs=1e-6)
                       and o.flags & STANCE_HELD for o in fr[5:]), rate
            # beyond the window (0.1 s = 10 samples) the thigh's swing starts none: the foot
            # is coming down again
            tg.step(por, False, 120.0, None, (False, True), 0.0, 1.5)
            o = tg.step(por, False, 120.0, None, (False, True), 0.0, 1.5)
            assert o.cycle_fraction == pytest.approx(0.45, abs=1e-6), rate
            # within it: one noisy sample above the threshold is no swing; two in a row are
            tg = lifted(rate)
            fr = [tg.step(por, False, 120.0, None, (False, True), 0.0, rate) for _ in range(5)]
            o = tg.step(por, False, 120.0, None, (False, True), 0.0, 1.5)
            assert o.cycle_fraction <= 0.45, rate
            o = tg.step(por, False, 120.0, None, (False, True), 0.0, rate)
            assert o.cycle_fraction <= 0.45, rate
            tg.step(por, False, 120.0, None, (False, True), 0.0, 1.5)
            o = tg.step(por, False, 120.0, None, (False, True), 0.0, 1.5)
            assert o.cycle_fraction == pytest.approx(0.6), rate
    # pre-swing had begun (the foot unloading in double support) when the foot left with the
    # thigh moving back: the phase goes back to terminal stance (the set point's rate limit
    # ramps the knee there) so that the foot comes down on a straight knee
    tg = _gate_tg(table)
    tg.step(por, True, 120.0, None, (True, False), 0.9, 2.0)
    for _ in range(40):
        tg.step(por, False, 120.0, None, (True, False), 0.9, 2.0)
    pre = [tg.step(por, False, 120.0, None, (True, True), ld, -0.5)
           for ld in np.linspace(0.9, 0.1, 10)]
    assert pre[-1].cycle_fraction > 0.55
    o = tg.step(por, False, 120.0, None, (False, True), 0.0, -0.5)
    assert o.cycle_fraction == pytest.approx(0.45, abs=1e-6) and o.flags & STANCE_HELD
    with pytest.raises(ValueError, match="toe_off_thigh_rate_rad_s"):
        TrajectoryGenerator(table, 100.0, "right", toe_off_thigh_rate_rad_s=math.inf)
    with pytest.raises(ValueError, match="toe_off_thigh_window_s"):
        TrajectoryGenerator(table, 100.0, "right", toe_off_thigh_window_s=-1.0)


def test_gyro_check_tolerance_is_below_the_swing_threshold() -> None:
    """A gyro bias the plausibility check lets pass must leave a still thigh below the TG's
    swing threshold (safety.toml [thigh_gyro] against tg.toml [gate])."""
    from kneectl.runtime.safety import load_safety_config
    from kneectl.trajectory.config import load_tg_config

    assert (load_safety_config().thigh_gyro.agreement_tolerance_rad_s
            < load_tg_config().gate.toe_off_thigh_rate_rad_s)


def test_sign_flip_test_is_the_exact_paired_permutation_test() -> None:
    from kneectl.evaluation.tg import sign_flip_p

    # hand-countable: four positive differences, one pattern in eight is as extreme each way
    assert sign_flip_p(np.array([1.0, 1.0, 1.0, 1.0])) == 0.125
    assert sign_flip_p(np.array([1.0, -1.0, 1.0, -1.0])) == 1.0
    assert sign_flip_p(np.zeros(5)) == 1.0
    assert np.isnan(sign_flip_p(np.array([np.nan])))
    x = np.random.default_rng(7).normal(0.4, 1.0, 13)
    # above one chunk of patterns (2**16) too: 18 differences
    y = np.random.default_rng(8).normal(0.3, 1.0, 18)
    stats = pytest.importorskip("scipy.stats")
    for v in (x, y):
        ref = stats.permutation_test((v,), np.mean, permutation_type="samples",
                                     n_resamples=np.inf, alternative="two-sided").pvalue
        assert sign_flip_p(v) == pytest.approx(ref, rel=1e-12)


def test_sign_flip_beyond_enumeration_counts_every_pattern() -> None:
    """Beyond 24 differences the patterns are counted by meeting in the middle: the same
    p-values as the enumeration where both apply (ties and tiny differences included), hand-
    countable cases beyond 24, and a large random sample of sign patterns."""
    from kneectl.evaluation import tg as T

    rng = np.random.default_rng(11)
    for n in (6, 15, 22):
        for v in (rng.normal(0.3, 1.0, n), rng.integers(-3, 4, n).astype(float),
                  np.round(rng.normal(0.2, 1.0, n), 2)):
            assert T._sign_flip_p_split(v) == pytest.approx(T.sign_flip_p(v), abs=1e-15)
    # a zero difference changes no pattern's |sum|: p is the same on either side of 24
    v = np.array([2.0, 2, 2, -1, 3, -3, -3, -1] * 3)
    assert T.sign_flip_p(np.append(v, 0.0)) == pytest.approx(T.sign_flip_p(v), abs=1e-15)
    # hand-countable beyond 24: equal differences, only the all-same patterns as extreme;
    # one large and many tiny ones of the same sign, too
    assert T.sign_flip_p(np.full(30, -0.4)) == 2.0 / 2.0**30
    assert T.sign_flip_p(np.r_[1.0, np.full(29, 5e-6)]) == 2.0 / 2.0**30
    assert T.sign_flip_p(np.zeros(40)) == 1.0
    v = rng.normal(0.35, 1.0, 40)
    p = T.sign_flip_p(v)
    signs = rng.choice([-1.0, 1.0], size=(400_000, v.size))
    mc = float(np.mean(np.abs(signs @ v) >= abs(v.sum())))
    assert abs(p - mc) < 4.0 * np.sqrt(p * (1 - p) / signs.shape[0]) + 1e-4
    with pytest.raises(ValueError, match="at most 44"):
        T.sign_flip_p(np.ones(45))


def test_per_subject_differences_average_each_subjects_curves() -> None:
    from kneectl.evaluation.tg import Fold, per_subject_differences

    def fold(subject: str, tg: float, mean: float) -> Fold:
        return Fold("p", f"{subject}:{tg}", subject, "CTW", 100.0,
                    {"TG": tg, "mean curve": mean}, {}, 0.0, 0)

    folds = [fold("a", 1.0, 2.0), fold("a", 3.0, 2.0), fold("b", 1.0, 4.0),
             fold("c", float("nan"), 1.0)]
    d = per_subject_differences(folds, "TG", "mean curve")
    np.testing.assert_array_equal(d, [0.0, -3.0])  # a: (-1 + 1) / 2 is a tie; c: no pair


def test_paired_comparison_counts_ties_as_ties() -> None:
    from kneectl.evaluation.tg import Fold, paired_comparison

    def fold(tg: float, mean: float, near: float) -> Fold:
        nan = float("nan")
        return Fold("p", "c", "s", "CTW", 100.0, {"TG": tg, "mean curve": mean,
                                                  "nearest curve": near},
                    dict.fromkeys(("TG", "mean curve", "nearest curve"), nan), 0.0, 0)

    folds = [fold(1.0, 2.0, 1.0 + 1e-12 * (-1) ** i) for i in range(6)]
    got = {(p.quantity, p.baseline): p for p in paired_comparison(folds)}
    near = got[("angle", "nearest curve")]
    assert near.tg_better == 0 and near.p_value == 1.0 and near.verdict == "no difference shown"
    mean = got[("angle", "mean curve")]
    assert mean.tg_better == 6 and mean.p_value == pytest.approx(2 / 64)
    assert mean.verdict == "TG better"
    assert ("moment", "mean curve") not in got  # no moment anywhere: not compared


def test_a_first_step_with_the_prosthesis_from_standing_swings(table: CompiledTable) -> None:
    """Before any heel strike (standing), a prosthetic foot that carried weight, unloads and
    leaves with the thigh swinging forward starts the swing at its toe-off (flag
    ``swing_from_standing``), on the clock of the table's middle cadence; it lands as any
    swing does. A foot lifted with the thigh still or moving back (a weight shift), or
    without a thigh gyro, starts none: the knee waits for a heel strike as before."""
    from kneectl.trajectory.table import NO_GAIT_EVENT, STRIKE_FROM_LOAD, SWING_FROM_STANDING

    por = int(Portion.STA)
    nan = math.nan

    def stand_then_lift(rate: float) -> list[TGOutput]:
        tg = _gate_tg(table)
        for _ in range(50):  # standing, both feet loaded
            o = tg.step(por, False, nan, None, (True, True), 0.5, rate)
            assert o.flags & NO_GAIT_EVENT and o.cycle_fraction == 0.0
        out = [tg.step(por, False, nan, None, (True, True), ld, rate)
               for ld in np.linspace(0.5, 0.1, 10)]
        out += [tg.step(por, False, nan, None, (False, True), 0.0, rate) for _ in range(30)]
        # the landing: the foot takes weight
        out += [tg.step(por, False, nan, None, (True, True), 0.4, rate) for _ in range(3)]
        return out

    fr = stand_then_lift(1.5)
    first = 10  # the contact's end
    assert not fr[first - 1].flags & SWING_FROM_STANDING
    lift = fr[first]
    assert lift.flags & SWING_FROM_STANDING and lift.cycle_fraction == pytest.approx(0.6)
    swing = fr[first:40]
    assert all(o.flags & SWING_FROM_STANDING for o in swing)
    assert swing[-1].cycle_fraction > 0.6  # the clock runs without a cadence
    assert max(o.knee_angle_deg for o in swing) > fr[first - 1].knee_angle_deg + 10.0
    assert fr[40].flags & STRIKE_FROM_LOAD and fr[40].cycle_fraction == 0.0
    for rate in (0.0, -0.8, nan):
        fr = stand_then_lift(rate)
        assert all(o.flags & NO_GAIT_EVENT and o.cycle_fraction == 0.0 for o in fr), rate
    # the PRM's contact still on (it may end 50-100 ms after the load after a long stance):
    # the swing starts where the insole reads the foot all but unloaded (first_step_off_load)
    # with the thigh swinging forward within toe_off_thigh_window_s of that; a foot resting on
    # the floor lightly (asymmetric standing: 0.15 of the load) or unloaded for longer, with
    # the thigh then moving forward (a lean, a reach), starts none (red team)
    def lagging(loads: list[float], rates: list[float]) -> list[TGOutput]:
        tg = _gate_tg(table)
        for _ in range(50):
            tg.step(por, False, nan, None, (True, True), 0.5, 0.0)
        return [tg.step(por, False, nan, None, (True, True), ld, r)
                for ld, r in zip(loads, rates, strict=True)]

    fr = lagging([0.3, 0.1, 0.04, 0.0, 0.0], [1.5] * 5)
    assert [bool(o.flags & SWING_FROM_STANDING) for o in fr] == [False, False, True, True, True]
    for rest in (0.15, 0.0):
        loads = [rest] * 300 + [rest] * 5
        fr = lagging(loads, [0.0] * 300 + [0.5] * 5)  # a 3 s rest, then the thigh forward
        assert not any(o.flags & SWING_FROM_STANDING for o in fr), rest
    # a foot that leaves (the PRM's contact ends) still loaded above toe_off_load starts
    # none, unloaded it starts at the contact's end
    for load, swings in ((0.3, False), (0.15, True)):
        tg = _gate_tg(table)
        for _ in range(50):
            tg.step(por, False, nan, None, (True, True), 0.5, 1.5)
        fr = [tg.step(por, False, nan, None, (True, True), 0.5, 1.5) for _ in range(5)]
        fr += [tg.step(por, False, nan, None, (False, True), load, 1.5) for _ in range(5)]
        assert not any(o.flags & SWING_FROM_STANDING for o in fr[:5])
        assert bool(fr[5].flags & SWING_FROM_STANDING) is swings, load


def test_landmark_errors_find_a_known_late_short_swing() -> None:
    """A curve whose swing peak comes 5 % of the cycle late and 6 deg low: at 100 steps/min
    (1.2 s strides) that is +60 ms and -6 deg; the stance peak is unchanged."""
    from kneectl.evaluation.tg import landmark_errors

    x = np.linspace(0.0, 1.0, 1001)
    ref = 18 * np.exp(-((x - 0.15) / 0.06) ** 2) + 60 * np.exp(-((x - 0.72) / 0.08) ** 2)
    pred = 18 * np.exp(-((x - 0.15) / 0.06) ** 2) + 54 * np.exp(-((x - 0.77) / 0.08) ** 2)
    e = landmark_errors(x, pred, ref, 100.0)
    assert e["swing_peak_ms"] == pytest.approx(60.0, abs=1.3)
    assert e["swing_peak_deg"] == pytest.approx(-6.0, abs=0.05)
    assert e["stance_peak_deg"] == pytest.approx(0.0, abs=0.3)


def test_trajectory_on_a_c3d_trial_reads_the_files_toe_offs(shared_data: Path) -> None:
    """``kneectl trajectory`` on a C3D trial feeds the file's foot-off events to the TG: with
    the packaged user_split timing the swing starts at each measured toe-off (the cycle
    fraction goes to the table's toe-off there), not where the table's clock happens to be."""
    from kneectl.apps.trajectory import run_trajectory
    from kneectl.trajectory.config import load_tg_config

    path = shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"
    if not path.exists():
        pytest.skip(f"{path} not found")
    sf = load_tg_config().gate.stance_fraction
    jumped = 0
    for side in ("right", "left"):
        r = run_trajectory(path, None, side, None, None)
        assert "toe-offs" in r.note
        first = float(r.strikes[side][0])
        for tm in r.toe_offs[side]:
            if tm <= first:
                continue
            k = int(np.argmin(np.abs(r.t - tm)))
            assert r.out["cycle_fraction"][k] >= sf - 1e-9, (side, tm)
            jumped += int(r.out["cycle_fraction"][k - 1] < sf - 0.01)
    assert jumped >= 2  # the event moved the clock (the user's stance is the shorter)


def test_trajectory_trials_score_what_kneectl_trajectory_outputs(tg_res, shared_data: Path,  # type: ignore[no-untyped-def]
                                                                 ) -> None:
    """The validation's 'kneectl trajectory on gait-lab trials' scores the command's own
    output: for one knee, its per-cycle RMSEs recomputed from run_trajectory's knee angle."""
    from kneectl.apps.trajectory import run_trajectory
    from kneectl.evaluation.tg import TRAJ_TG

    k = next(k for k in tg_res.trajectory_trials if k.cycles >= 2)
    path = next(p for p in shared_data.rglob(k.trial))
    r = run_trajectory(path, None, k.side, None, None)
    st = r.strikes[k.side]
    got = []
    for a, b in zip(st[:-1], st[1:], strict=True):
        sel = (r.t >= a) & (r.t < b)
        ok = sel & np.isfinite(r.measured_angle_deg)
        if sel.sum() >= 10 and ok.any():
            got.append(float(np.sqrt(np.mean((r.out["knee_angle_deg"][ok]
                                              - r.measured_angle_deg[ok]) ** 2))))
    assert got == pytest.approx(k.per_cycle[TRAJ_TG], rel=1e-12)
    assert len({(t.trial, t.side) for t in tg_res.trajectory_trials}) == len(
        tg_res.trajectory_trials) >= 16
