"""Regulators (patent Eq. 20-27), optimal tracking (Popović App. A) and the design study."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kneectl.plant.model import AKPModel, GaitInput
from kneectl.regulation.optimal_tracking import HorizonTracker, PaperOptimalTracker
from kneectl.regulation.pid import (
    AdaptivePIDRegulator,
    MeasuredMomentPID,
    PIDGains,
    PIDRegulator,
    load_regulator_config,
    pid_coefficients,
)


def test_pid_recurrence_equals_positional_pid() -> None:
    g = PIDGains(kp_nm_per_rad=10.0, ki_nm_per_rad_s=4.0, kd_nms_per_rad=0.5)
    dt = 0.01
    pid = PIDRegulator(pid_coefficients(g, dt))
    rng = np.random.default_rng(3)
    errors = rng.normal(size=200)
    integral, prev = 0.0, 0.0
    for e in errors:
        integral += e * dt
        positional = 10.0 * e + 4.0 * integral + 0.5 * (e - prev) / dt
        prev = e
        assert pid.step(e, 0.0) == pytest.approx(positional, rel=1e-9, abs=1e-9)


def test_anti_windup_recovers_immediately() -> None:
    co = pid_coefficients(PIDGains(kp_nm_per_rad=1.0, ki_nm_per_rad_s=10.0), 0.01)
    pid = PIDRegulator(co, -1.0, 1.0)
    for _ in range(1000):
        assert pid.step(5.0, 0.0) == 1.0  # saturated for 10 s
    # error reverses: a wound-up integrator would stay at +1 for a long time
    assert pid.step(-0.5, 0.0) < 1.0


def test_adaptive_pid_uses_gains_of_chi() -> None:
    soft = pid_coefficients(PIDGains(kp_nm_per_rad=1.0), 0.001)
    stiff = pid_coefficients(PIDGains(kp_nm_per_rad=100.0), 0.001)
    a = AdaptivePIDRegulator({("CTW", "BTW_3"): stiff}, soft)
    assert a.step(0.1, 0.0, ("CTW", "BTW_3")) == pytest.approx(10.0)
    a.reset()
    assert a.step(0.1, 0.0, "STA") == pytest.approx(0.1)


def test_measured_moment_pid_adds_the_measured_moment() -> None:
    co = pid_coefficients(PIDGains(kp_nm_per_rad=10.0), 0.001)
    r = MeasuredMomentPID(co, device_gain=2.0)
    assert r.step(0.1, 0.0, 7.0) == pytest.approx(7.0 + 2.0 * 10.0 * 0.1)


def test_regulator_config_loads() -> None:
    cfg = load_regulator_config()
    assert cfg.output_limit_nm > 0 and cfg.pid.kp_nm_per_rad > 350  # above stance instability


def test_paper_tracker_is_deadbeat_on_its_own_model() -> None:
    m = AKPModel()
    h = 0.005
    tr = PaperOptimalTracker(h, -1e6, 1e6)
    x = (0.2, 0.1, -0.1, 0.4)
    inp = GaitInput(0.3, -0.5, 0.0, 0.0, 0.0)
    a = m.affine_terms(x, inp)
    u = tr.step(x, a, 0.21, -0.09)
    x1 = m.step_euler(x, u, inp, h)
    x2 = (x1[0] + h * x1[1], x1[2] + h * x1[3])  # x_{n+2} positions (A4)
    assert x2 == pytest.approx((0.21, -0.09), abs=1e-12)


def test_paper_tracker_clips_to_limits() -> None:
    m = AKPModel()
    tr = PaperOptimalTracker(0.005, -40.0, 40.0)
    x = (0.0, 0.0, 0.0, 0.0)
    u = tr.step(x, m.affine_terms(x, GaitInput(0, 0, 0, 0, 0)), 0.5, -0.5)
    assert u == (40.0, -40.0) or all(abs(v) == 40.0 for v in u)


def test_horizon_tracker_matches_paper_when_unconstrained() -> None:
    m = AKPModel()
    h = 0.005
    x = (0.2, 0.1, -0.1, 0.4)
    inp = GaitInput(0.3, -0.5, 0.0, 0.0, 0.0)
    a = m.affine_terms(x, inp)
    z1 = np.linspace(0.2, 0.3, 10)
    z3 = np.linspace(-0.1, -0.05, 10)
    paper = PaperOptimalTracker(h, -1e4, 1e4).step(x, a, float(z1[1]), float(z3[1]))
    hor = HorizonTracker(h, -1e4, 1e4, horizon=10, block=1, prediction="euler").step(
        x, [a] * 10, z1, z3)
    assert hor == pytest.approx(paper, rel=1e-4, abs=1e-3)


def test_hold_prediction_lands_two_samples_ahead_on_the_continuous_model() -> None:
    # a torque held over two samples of the continuous model: the hold prediction is exact to
    # O(h^3), the printed Euler recursion credits the torque with half its effect
    m = AKPModel()
    h = 0.005
    x = (0.2, 0.1, -0.1, 0.4)
    inp = GaitInput(0.3, -0.5, 0.0, 0.0, 0.0)
    a = m.affine_terms(x, inp)
    miss = {}
    for pred in ("euler", "hold"):
        u = PaperOptimalTracker(h, -1e6, 1e6, prediction=pred).step(x, a, 0.21, -0.09)
        y = x
        for _ in range(20):
            y = m.step_rk4(y, u, inp, h / 10)
        miss[pred] = abs(y[0] - 0.21) + abs(y[2] + 0.09)
    assert miss["hold"] < 1e-4 and miss["euler"] > 20 * miss["hold"]


def _simulated_growth(prediction: str, inertia_ratio: float) -> float:
    """|state| after 200 samples of a double integrator (exact ZOH) under the tracker, from 1."""
    from kneectl.plant.model import AffineTerms

    h, g = 0.01, 2.0
    tr = PaperOptimalTracker(h, -1e9, 1e9, prediction=prediction)
    x, v = 1.0, 0.0
    for _ in range(200):
        u = tr.step((x, v, 0.0, 0.0), AffineTerms(0.0, 0.0, g, 0.0, 0.0, g), 0.0, 0.0)[0]
        acc = g * u / inertia_ratio
        x, v = x + h * v + 0.5 * h * h * acc, v + h * acc
    return abs(x) + abs(h * v)


def test_closed_loop_poles_agree_with_simulation() -> None:
    from kneectl.regulation.optimal_tracking import double_integrator_poles, stable_inertia_ratio

    assert np.abs(double_integrator_poles("euler", 1.0)).max() == pytest.approx(1.0)
    assert np.abs(double_integrator_poles("hold", 1.0)).max() == pytest.approx(0.5)
    assert stable_inertia_ratio("euler") == pytest.approx(1.0, abs=1e-5)
    assert stable_inertia_ratio("hold") == pytest.approx(0.5, abs=1e-5)
    # an independent check: simulate the sampled loop on both sides of each bound
    assert _simulated_growth("hold", 0.6) < 1e-3 and _simulated_growth("hold", 0.45) > 1e3
    assert _simulated_growth("euler", 1.1) < 1e-3 and _simulated_growth("euler", 0.95) > 1e3
    # the printed law on its exact nominal plant: the pole at -1 neither decays nor grows
    assert 0.1 < _simulated_growth("euler", 1.0) < 10


def test_full_model_obeys_the_stability_bounds(shared_data: Path) -> None:
    from kneectl.evaluation.popovic import mass_scale_sweep

    sw = mass_scale_sweep(shared_data, scales=(0.45, 0.97, 1.1))
    assert sw[("paper", 0.97)].lost                       # plant lighter than the model
    assert not sw[("paper", 1.1)].lost and sw[("paper", 1.1)].torque_chatter_nm < 5.0
    assert not sw[("paper-hold", 0.97)].lost and sw[("paper-hold", 0.97)].rms_shank_deg < 0.1
    assert sw[("paper-hold", 0.45)].lost                  # below the hold bound of 1/2


@pytest.fixture(scope="module")
def study():  # type: ignore[no-untyped-def]
    from tests.conftest import SHARED_DATA

    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    from kneectl.evaluation.popovic import factor_variants, summarize

    return {v.label: summarize(SHARED_DATA, v, c) for v, c in factor_variants()}


def _get(study, label: str):  # type: ignore[no-untyped-def]
    from kneectl.evaluation.popovic import HEADLINE, REFERENCE

    return study[{"headline": HEADLINE.label, "reference": REFERENCE.label}.get(label, label)]


def test_printed_law_rings_on_a_plant_that_is_not_its_model(study) -> None:  # type: ignore[no-untyped-def]
    from kneectl.evaluation.popovic import RINGING_FACTOR

    head, ref = _get(study, "headline"), _get(study, "reference")
    assert head.rings(80.0) and head.results[80.0].saturation_fraction > 0.3
    assert not ref.rings(80.0)
    assert ref.results[80.0].torque_chatter_nm <= RINGING_FACTOR * ref.id_change_nm
    # on its own discrete model the printed law tracks exactly: the old study's blind spot
    disc = _get(study, "paper, discrete plant, Table 1 body").results[80.0]
    assert disc.rms_shank_deg < 1e-3 and disc.saturation_fraction == 0.0


def test_reference_80nm_found_ideal_on_another_plant(study) -> None:  # type: ignore[no-untyped-def]
    r = _get(study, "reference").results[80.0]
    assert r.saturation_fraction == 0.0
    assert r.rms_shank_deg <= 0.5 and r.rms_thigh_deg <= 0.5


def test_reference_error_grows_as_limit_falls(study) -> None:  # type: ignore[no-untyped-def]
    res = _get(study, "reference").results
    limits = sorted(lim for lim in res if lim <= 80)
    err = [res[lim].rms_shank_deg + res[lim].rms_thigh_deg for lim in limits]
    assert all(a >= b - 1e-4 for a, b in zip(err, err[1:], strict=False))
    assert err[0] > 10 * err[-1]


def test_knee_energy_rises_once_the_knee_peak_is_out_of_reach(study) -> None:  # type: ignore[no-untyped-def]
    ref = _get(study, "reference")
    e = {lim: r.energy_knee_j for lim, r in ref.results.items()}
    assert abs(e[60.0] - e[80.0]) < 0.05 * e[80.0]        # nothing binds: flat
    assert ref.rise is not None and ref.rise < ref.peak_knee_nm
    assert e[35.0] > 3 * e[50.0]


def test_horizon_keeps_the_leg_where_the_two_step_law_loses_it(study) -> None:  # type: ignore[no-untyped-def]
    hor = study["horizon, continuous plant, de Leva body"].results
    ref = _get(study, "reference").results
    assert ref[35.0].lost and not hor[35.0].lost
    for lim in (40.0, 45.0, 80.0):
        assert hor[lim].rms_shank_deg <= ref[lim].rms_shank_deg + 0.05
        assert not study["horizon, continuous plant, de Leva body"].rings(lim)


def test_regulators_close_the_loop(shared_data: Path) -> None:
    from kneectl.reports.popovic import _regulator_rows

    rows = _regulator_rows(shared_data)[2:]
    rms = {r.split("|")[1].strip(): float(r.split("|")[2]) for r in rows}
    assert rms["PID (Eq. 23)"] < 2.0
    assert rms["PID + TG moment feed-forward"] < 0.5
    assert rms["PID with measured moment (Eq. 25-27)"] < 1.0
    assert rms["impedance, 25 phases + feed-forward"] < 6.0


def test_study_cli_writes_table(tmp_path: Path, shared_data: Path) -> None:
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "study", "torque-limits",
                        "--out", str(tmp_path), "--limits", "45,80", "--method", "paper",
                        "--data", str(shared_data)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = (tmp_path / "table.csv").read_text().splitlines()
    assert lines[0] == ("method,limit_nm,rms_shank_deg,rms_thigh_deg,saturation_fraction,"
                        "energy_hip_j,energy_knee_j,torque_chatter_nm")
    assert len(lines) == 3
    assert (tmp_path / "fig3_torques_paper.png").exists()
    bad = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "study", "torque-limits",
                          "--out", str(tmp_path), "--limits", "x,y"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_study_on_the_c3d_trial(shared_data: Path) -> None:
    from kneectl.evaluation.popovic import run_study

    res, _, _ = run_study(shared_data, limits=(45.0, 80.0), methods=("paper-hold", "horizon"),
                          trial="gait-pig")
    by = {(r.method, r.limit_nm): r for r in res}
    for lim in (45.0, 80.0):
        assert by[("horizon", lim)].rms_shank_deg <= by[("paper-hold", lim)].rms_shank_deg + 0.05
    assert by[("paper-hold", 80.0)].rms_shank_deg < 0.5


def test_impedance_equilibrium_override() -> None:
    from kneectl.regulation.pid import ImpedanceController, ImpedanceParams

    p = ImpedanceParams(stiffness_nm_per_rad=100.0, damping_nms_per_rad=10.0,
                        equilibrium_rad=0.2)
    imp = ImpedanceController({}, p, -80.0, 80.0)
    assert imp.step(0.1, 0.5, "CTW") == pytest.approx(100 * 0.1 - 5.0)
    # about a trajectory: the TG's angle replaces the table's equilibrium
    assert imp.step(0.1, 0.5, "CTW", 2.0, equilibrium_rad=0.6) == pytest.approx(50 - 5 + 2)
    assert imp.step(0.1, 0.0, "CTW", 0.0, equilibrium_rad=2.0) == 80.0  # saturated


@pytest.mark.parametrize(("edit", "needle"), [
    (('portion = "CTW"', 'portion = "CTWW"'), r"field 'adaptive.1.portion'.*unknown portion"),
    (('portion = "STA"\nstiffness', 'portion = "STAND"\nstiffness'),
     r"field 'impedance.0.portion'.*unknown portion"),
    (('portion = "CTW"', 'portion = "CTW"\nphase = "CTW_5"'),
     r"field 'adaptive.1.phase'.*not applied"),
    (('portion = "CTW"', 'portion = "STA"'), r"adaptive: portion STA has two entries"),
])
def test_regulator_config_refuses_what_the_regulator_would_not_apply(
        tmp_path: Path, edit: tuple[str, str], needle: str) -> None:
    """A typo in a portion name ended in a bare KeyError when the regulator was built; a
    per-phase entry loaded and was never used; a second entry for a portion silently
    replaced the first. Each is now a one-line error naming the file and the field."""
    from kneectl._config import package_data_path
    from kneectl.errors import ConfigError

    text = package_data_path("regulator.toml").read_text()
    assert edit[0] in text
    bad = tmp_path / "regulator.toml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match=needle) as exc:
        load_regulator_config(bad)
    assert "regulator.toml" in str(exc.value) and "\n" not in str(exc.value).strip()
