"""The prosthesis model (Popović et al. 1991): energy, consistency, inverse dynamics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kneectl._config import package_data_path
from kneectl.plant.model import AKPModel, GaitInput, joint_energy, load_popovic_data, table1_body

FREE = GaitInput(0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.fixture
def frictionless() -> AKPModel:
    body = table1_body().model_copy(update={
        "k1_knee_stiffness_nm_per_rad": 0.0, "k2_knee_damping_nms_per_rad": 0.0,
        "k3_hip_damping_nms_per_rad": 0.0, "k4_hip_stiffness_nm_per_rad": 0.0})
    return AKPModel(body)


def test_table1_coefficients() -> None:
    m = AKPModel()
    assert m.a1 == pytest.approx(0.062 + 5.05 * 0.25**2)
    assert m.a2 == pytest.approx(5.05 * 0.25 * 0.44)
    assert m.b1 == pytest.approx(0.084 + 5.05 * 0.44**2 + 7.10 * 0.25**2)
    assert m.b4 == pytest.approx(5.05 * 0.44 + 7.10 * 0.25)
    t2 = load_popovic_data().table2
    assert t2.energy_knee_j[0] == 957.1 and t2.limit_nm[-1] == 80


def test_rk4_conserves_energy_of_unforced_model(frictionless: AKPModel) -> None:
    x = (0.6, 0.0, -0.4, 1.0)
    e0 = frictionless.mechanical_energy(x)
    for _ in range(10000):  # 10 s at 1 ms
        x = frictionless.step_rk4(x, (0.0, 0.0), FREE, 0.001)
    drift = abs(frictionless.mechanical_energy(x) - e0) / abs(e0)
    assert drift < 1e-6


def test_euler_drifts_which_is_why_rk4_is_the_integrator(frictionless: AKPModel) -> None:
    x = y = (0.6, 0.0, -0.4, 1.0)
    e0 = frictionless.mechanical_energy(x)
    for _ in range(2000):
        x = frictionless.step_euler(x, (0.0, 0.0), FREE, 0.001)
        y = frictionless.step_rk4(y, (0.0, 0.0), FREE, 0.001)
    assert abs(frictionless.mechanical_energy(x) - e0) > 1e3 * abs(
        frictionless.mechanical_energy(y) - e0)


def test_affine_terms_solve_equation_9() -> None:
    m = AKPModel()
    x = (0.3, -1.2, -0.2, 0.8)
    inp = GaitInput(1.0, -2.0, 50.0, 600.0, 1.0, 0.48, 0.1)
    a = m.affine_terms(x, inp)
    f1, f2 = m.forces(x, inp)
    c = math.cos(x[2] - x[0])
    mass = np.array([[m.a1, m.a2 * c], [m.a2 * c, m.b1]])
    for u in ((0.0, 0.0), (10.0, 0.0), (0.0, 10.0), (-7.0, 3.0)):
        acc = np.linalg.solve(mass, [f1 + u[0], f2 + u[1] - u[0]])
        assert acc[0] == pytest.approx(a.p1 + a.g1 * u[0] + a.g2 * u[1])
        assert acc[1] == pytest.approx(a.p2 + a.g3 * u[0] + a.g4 * u[1])
    assert a.g2 < 0  # the sign the printed Eq. 11 lost


def test_hanging_leg_is_stable_equilibrium() -> None:
    m = AKPModel()
    a = m.affine_terms((0.05, 0.0, 0.0, 0.0), FREE)
    assert a.p1 < 0  # gravity pulls a forward-swung shank back


def test_joint_energy_equation_17() -> None:
    assert joint_energy(np.array([2.0, -3.0]), np.array([0.0, 0.5, 0.0])) == pytest.approx(2.5)
    with pytest.raises(ValueError):
        joint_energy(np.ones(5), np.ones(3))


def test_inverse_then_forward_dynamics_reproduce_motion(shared_data: Path) -> None:
    from kneectl.datasets.gait_input import load_bmclab_cycle

    d = shared_data / "bmclab-bmc-gait"
    motion = load_bmclab_cycle(d / "walk2.trc", d / "walk2.forces", h_s=0.001)
    m = AKPModel()
    u1, u2 = m.inverse_dynamics(motion.phi_s, motion.phi_t, motion.dphi_s, motion.dphi_t,
                                motion.ddphi_s, motion.ddphi_t, motion.inputs)
    # plausible knee/hip moments for adult walking (tens of N·m), not the shank-end assumption's
    assert 10 < np.abs(u1).max() < 80 and 20 < np.abs(u2).max() < 100
    x = (motion.phi_s[0], motion.dphi_s[0], motion.phi_t[0], motion.dphi_t[0])
    err = []
    for k in range(50):  # open loop over 50 ms (stance is unstable open loop)
        x = m.step_rk4(x, (u1[k], u2[k]), GaitInput(*motion.inputs[k]), motion.h_s)
        err.append(abs(x[0] - motion.phi_s[k + 1]) + abs(x[2] - motion.phi_t[k + 1]))
    assert np.degrees(max(err)) < 0.1  # torques held over each 1 ms (ZOH)


def test_motion_inputs_are_plausible(shared_data: Path) -> None:
    from kneectl.datasets.gait_input import load_bmclab_cycle

    d = shared_data / "bmclab-bmc-gait"
    mo = load_bmclab_cycle(d / "walk2.trc", d / "walk2.forces")
    assert 0.9 < mo.period_s < 1.2
    stance = mo.cycle(mo.inputs[:, 4])
    assert 0.55 < stance.mean() < 0.7          # stance ~60 % of the cycle
    assert stance[0] == 1 and stance[-2] == 0  # starts at heel strike
    knee = np.degrees(mo.phi_t - mo.phi_s)
    assert 45 < knee.max() < 75 and knee.min() > -10
    assert 600 < mo.inputs[:, 3].max() < 1100  # vertical GRF (N)
    assert np.abs(mo.inputs[:, :2]).max() < 10  # hip accelerations (m/s^2)


def test_c3d_trial_as_model_input(shared_data: Path) -> None:
    from kneectl.datasets.gait_input import load_c3d_cycle

    mo = load_c3d_cycle(shared_data / "c3d-org-gait-samples" / "gait-pig.c3d", "right")
    assert 0.9 < mo.period_s < 1.0                   # 1.036 -> 2.000 s (EVENT group)
    stance = mo.cycle(mo.inputs[:, 4])
    assert 0.55 < stance.mean() < 0.65 and stance[0] == 1
    knee = np.degrees(mo.phi_t - mo.phi_s)
    assert 45 < knee.max() < 65
    u1, u2 = AKPModel().inverse_dynamics(mo.phi_s, mo.phi_t, mo.dphi_s, mo.dphi_t, mo.ddphi_s,
                                         mo.ddphi_t, mo.inputs)
    assert 10 < np.abs(u1).max() < 80 and 20 < np.abs(u2).max() < 120


def test_thigh_template_packaged_and_fresh(tmp_path: Path, shared_data: Path) -> None:
    import json
    import subprocess
    import sys

    from kneectl.plant.thigh import THIGH_TEMPLATE, load_thigh_template

    tpl = load_thigh_template()
    phi = np.degrees([tpl.evaluate(c, 1.1)[0] for c in np.linspace(0, 1, 101)])
    # a walking thigh: forward at heel strike, back in terminal stance, 30-45 deg of swing
    assert 10 < phi[0] < 25 and -25 < phi.min() < -10 and 30 < np.ptp(phi) < 45
    assert 0.45 < np.argmin(phi) / 100 < 0.6
    # derivatives agree with finite differences of the angle (rad/s at a 1.1 s stride)
    c, h = 0.3, 1e-5
    fd = (tpl.evaluate(c + h, 1.1)[0] - tpl.evaluate(c - h, 1.1)[0]) / (2 * h * 1.1)
    assert tpl.evaluate(c, 1.1)[1] == pytest.approx(fd, rel=1e-5)
    out = tmp_path / "t.json"
    r = subprocess.run([sys.executable, "-m", "kneectl.cli.app", "table", "thigh", "--out",
                        str(out), "--data", str(shared_data)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    fresh = json.loads(out.read_text())
    shipped = json.loads(package_data_path(THIGH_TEMPLATE).read_text())
    assert fresh["cycles"] == shipped["cycles"]
    assert np.allclose(fresh["cos_rad"], shipped["cos_rad"], atol=1e-9), "run `make table`"
    assert np.allclose(fresh["sin_rad"], shipped["sin_rad"], atol=1e-9), "run `make table`"


def test_thigh_template_validation(tmp_path: Path) -> None:
    import json

    from kneectl.errors import ConfigError
    from kneectl.plant.thigh import THIGH_TEMPLATE, load_thigh_template

    data = json.loads(package_data_path(THIGH_TEMPLATE).read_text())
    data["sin_rad"] = data["sin_rad"][:-1]
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="bad.json"):
        load_thigh_template(p)


def test_simulated_legs_sense_and_actuate() -> None:
    from kneectl.plant.leg import KneeTestRig, Leg, WalkingLegSim
    from kneectl.plant.thigh import load_thigh_template

    rig = KneeTestRig()
    rig.x = (-0.5, 0.0, 0.0, 0.0)  # knee flexed 0.5 rad, shank hanging back
    with rig as leg:
        assert isinstance(leg, Leg) and leg.tag == "knee-test-rig"
        r = leg.sense()
        assert r.knee_angle_rad == pytest.approx(0.5)
        # gravity pulls the shank back under the knee: holding it takes flexion torque
        assert r.external_moment_nm > 0
        for _ in range(50):
            leg.sense()
            leg.actuate(0.0, 0.001)
        assert 0.0 < leg.knee_angle_rad < 0.5 and leg.sense().knee_velocity_rad_s < 0
    # the walking leg's extension stop holds a knee pushed hard into extension
    sim = WalkingLegSim(load_thigh_template())
    sim.set_gait(False, 0.0, 1.0, 0.0, 0.0, 10, 100.0)
    for _ in range(500):
        sim.sense()
        sim.actuate(-80.0, 0.001)
    assert -0.03 < sim.knee_angle_rad < 0.0  # 80 N·m / 5000 N·m/rad = 0.016 rad
    # walking: the thigh follows the template (about 17 deg forward at the strike)
    sim = WalkingLegSim(load_thigh_template())
    for k in range(300):
        sim.set_gait(True, (k % 110) / 110, 1.1, 0.0, 0.0, 10, 100.0)
        for _ in range(10):
            sim.sense()
            sim.actuate(0.0, 0.001)
    phi, _, _ = load_thigh_template().evaluate((299 % 110 + 1) / 110, 1.1)
    assert sim.thigh_angle_rad == pytest.approx(phi, abs=0.05)


def test_flexion_stop_is_hard_and_inelastic() -> None:
    """A knee driven into the flexion stop ends on it, never beyond, and does not bounce
    back (the spring stop it replaced let a buckled knee sink to 171 deg and rebound to
    hyperextension)."""
    from kneectl.plant.leg import KneeActuator, KneeTestRig

    act = KneeActuator(brake_capacity_nm=0.0)
    rig = KneeTestRig(actuator=act)
    rig.x = (-(act.flexion_stop_rad - 0.2), -8.0, 0.0, 0.0)  # 0.2 rad short, flexing at 8 rad/s
    seen = []
    for _ in range(300):
        rig.sense()
        rig.actuate(80.0, 0.001)  # the motor flexes it into the stop at its limit
        seen.append(rig.knee_angle_rad)
    assert max(seen) == pytest.approx(act.flexion_stop_rad, abs=1e-12)
    assert seen[-1] == pytest.approx(act.flexion_stop_rad, abs=1e-12)
    assert rig.x[1] == 0.0  # no flexing rate left on the stop, no rebound
    # released, gravity and the motor's extension move it off the stop again
    for _ in range(100):
        rig.sense()
        rig.actuate(-80.0, 0.001)
    assert rig.knee_angle_rad < act.flexion_stop_rad - 0.1


def test_largest_flexion_balances_the_load() -> None:
    """The flexion at which a torque balances the foot force's moment (thigh vertical): the
    moment there equals the torque, it grows with the flexion, and a torque above the moment
    at 90 deg holds every flexion."""
    from kneectl.plant.leg import largest_flexion_rad, load_flexion_moment_nm

    lt, ls, f = 0.45, 0.45, 700.0
    m = [load_flexion_moment_nm(math.radians(d), f, lt, ls) for d in range(0, 91, 5)]
    assert m[0] == 0.0 and all(b > a for a, b in zip(m, m[1:], strict=False))
    # 90 deg: the hip-foot line is the square's diagonal, the knee sqrt(2)/2 x 0.45 from it
    assert m[-1] == pytest.approx(f * 0.45 / math.sqrt(2))
    th = largest_flexion_rad(80.0, f, lt, ls)
    assert load_flexion_moment_nm(th, f, lt, ls) == pytest.approx(80.0, abs=1e-9)
    assert largest_flexion_rad(1e4, f, lt, ls) == pytest.approx(math.pi / 2)
