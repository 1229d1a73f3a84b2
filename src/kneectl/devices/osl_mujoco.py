"""The Open-Source Leg in MuJoCo: myo-sim's ``myolegs_osl`` model as a kneectl :class:`Device`.

Work in progress (issue 19): not yet behind ``kneectl run --device``; composed by
:func:`kneectl.runtime.compose.plan_mujoco_run`. Extra ``kneectl[mujoco]`` (``mujoco`` and
``myo-sim``, both Apache-2.0; imported when the device starts). The model is a transfemoral
body (73.7 kg) with the OSL knee and ankle on the right and a sound left leg; the
configuration is ``kneectl/data/mujoco.toml`` (:class:`MuJoCoConfig`).

**What is under test** is the prosthetic knee: its motor (``osl_knee_torque_actuator``, gear
49.4, peak 142 N·m) applies the controller's ``Command.torque_nm`` for the control period.

**The human side** is driven simply, and is not under test:

* the 54 muscles are switched off (gain and passive force 0);
* the sound leg's hip, knee and ankle and the prosthetic hip follow a walking pattern made for
  this model at start (:class:`WalkPattern`: inverse kinematics of a heel-strike / foot-flat /
  heel-rise / swing foot path, ``[gait]``) by stiff, critically damped position servos
  (``[servo]``), after ``stand_s`` of standing and a ``ramp_s`` ramp of the cycle's rate; the
  other human joints and the socket's piston and rotations are held at 0. Each servo's set
  point is led by its kv / kp times the pattern's rate (``velocity_feedforward``): a
  critically damped servo otherwise lags a moving target by kv / kp, 16-48 ms by joint;
* the pelvis is guided forward (world -y) by ``[gait] stride_m`` a cycle and held sideways and
  in orientation by Cartesian position actuators (``[guide]``); its height is pulled towards
  the pattern's with at most 20 % of the body weight and damped: the legs carry the rest.
  Measured limit: the stiff sound leg then carries the body when the prosthetic knee does
  not, so a knee that gives way hardly drops the pelvis (tests/test_mujoco.py);
* the OSL ankle follows an OSL-FSM-like impedance (``[ankle] mode = "two_stage"``): in
  stance (load cell above 10 % body weight, cycle phase before ``stance_until``) a
  300 N·m/rad spring about 0 rad that blends by phase (0.35-0.60) into a push-off about
  -0.25 rad (plantarflexion); in swing a spring about the pattern's ankle angle. With the
  oracle knee (the nominal curve under a stiff PD) the prosthetic foot then touches down
  once a stride (phase 0.99) and leaves once (0.68), its load moving from heel to MP; about
  the pattern's angle (``mode = "pattern"``, the earlier scheme) it stayed on its heel and
  unloaded at the sound heel strike. Measured limit: the sound foot still chatters around
  its toe-off (phase 0.11-0.13). The sound leg is preloaded (``sound_stance_depth_m``,
  3.5 cm): its servos' set points are the pattern solved again with the sound foot's stance
  targets that far below the floor (:attr:`WalkPattern.setpoints`; the pattern itself keeps
  them on the floor, which the feet reach within 2 cm), so that the sound leg presses into
  the floor and takes the weight in double support and the prosthetic foot unloads before
  pre-swing. Without it the sound foot bounced at some of its strikes, the prosthetic foot
  still carried ~1 body weight into pre-swing, the human's hip flexed the knee under load and
  the safe state that followed landed the swinging foot mid-swing (kneectl's 30 s run: safe
  state 8.5 s, PRM prosthetic strikes 0.60; with it, mujoco.toml's comments). Measured limit:
  the preloaded sound knee is straight through its stance (a vaulting sound leg, which
  transfemoral walkers do use, but not the 15 deg loading response of a human knee); a soft
  pull of the sound knee towards a human's stance curve (``sound_knee_*``) and a periodic
  smoothing of the tables (``smooth_cycles``) exist, off: they calmed the sound foot under
  the oracle knee but cost kneectl's strikes or safe state.

**Terrain** (``[terrain]``, :mod:`kneectl.plant.terrain`; issue 20 item 3): besides level
ground, a ramp up or down or a flight of stairs up or down after a level run-in, built into
the model at load as static boxes with the floor's contact parameters. The human side then
follows a :class:`TerrainPattern`: the same inverse kinematics solved, per sample over the
non-periodic stretch, for the footfalls the terrain gives (a heel strike every half cycle;
on stairs one tread per foot, step over step, the swing foot lifted over the nosing), the
pelvis's forward path through the footfalls and its height solved, the prosthetic knee's
nominal curve per portion (``terrain.*_knee_knots``; in a swing over stairs it is solved too,
so that the prosthetic foot follows its path over the nosing). ``level`` keeps :class:`WalkPattern`
as it is (the same floats). Measured limit: the solved pattern does not reach every target
on the terrain (residual up to about 8 cm in a few samples a stride, the trailing leg at its
knee's extension limit; ``tests/test_terrain_mujoco.py``).

**The sensor frame** carries what the real OSL with insoles gives (``[insoles]``, ``[sensors]``,
noise from ``random.Random(seed)``): heel and MP pressures of both feet at 100 Hz (each foot
contact's normal force split between the heel and MP sites by where it acts along the foot,
lever rule; each sample the mean over its 10 ms period, as an insole's front end integrates;
N, 2 N noise, 1 N quantum), knee angle (14-bit encoder) and rate (0.01 rad/s
noise), the motor torque, the load cell's axial force and knee moment (the ground reaction's
moment about the knee axis as the flexion torque that cancels it), a thigh IMU (angle from the
downward vertical, knee forward positive; gyro with 0.01 rad/s noise) and the sound shank's
sagittal rate.

**The simulator's truth** is kept per control period beside the sensors (:meth:`truth`): each
foot's total ground force and contact, the knee angle as it is, the pelvis height (above the
surface under it), what the user is doing (``terrain_portion_code``: standing, level, ramp or
stairs up or down, from the footfalls) - so the PRM's heel strikes and portions can be scored
against the simulator's, and a fall is seen.

A NaN or exploding state (MuJoCo's bad-acceleration warning, a non-finite ``qpos``) ends the
run with :class:`~kneectl.errors.PlantDivergedError` (``stop_reason`` ``plant_diverged``).
"""

from __future__ import annotations

import itertools
import math
import random
import re
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from kneectl._config import StrictModel, load_model, package_data_path
from kneectl.devices.device import NAN, Command, Device, SensorFrame
from kneectl.errors import ConfigError, InputError, PlantDivergedError
from kneectl.plant.terrain import (
    TERRAIN_KINDS,
    TERRAIN_PORTIONS,
    Footfall,
    Terrain,
    TerrainSection,
)

KNEE_JOINT = "osl_knee_angle_r"
ANKLE_JOINT = "osl_ankle_angle_r"
KNEE_MOTOR = "osl_knee_torque_actuator"
ANKLE_MOTOR = "osl_ankle_torque_actuator"
# the human joints the servos drive, with the [servo] gain each uses and its column of the
# walking pattern (WalkPattern.at: 0 the pelvis height, 1.. PATTERN_JOINTS; None: held at 0)
SERVOS: tuple[tuple[str, str, int | None], ...] = (
    ("hip_flexion_l", "hip_flexion", 1),
    ("hip_adduction_l", "hip_adduction", None),
    ("hip_rotation_l", "hip_rotation", None),
    ("hip_flexion_r", "hip_flexion_prosthetic", 4),
    ("hip_adduction_r", "hip_adduction", None),
    ("hip_rotation_r", "hip_rotation", None),
    ("knee_angle_l", "knee", 2),
    ("ankle_angle_l", "ankle", 3),
    ("subtalar_angle_l", "subtalar", None),
    ("mtp_angle_l", "mtp", None),
    ("socket_piston", "socket_piston", None),
    ("socket_rotation_1", "socket_rotation", None),
    ("socket_rotation_2", "socket_rotation", None),
    ("socket_rotation_3", "socket_rotation", None),
)
FEET = (("calcn_l", "toes_l"), ("osl_foot_assembly",))   # left (sound), right (prosthetic)
FOOT_SITES = (("l_heel_btm", "l_toe_btm"), ("r_heel_btm", "r_toe_btm"))
SNAPSHOTS = 64             # states kept for pictures of the run's end ...
SNAPSHOT_EVERY_S = 0.025   # ... one every 25 ms (the last 1.6 s)
INTEGRATORS = {"implicitfast": "mjINT_IMPLICITFAST", "implicit": "mjINT_IMPLICIT",
               "euler": "mjINT_EULER", "rk4": "mjINT_RK4"}
ANKLE_MODES = ("two_stage", "pattern")
TRUTH_COLUMNS = ("t", "pelvis_height_m", "knee_true_rad", "grf_left_n", "grf_right_n",
                 "knee_torque_applied_nm", "gait_cycles", "terrain_portion_code")
# terrain_portion_code: what the user is doing, an index into plant.terrain.TERRAIN_PORTIONS


# -- configuration ---------------------------------------------------------------------------
class ModelSection(StrictModel):
    path: str = "models/legacy/osl/myolegs_osl.xml"
    timestep_s: float = Field(default=0.001, gt=0, le=0.01)
    integrator: str = "implicitfast"
    foot_contact_timeconst_s: float = Field(default=0.04, ge=0.002, le=0.2)
    settle_s: float = Field(default=0.3, ge=0.0, le=5.0)


class GaitSection(StrictModel):
    cycle_s: float = Field(default=1.1, gt=0.5, le=3.0)
    stride_m: float = Field(default=0.9, ge=0.3, le=1.6)
    ramp_s: float = Field(default=2.0, ge=0)
    stand_s: float = Field(default=0.5, ge=0)
    stance_share: float = Field(default=0.62, gt=0.5, lt=0.8)
    mid_stance: float = Field(default=0.28, gt=0.0, lt=0.5)
    ankle_ahead_of_heel_m: float = Field(default=0.05, ge=0, le=0.2)
    heel_strike_pitch_rad: float = Field(default=0.25, ge=0, le=0.6)
    foot_flat_at: float = Field(default=0.10, gt=0, lt=0.3)
    heel_rise_at: float = Field(default=0.45, gt=0.2, lt=0.6)
    toe_off_pitch_rad: float = Field(default=-0.2, ge=-1.0, le=0)
    clearance_m: float = Field(default=0.06, ge=0.0, le=0.2)
    swing_height_m: float = Field(default=0.90, gt=0.5, lt=1.2)
    swing_ankle_rad: float = Field(default=0.1, ge=-0.5, le=0.5)
    swing_height_weight: float = Field(default=0.3, ge=0)
    # the sound knee pulled softly (m of residual per rad) towards a curve by its own phase
    # (0 = its heel strike; empty: no pull)
    sound_knee_knots: list[tuple[float, float]] = Field(default=[])
    sound_knee_weight: float = Field(default=0.0, ge=0)
    sound_knee_stance_only: bool = True
    # the solved tables smoothed periodically (a Gaussian of this width in cycles; 0: not)
    smooth_cycles: float = Field(default=0.0, ge=0, le=0.1)
    # the sound foot's stance targets this far below the floor (m; 0: on it), reached by
    # sound_depth_in of the cycle after its heel strike: its leg pressed into the floor, it
    # takes the load from the prosthetic one in double support
    sound_stance_depth_m: float = Field(default=0.035, ge=0, le=0.1)
    sound_depth_in: float = Field(default=0.05, ge=0, lt=0.3)
    knee_knots: list[tuple[float, float]] = Field(
        default=[(0.0, 3.0), (0.12, 12.0), (0.40, 5.0), (0.62, 9.0), (0.70, 40.0),
                 (0.77, 60.0), (0.88, 40.0), (0.98, 2.0)], min_length=2)


class ServoSection(StrictModel):
    hip_flexion: float = Field(default=1200.0, gt=0)
    hip_flexion_prosthetic: float = Field(default=500.0, gt=0)
    hip_adduction: float = Field(default=2400.0, gt=0)
    hip_rotation: float = Field(default=800.0, gt=0)
    knee: float = Field(default=600.0, gt=0)
    ankle: float = Field(default=300.0, gt=0)
    subtalar: float = Field(default=800.0, gt=0)
    mtp: float = Field(default=200.0, gt=0)
    socket_piston: float = Field(default=80000.0, gt=0)
    socket_rotation: float = Field(default=2000.0, gt=0)
    velocity_feedforward: bool = True


class GuideSection(StrictModel):
    position_stiffness_n_per_m: float = Field(default=5000.0, gt=0)
    rotation_stiffness_nm_per_rad: float = Field(default=20000.0, gt=0)
    height_stiffness_n_per_m: float = Field(default=20000.0, gt=0)
    support_share: float = Field(default=0.2, ge=0, lt=1)
    height_damping_ns_per_m: float = Field(default=8000.0, ge=0)
    damping_share: float = Field(default=1.0, ge=0)


class AnkleSection(StrictModel):
    # "two_stage": an OSL-FSM-like stance (a spring about early_angle_rad blended by phase
    # into a push-off about late_angle_rad); "pattern": about the walking pattern's angle
    mode: str = "two_stage"
    stance_load_share: float = Field(default=0.1, gt=0, lt=1)
    early_stiffness_nm_per_rad: float = Field(default=300.0, ge=0)
    early_angle_rad: float = Field(default=0.0, ge=-0.5, le=0.5)
    late_stiffness_nm_per_rad: float = Field(default=300.0, ge=0)
    late_angle_rad: float = Field(default=-0.25, ge=-0.5, le=0.5)
    late_from: float = Field(default=0.35, gt=0, lt=1)
    late_until: float = Field(default=0.60, gt=0, lt=1)
    stance_until: float = Field(default=0.67, gt=0, lt=1)
    stance_stiffness_nm_per_rad: float = Field(default=200.0, ge=0)
    stance_damping_nms_per_rad: float = Field(default=15.0, ge=0)
    # the stance impedance's angle: the walking pattern's (None) or this one (rad)
    stance_angle_rad: float | None = None
    swing_stiffness_nm_per_rad: float = Field(default=80.0, ge=0)
    swing_damping_nms_per_rad: float = Field(default=2.0, ge=0)


class InsoleSection(StrictModel):
    rate_hz: float = Field(default=100.0, gt=0, le=1000)
    heel_site: float = Field(default=0.14, ge=0, lt=1)
    mp_site: float = Field(default=0.76, gt=0, le=1)
    noise_n: float = Field(default=2.0, ge=0)
    quantum_n: float = Field(default=1.0, ge=0)


class SensorSection(StrictModel):
    encoder_bits: int = Field(default=14, ge=0, le=32)
    velocity_noise_rad_s: float = Field(default=0.01, ge=0)
    force_noise_n: float = Field(default=2.0, ge=0)
    moment_noise_nm: float = Field(default=0.2, ge=0)
    gyro_noise_rad_s: float = Field(default=0.01, ge=0)
    seed: int = 0


class OutcomeSection(StrictModel):
    fall_height_m: float = Field(default=0.65, gt=0)
    contact_force_n: float = Field(default=20.0, gt=0)


class MuJoCoConfig(StrictModel):
    """``kneectl/data/mujoco.toml`` (see the file's comments for every field)."""

    model: ModelSection = ModelSection()
    gait: GaitSection = GaitSection()
    servo: ServoSection = ServoSection()
    guide: GuideSection = GuideSection()
    ankle: AnkleSection = AnkleSection()
    insoles: InsoleSection = InsoleSection()
    sensors: SensorSection = SensorSection()
    outcome: OutcomeSection = OutcomeSection()
    terrain: TerrainSection = TerrainSection()


def _knots_ok(knots: list[tuple[float, float]]) -> bool:
    return (all(0.0 <= u < 1.0 for u, _ in knots)
            and all(a[0] < b[0] for a, b in itertools.pairwise(knots))
            and all(-10.0 <= d <= 130.0 for _, d in knots))


def load_mujoco_config(path: Path | None = None) -> MuJoCoConfig:
    """The MuJoCo device's configuration (default: the packaged ``mujoco.toml``)."""
    src = path or package_data_path("mujoco.toml")
    cfg = load_model(MuJoCoConfig, src)
    g = cfg.gait
    checks = (
        (cfg.insoles.heel_site < cfg.insoles.mp_site, "insoles.heel_site",
         "must be below mp_site"),
        *((_knots_ok(getattr(cfg.terrain, f"{k}_knee_knots")), f"terrain.{k}_knee_knots",
           "phases must rise, from 0 up to below 1, angles -10 to 130 deg")
          for k in ("ramp_up", "ramp_down", "stairs_up", "stairs_down")),
        (g.foot_flat_at < g.heel_rise_at < g.stance_share, "gait.heel_rise_at",
         "must lie between foot_flat_at and stance_share"),
        (all(0.0 <= u < 1.0 for u, _ in g.knee_knots)
         and all(a[0] < b[0] for a, b in itertools.pairwise(g.knee_knots)),
         "gait.knee_knots", "phases must rise, from 0 up to below 1"),
        (all(0.0 <= u < 1.0 for u, _ in g.sound_knee_knots)
         and all(a[0] < b[0] for a, b in itertools.pairwise(g.sound_knee_knots))
         and all(-10.0 <= d <= 130.0 for _, d in g.sound_knee_knots),
         "gait.sound_knee_knots", "phases must rise, from 0 up to below 1, angles -10 to 130 deg"),
        (all(-10.0 <= d <= 130.0 for _, d in g.knee_knots), "gait.knee_knots",
         "angles must lie within the knee's -10 to 130 deg"),
        (cfg.ankle.mode in ANKLE_MODES, "ankle.mode", f"must be one of {', '.join(ANKLE_MODES)}"),
        (cfg.ankle.late_from < cfg.ankle.late_until <= cfg.ankle.stance_until,
         "ankle.late_until", "must lie between late_from and stance_until"),
        (cfg.ankle.stance_until >= g.stance_share, "ankle.stance_until",
         "must not come before gait.stance_share (the pattern's toe-off)"),
        (cfg.model.integrator in INTEGRATORS, "model.integrator",
         f"must be one of {', '.join(INTEGRATORS)}"),
        (abs(1000.0 / cfg.insoles.rate_hz - round(1000.0 / cfg.insoles.rate_hz)) < 1e-9,
         "insoles.rate_hz", "must divide 1000 Hz (a whole number of control periods)"),
    )
    for ok, field, what in checks:
        if not ok:
            raise ConfigError(f"{src}: field '{field}': {what}")
    return cfg


def mujoco_config_for(terrain: str | None = None) -> MuJoCoConfig:
    """The packaged configuration, with ``[terrain] kind`` set to ``terrain`` (``kneectl run
    --device mujoco --terrain``; None: the file's)."""
    cfg = load_mujoco_config()
    if terrain is None:
        return cfg
    if terrain not in TERRAIN_KINDS:
        raise InputError(f"--terrain {terrain}: need one of {', '.join(TERRAIN_KINDS)}")
    return cfg.model_copy(update={"terrain": cfg.terrain.model_copy(update={"kind": terrain})})


# -- the human's walking pattern -----------------------------------------------------------------
def _min_jerk(w: float) -> float:
    return w * w * w * (10.0 - 15.0 * w + 6.0 * w * w)


def knee_nominal_rad(knots: list[tuple[float, float]], u: float) -> float:
    """The prosthetic knee's nominal angle (rad) at its own cycle phase ``u`` (0 = heel
    strike): a cosine blend between the ``(phase, deg)`` knots, periodic."""
    u %= 1.0
    ks = [*knots, (1.0, knots[0][1])]
    for (a, va), (b, vb) in itertools.pairwise(ks):
        if a <= u < b:
            w = (u - a) / (b - a)
            return math.radians(va + (vb - va) * (0.5 - 0.5 * math.cos(math.pi * w)))
    return math.radians(ks[0][1])


def foot_targets(g: GaitSection, u: float, foot_m: float, heel_strike_s: float
                 ) -> tuple[tuple[float, float], tuple[float, float], bool]:
    """Where a foot's heel and toe sites are (forward, up; m, relative to the pelvis origin,
    floor at 0) at its own phase ``u`` (0 = heel strike), and whether it is in stance.

    Stance (``u < stance_share``): the foot stays where it landed while the pelvis goes on at
    ``stride_m / cycle_s``: landing on the heel pitched up by ``heel_strike_pitch_rad``, rolling
    down about the heel to flat by ``foot_flat_at``, the heel rising about the toe from
    ``heel_rise_at`` to ``toe_off_pitch_rad``. Swing: heel and pitch from the toe-off pose to
    the next landing by minimum-jerk blends, lifted so that the lower of heel and toe clears
    the floor by ``clearance_m * sin(pi w)``.
    """
    b = g.stance_share
    vt = g.stride_m  # forward travel of the pelvis per cycle
    if u < b:
        sh = heel_strike_s - vt * u
        if u < g.foot_flat_at:
            p = g.heel_strike_pitch_rad * (1.0 - _min_jerk(u / g.foot_flat_at))
            return (sh, 0.0), (sh + foot_m * math.cos(p), foot_m * math.sin(p)), True
        if u < g.heel_rise_at:
            return (sh, 0.0), (sh + foot_m, 0.0), True
        st = sh + foot_m
        p = g.toe_off_pitch_rad * _min_jerk((u - g.heel_rise_at) / (b - g.heel_rise_at))
        return (st - foot_m * math.cos(p), -foot_m * math.sin(p)), (st, 0.0), True
    w = (u - b) / (1.0 - b)
    p0 = g.toe_off_pitch_rad
    toe0 = heel_strike_s - vt * b + foot_m
    h0 = (toe0 - foot_m * math.cos(p0), -foot_m * math.sin(p0))
    mw = _min_jerk(w)
    p = p0 + (g.heel_strike_pitch_rad - p0) * mw
    hs = h0[0] + (heel_strike_s - h0[0]) * mw
    hz = h0[1] * (1.0 - mw)
    low = min(hz, hz + foot_m * math.sin(p))
    need = g.clearance_m * math.sin(math.pi * w)
    if low < need:
        hz += need - low
    return (hs, hz), (hs + foot_m * math.cos(p), hz + foot_m * math.sin(p)), False


def _smooth_periodic(table: np.ndarray, sigma: float) -> np.ndarray:
    """Each column of ``table`` (rows one cycle, periodic) smoothed by a Gaussian of
    ``sigma`` rows (circular convolution)."""
    n = table.shape[0]
    k = np.arange(n)
    dist = np.minimum(k, n - k).astype(float)
    w = np.exp(-0.5 * (dist / sigma) ** 2)
    w /= w.sum()
    spec = np.fft.rfft(w)
    return np.fft.irfft(np.fft.rfft(table, axis=0) * spec[:, None], n=n, axis=0)


def sound_depth_share(g: GaitSection, u: float) -> float:
    """The share (0-1) of ``sound_stance_depth_m`` at the sound foot's phase ``u``: rising
    from its heel strike to ``sound_depth_in`` (minimum jerk), falling from ``heel_rise_at``
    to its toe-off."""
    if u >= g.stance_share:
        return 0.0
    a = _min_jerk(min(1.0, u / g.sound_depth_in)) if g.sound_depth_in > 0 else 1.0
    if u > g.heel_rise_at:
        a *= 1.0 - _min_jerk((u - g.heel_rise_at) / (g.stance_share - g.heel_rise_at))
    return a


PATTERN_JOINTS = ("hip_flexion_l", "knee_angle_l", "ankle_angle_l", "hip_flexion_r",
                  ANKLE_JOINT)


class WalkPattern:
    """The guided human's walking pattern, made for this model by inverse kinematics.

    Per phase of the cycle (``n`` samples; the prosthetic heel strike at 0, the sound one at
    0.5) it solves for the pelvis height and the joint angles that put both feet's heel and
    toe sites where :func:`foot_targets` wants them, the prosthetic knee at its nominal
    curve (``knee_knots``; the controller under test decides the real one). Unknowns: the
    pelvis height, the sound hip, knee and ankle flexion, the prosthetic hip flexion and ankle
    (the ankle only to make the targets reachable; the OSL ankle has its own impedance).
    Damped Gauss-Newton on finite-difference Jacobians of MuJoCo's forward kinematics, the
    sound knee's coupled joints set from the model's polynomial couplings. While the
    prosthetic foot swings, only its heel's forward position is a target and the pelvis is
    pulled softly to ``swing_height_m``.

    The result is kept as tables (``table``, its reach ``residual_m``); the servos follow
    ``setpoints``, the same pattern preloaded (``sound_stance_depth_m``: solved again with the
    sound foot's stance targets below the floor; ``preload`` the difference), which :meth:`at`
    and :meth:`slope` interpolate linearly (O(1)).
    """

    def __init__(self, model: Any, qpos: np.ndarray, g: GaitSection, n: int = 100) -> None:
        mj = _mujoco()
        self.g, self.n, self.m = g, n, model
        d = self.d = mj.MjData(model)
        d.qpos[:] = qpos
        mj.mj_kinematics(model, d)
        self._mj = mj
        self.sites = [(int(model.site(h).id), int(model.site(t).id)) for h, t in FOOT_SITES]
        self.foot_m = [float(np.linalg.norm(d.site_xpos[t] - d.site_xpos[h]))
                       for h, t in self.sites]
        hip_s = -float(d.xpos[model.body("femur_r").id][1] - d.xpos[model.body("pelvis").id][1])
        self.heel_strike_s = hip_s + g.mid_stance * g.stride_m - g.ankle_ahead_of_heel_m
        self.jq = [int(model.joint(nm).qposadr[0]) for nm in PATTERN_JOINTS]
        self.knee_q = int(model.joint(KNEE_JOINT).qposadr[0])
        self.couplings = [
            (int(model.joint(model.eq_obj1id[i]).qposadr[0]),
             int(model.joint(model.eq_obj2id[i]).qposadr[0]), model.eq_data[i][:5].copy())
            for i in range(model.neq) if model.eq_type[i] == mj.mjtEq.mjEQ_JOINT]
        self.qpos0 = model.qpos0.copy()
        rng = [model.jnt_range[model.joint(nm).id] for nm in PATTERN_JOINTS]
        self.lo = np.array([0.5] + [float(r[0]) for r in rng])
        self.hi = np.array([1.2] + [float(r[1]) for r in rng])
        self.table = np.empty((n, 1 + len(PATTERN_JOINTS)))
        self._slope: np.ndarray | None = None
        self.residual_m = np.empty(n)
        self._depth_m = 0.0  # the sound foot's stance targets on the floor
        self._solve_table(self.table, self.residual_m)
        if g.smooth_cycles > 0:
            self.table = _smooth_periodic(self.table, g.smooth_cycles * n)
        # what the servos and the pelvis guide follow (at, slope, dz_dphase): the pattern, or
        # with sound_stance_depth_m the same pattern solved for the sound foot's stance
        # targets that far below the floor - a position servo presses its foot into a
        # surface only with a set point beyond it. The pattern (table, residual_m) keeps the
        # targets on the floor, which its feet can reach (preload: the difference)
        self.setpoints = self.table
        if g.sound_stance_depth_m > 0:
            self._depth_m = g.sound_stance_depth_m
            self.setpoints = np.empty_like(self.table)
            self._solve_table(self.setpoints, np.empty(n))
            self._depth_m = 0.0
            if g.smooth_cycles > 0:
                self.setpoints = _smooth_periodic(self.setpoints, g.smooth_cycles * n)

    @property
    def preload(self) -> np.ndarray:
        """The set points' offset from the pattern (:meth:`at`'s columns; 0 without
        ``sound_stance_depth_m``)."""
        return self.setpoints - self.table

    def _solve_table(self, table: np.ndarray, residual_m: np.ndarray) -> None:
        x = np.array([self.g.swing_height_m, 0.0, 0.2, 0.0, 0.2, 0.0])
        for rep in range(2):  # the second lap starts from a converged cycle
            for k in range(self.n):
                x, r = self._solve(k / self.n, x)
                if rep:
                    table[k] = x
                    residual_m[k] = float(np.max(np.abs(r)))

    def _couple(self) -> None:
        self._couple_into(self.d)

    # what the level pattern and the terrain's (TerrainPattern) differ in
    def _foot(self, f: int, u: float, ph: float
              ) -> tuple[tuple[float, float], tuple[float, float], bool]:
        """Foot ``f``'s (0 sound, 1 prosthetic) heel and toe targets at its phase ``u`` (the
        cycle's phase ``ph``), as :func:`foot_targets`."""
        return foot_targets(self.g, u, self.foot_m[f], self.heel_strike_s)

    def _knee_rad(self, ph: float) -> float:
        """The prosthetic knee's nominal angle (rad) at the cycle's phase ``ph``."""
        return knee_nominal_rad(self.g.knee_knots, ph)

    def _swing_height_m(self, ph: float) -> float:
        """The pelvis height (m) pulled softly towards while the prosthesis swings."""
        return self.g.swing_height_m

    def _knee_in(self, x: np.ndarray, ph: float) -> float:
        """The prosthetic knee (rad) the solver's pose ``x`` uses at ``ph``."""
        return self._knee_rad(ph)

    def _swing_forward_weight(self, ph: float) -> float:
        """The weight of the swinging prosthetic heel's forward target (m per m)."""
        return 0.05

    def _extra_residuals(self, x: np.ndarray, ph: float) -> list[float]:
        """More residuals of the pose ``x`` at ``ph`` (none)."""
        return []

    def _couple_into(self, d: Any) -> None:
        """Set the sound knee's coupled joints of ``d`` from its flexion (the model's
        joint-equality polynomials, which forward kinematics alone does not apply)."""
        q0 = self.qpos0
        for a, b, c in self.couplings:
            x = d.qpos[b] - q0[b]
            d.qpos[a] = q0[a] + c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * c[4])))

    def _residual(self, x: np.ndarray, ph: float) -> np.ndarray:
        d, g = self.d, self.g
        d.qpos[2] = x[0]
        for j, q in enumerate(self.jq):
            d.qpos[q] = x[1 + j]
        d.qpos[self.knee_q] = self._knee_in(x, ph)
        self._couple()
        self._mj.mj_kinematics(self.m, d)
        fwd_w = self._swing_forward_weight(ph)
        r = []
        swing_r = False
        for f, u in ((0, (ph - 0.5) % 1.0), (1, ph % 1.0)):
            heel, toe, stance = self._foot(f, u, ph)
            if f == 0 and stance and self._depth_m > 0:
                dz = self._depth_m * sound_depth_share(g, u)
                heel, toe = (heel[0], heel[1] - dz), (toe[0], toe[1] - dz)
            soft = f == 1 and not stance
            swing_r = swing_r or soft
            for k, (site, tgt) in enumerate(zip(self.sites[f], (heel, toe), strict=True)):
                # the swinging prosthetic foot (2 joints here: the hip, the ankle): its heights
                # (the clearance) first, its heel's forward position loosely
                r.append((0.0 if k else fwd_w) * (-float(d.site_xpos[site][1]) - tgt[0]) if soft
                         else -float(d.site_xpos[site][1]) - tgt[0])
                r.append(float(d.site_xpos[site][2]) - tgt[1])
        r.append(g.swing_height_weight * (x[0] - self._swing_height_m(ph)) if swing_r else 0.0)
        if g.sound_knee_knots and g.sound_knee_weight > 0:
            us = (ph - 0.5) % 1.0
            w = g.sound_knee_weight if (us < g.stance_share or not g.sound_knee_stance_only) \
                else 0.0
            r.append(w * (x[2] - knee_nominal_rad(g.sound_knee_knots, us)))
        r.append(0.05 * (x[5] - g.swing_ankle_rad) if swing_r else 0.0)
        r.extend(self._extra_residuals(x, ph))
        return np.array(r)

    def _solve(self, ph: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = 1e-5
        r = self._residual(x, ph)
        for _ in range(30):
            jac = np.empty((len(r), len(x)))
            for j in range(len(x)):
                xp = x.copy()
                xp[j] += h
                jac[:, j] = (self._residual(xp, ph) - r) / h
            dx = np.linalg.solve(jac.T @ jac + 1e-3 * np.eye(len(x)), -jac.T @ r)
            x = np.clip(x + np.clip(dx, -0.1, 0.1), self.lo, self.hi)
            r = self._residual(x, ph)
            if float(np.max(np.abs(dx))) < 1e-7:
                break
        return x, r

    def dz_dphase(self, phase: float) -> float:
        """The pattern's pelvis height's slope (m per cycle) at ``phase``."""
        i = int((phase % 1.0) * self.n)
        t = self.setpoints
        return float(t[(i + 1) % self.n, 0] - t[i % self.n, 0]) * self.n

    def slope(self, phase: float) -> np.ndarray:
        """The rates of :meth:`at`'s columns (per cycle) at ``phase``: central differences
        of the tables, interpolated linearly."""
        if self._slope is None:
            t = self.setpoints
            self._slope = (np.roll(t, -1, axis=0) - np.roll(t, 1, axis=0)) * (0.5 * self.n)
        xk = (phase % 1.0) * self.n
        i = int(xk)
        f = xk - i
        s = self._slope
        return s[i % self.n] * (1.0 - f) + s[(i + 1) % self.n] * f

    def at(self, phase: float) -> np.ndarray:
        """Pelvis height (m) and :data:`PATTERN_JOINTS` angles (rad) at ``phase`` (cycles)."""
        xk = (phase % 1.0) * self.n
        i = int(xk)
        f = xk - i
        t = self.setpoints
        return t[i % self.n] * (1.0 - f) + t[(i + 1) % self.n] * f


class TerrainPattern(WalkPattern):
    """The walking pattern over a terrain (``[terrain]``, :class:`~kneectl.plant.terrain.
    Terrain`): the level pattern (:class:`WalkPattern`) and, from the start until two cycles
    after the last footfall that is not level-periodic, the same inverse kinematics solved
    per sample (not periodic) for the footfalls the terrain gives
    (:meth:`~kneectl.plant.terrain.Terrain.footfalls`: a heel strike every half cycle, on
    stairs one tread each, step over step).

    Per foot and stride: stance as :func:`foot_targets` but on the landing's surface (its
    height, the foot pitched as the surface); swing from the toe-off pose to the next landing
    (forward and pitch by minimum jerk, the height rising early when the next landing is
    higher, late when lower) lifted by the least ``lift * sin(pi w)`` that keeps the foot's
    lowest point ``clearance`` above the highest surface under it (the step nosing; the
    clearance ``gait.clearance_m`` on level and ramps, ``terrain.stair_clearance_m`` on
    stairs). The pelvis goes forward from footfall to footfall (each heel strike at the
    level pattern's place relative to it), its height solved; the prosthetic knee's nominal
    curve the terrain's (``terrain.stairs_up_knee_knots``, ...; blended over the swing into
    the next landing's). After the solved span, the level pattern raised to the terrain's end
    height: the same targets relative to the pelvis.
    """

    def __init__(self, model: Any, qpos: np.ndarray, g: GaitSection, terrain: Terrain,
                 n: int = 100) -> None:
        self.terrain = terrain
        self._plan: list[Footfall] | None = None
        super().__init__(model, qpos, g, n)
        t = terrain.t
        foot_m = max(self.foot_m)
        step_m = g.stride_m / 2.0
        # far enough past the terrain's end that the last strides are level ones
        last_m = terrain.end_m + 12.0 * step_m
        plan = terrain.footfalls(self.heel_strike_s, step_m, foot_m, -2, last_m)
        self._first_j = plan[0].j
        after = next(f.j for f in plan if f.s_m > terrain.end_m + step_m)
        # the first footfall the level pattern does not make: the span starts a cycle before
        # the swing into it (the pelvis path changes from the footfall before it)
        z0 = terrain.start_height_m
        first = next(b.j for a, b in itertools.pairwise(plan)
                     if abs(b.s_m - a.s_m - step_m) > 1e-9 or b.z_m != z0 or b.pitch_rad != 0.0)
        self.span_start = max(0, (first - 2) // 2 - 1)
        self.span_cycles = int(math.ceil(after / 2.0)) + 2 - self.span_start
        if plan[-1].j < 2 * (self.span_start + self.span_cycles) + 2:
            raise ConfigError("terrain: the plan ends before its solved span")  # a bug
        self.plan = plan
        self._knots = {"ramp_up": t.ramp_up_knee_knots, "ramp_down": t.ramp_down_knee_knots,
                       "stairs_up": t.stairs_up_knee_knots,
                       "stairs_down": t.stairs_down_knee_knots}
        self._lift: dict[int, float] = {}
        self._plan = plan
        self.forward_end_m = plan[-1].s_m - self._strike_ahead_m(len(plan) - 1)
        self.level_table = self.table
        self.level_setpoints = self.setpoints
        self.level_residual_m = self.residual_m
        m_rows = n * self.span_cycles
        self.table = np.empty((m_rows, self.level_table.shape[1]))
        self.residual_m = np.empty(m_rows)
        # the prosthetic knee a seventh unknown over the span: held at its nominal curve but
        # in a swing over stairs, where it bends as the foot's path over the nosing needs
        # (the level pattern's swinging prosthetic foot has only the hip and ankle, and its
        # forward place is left loose: on stairs that put its toe into the riser)
        kr = model.jnt_range[model.joint(KNEE_JOINT).id]
        self.lo = np.r_[self.lo, float(kr[0])]
        self.hi = np.r_[self.hi, float(kr[1])]
        self.knee_table = np.empty(m_rows)
        self._solve_span(self.table, self.residual_m, self.knee_table)
        self.setpoints = self.table
        if g.sound_stance_depth_m > 0:
            self._depth_m = g.sound_stance_depth_m
            self.setpoints = np.empty_like(self.table)
            self._solve_span(self.setpoints, np.empty(m_rows), np.empty(m_rows))
            self._depth_m = 0.0
        self._span_slope = np.gradient(self.setpoints, axis=0) * n
        lv = self.level_setpoints
        self._level_slope = (np.roll(lv, -1, axis=0) - np.roll(lv, 1, axis=0)) * (0.5 * n)
        self._z_end = np.zeros(self.level_table.shape[1])
        self._z_end[0] = terrain.end_height_m
        self._z_start = np.zeros(self.level_table.shape[1])
        self._z_start[0] = terrain.start_height_m

    def _solve_span(self, table: np.ndarray, residual_m: np.ndarray,
                    knee_rad: np.ndarray) -> None:
        lvl = self.level_setpoints if self._depth_m > 0 else self.level_table
        x = np.r_[lvl[0], self._knee_rad(self.span_start)]
        x[0] += self.terrain.start_height_m
        for k in range(table.shape[0]):
            x, r = self._solve(self.span_start + k / self.n, x)
            table[k] = x[:-1]
            knee_rad[k] = x[-1]
            residual_m[k] = float(np.max(np.abs(r)))

    def _stair_swing(self, ph: float) -> bool:
        """Whether the prosthetic foot swings over stairs at ``ph``."""
        if self._plan is None:
            return False
        land, nxt, u = self._landing(1, ph)
        return u >= self.g.stance_share and self._stairs(land, nxt)

    def _knee_in(self, x: np.ndarray, ph: float) -> float:
        return float(x[6]) if x.size > 6 else self._knee_rad(ph)

    def _swing_forward_weight(self, ph: float) -> float:
        return 1.0 if self._stair_swing(ph) else super()._swing_forward_weight(ph)

    def _extra_residuals(self, x: np.ndarray, ph: float) -> list[float]:
        if x.size <= 6:
            return []
        w = 0.05 if self._stair_swing(ph) else 10.0  # m per rad: loose, or held
        return [w * (float(x[6]) - self._knee_rad(ph))]

    def planned_knee_rad(self, ph: float) -> float:
        """The prosthetic knee (rad) the pattern was solved with at ``ph``: the nominal
        curve, bent over stairs in swing (an oracle knee for tests)."""
        r = self._row(ph)
        if r is None:
            return self._knee_rad(ph)
        i, f = r
        return float(self.knee_table[i] * (1.0 - f) + self.knee_table[i + 1] * f)

    def _solve(self, ph: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._plan is not None:
            # the pelvis height's bounds follow the ground under the feet
            zs = [self._landing(f, ph)[0].z_m for f in (0, 1)]
            self.lo[0] = 0.5 + min(zs)
            self.hi[0] = 1.2 + max(zs)
        return super()._solve(ph, x)

    # -- the plan ---------------------------------------------------------------------------
    def _landing(self, f: int, ph: float) -> tuple[Footfall, Footfall, float]:
        """Foot ``f``'s last footfall at the cycle's phase ``ph``, its next one, and the
        foot's own phase (cycles since that footfall, 0-1)."""
        assert self._plan is not None
        j = 2 * math.floor(ph) if f == 1 else 2 * math.floor(ph - 0.5) + 1
        i = j - self._first_j
        return self._plan[i], self._plan[i + 2], ph - j / 2.0

    def _strike_ahead_m(self, i: int) -> float:
        """How far the heel of plan entry ``i`` lands ahead of the pelvis (m): the level
        pattern's ``heel_strike_s`` less half of what its step is shorter than the level
        step (the pelvis then stays between the feet as the steps shorten on stairs)."""
        assert self._plan is not None
        if i <= 0 or self._plan[i].portion == "stairs_up":
            # up a step the pelvis stays behind the leading foot: above it, the leading
            # leg's flexed knee would hold the pelvis higher than the trailing leg reaches
            return self.heel_strike_s
        step = self._plan[i].s_m - self._plan[i - 1].s_m
        return self.heel_strike_s - 0.5 * (0.5 * self.g.stride_m - step)

    def forward_m(self, ph: float) -> tuple[float, float]:
        """The pelvis's forward position (m from its start) at ``ph`` and its rate (m per
        cycle): through each footfall's place less :meth:`_strike_ahead_m`."""
        assert self._plan is not None
        k = 2.0 * ph - self._first_j
        i = int(math.floor(k))
        if i >= len(self._plan) - 1:
            vt = self.g.stride_m
            return self.forward_end_m + vt * (ph - self._plan[-1].j / 2.0), vt
        i = max(0, i)
        pa = self._plan[i].s_m - self._strike_ahead_m(i)
        pb = self._plan[i + 1].s_m - self._strike_ahead_m(i + 1)
        return pa + (pb - pa) * (k - i), (pb - pa) * 2.0

    def portion(self, ph: float) -> str:
        """What the user is doing at ``ph`` (:data:`~kneectl.plant.terrain.TERRAIN_PORTIONS`):
        the portion of the latest footfall (``standing`` before the first step)."""
        if ph <= 0.0 or self._plan is None:
            return "standing"
        j = math.floor(2.0 * ph)
        return self._plan[min(len(self._plan) - 1, j - self._first_j)].portion

    def _strike_pitch(self, f: Footfall) -> float:
        if f.portion == "stairs_up":
            return self.terrain.t.stairs_up_strike_pitch_rad
        if f.portion == "stairs_down":
            return self.terrain.t.stairs_down_strike_pitch_rad
        return self.g.heel_strike_pitch_rad

    def _knee_rad(self, ph: float) -> float:
        if self._plan is None or not (self.span_start <= ph
                                      < self.span_start + self.span_cycles):
            return super()._knee_rad(ph)
        land, nxt, u = self._landing(1, ph)
        kn = self.g.knee_knots
        # the stance leg lowers the body onto the next tread down: its stride is a
        # descending one from the other foot's first step down on
        assert self._plan is not None
        other = self._plan[land.j + 1 - self._first_j].portion
        what = "stairs_down" if other == "stairs_down" else land.portion
        here = knee_nominal_rad(self._knots.get(what, kn), u)
        b = self.g.stance_share
        if u < b:
            return here
        mw = _min_jerk((u - b) / (1.0 - b))
        return here + mw * (knee_nominal_rad(self._knots.get(nxt.portion, kn), u) - here)

    def _swing_height_m(self, ph: float) -> float:
        if self._plan is None:
            return super()._swing_height_m(ph)
        return self.g.swing_height_m + self._landing(0, ph)[0].z_m

    def _foot(self, f: int, u: float, ph: float
              ) -> tuple[tuple[float, float], tuple[float, float], bool]:
        if self._plan is None:
            return super()._foot(f, u, ph)
        g = self.g
        land, nxt, u = self._landing(f, ph)
        pelvis, _ = self.forward_m(ph)
        fm = self.foot_m[f]
        b = g.stance_share
        sig = land.pitch_rad
        if u < b:
            sh = land.s_m - pelvis
            z = land.z_m
            toe = (sh + fm * math.cos(sig), z + fm * math.sin(sig))
            if u < g.foot_flat_at:
                p = sig + self._strike_pitch(land) * (1.0 - _min_jerk(u / g.foot_flat_at))
                if p < sig:  # toes first (down stairs): the foot rolls down about its toe
                    return (toe[0] - fm * math.cos(p), toe[1] - fm * math.sin(p)), toe, True
                return (sh, z), (sh + fm * math.cos(p), z + fm * math.sin(p)), True
            if u < g.heel_rise_at:
                return (sh, z), toe, True
            # the heel rises to the level pattern's toe-off pitch, not the surface's plus it:
            # up a ramp the trailing leg then reaches its lower toe
            p = sig + (g.toe_off_pitch_rad - sig) * _min_jerk((u - g.heel_rise_at)
                                                              / (b - g.heel_rise_at))
            return (toe[0] - fm * math.cos(p), toe[1] - fm * math.sin(p)), toe, True
        w = (u - b) / (1.0 - b)
        (hs, hz), p = self._swing_base(f, land, nxt, w)
        if self._stairs(land, nxt):
            lift = self._lift.get(land.j)
            if lift is None:
                lift = self._lift[land.j] = self._swing_lift(f, land, nxt)
            hz += lift * math.sin(math.pi * w)
        else:
            # as on level ground (foot_targets): the lower of heel and toe lifted to the
            # clearance above the surface under the foot
            ts = hs + fm * math.cos(p)
            low = min(hz, hz + fm * math.sin(p))
            ground = self.terrain.max_height_m(pelvis + min(hs, ts), pelvis + max(hs, ts))
            need = ground + g.clearance_m * math.sin(math.pi * w)
            if low < need:
                hz += need - low
        return (hs, hz), (hs + fm * math.cos(p), hz + fm * math.sin(p)), False

    @staticmethod
    def _stairs(land: Footfall, nxt: Footfall) -> bool:
        return land.portion.startswith("stairs") or nxt.portion.startswith("stairs")

    def _swing_base(self, f: int, land: Footfall, nxt: Footfall, w: float
                    ) -> tuple[tuple[float, float], float]:
        """The swinging heel (forward of the pelvis, height; m) and the foot's pitch (rad)
        before the lift, at swing phase ``w`` (0-1): as :func:`foot_targets`, from the
        toe-off pose to the landing in the pelvis's frame; up a step the foot rises first
        and goes forward after, down a step the reverse."""
        g, fm = self.g, self.foot_m[f]
        p0 = g.toe_off_pitch_rad
        toe0 = (land.s_m + fm * math.cos(land.pitch_rad), land.z_m + fm * math.sin(land.pitch_rad))
        off_m, _ = self.forward_m(land.j / 2.0 + g.stance_share)
        h0 = (toe0[0] - fm * math.cos(p0) - off_m, toe0[1] - fm * math.sin(p0))
        wx = wz = w
        step = self._stairs(land, nxt) and abs(nxt.z_m - land.z_m) > 0.01
        if step:
            if nxt.z_m > land.z_m:    # the toe leaves next to the riser ahead
                wx = min(1.0, max(0.0, (w - 0.2) / 0.8))
                wz = min(1.0, w / 0.5)
            else:                            # the nosing is behind the heel at the landing
                wx = min(1.0, w / 0.8)
                wz = min(1.0, max(0.0, (w - 0.4) / 0.6))
        mw = _min_jerk(wx)
        sig = nxt.pitch_rad
        p_land = sig + self._strike_pitch(nxt)
        p = p0 + (p_land - p0) * _min_jerk(w)
        # the heel at the landing: on the surface, or above it when the toes land first
        land_s, land_z = nxt.s_m, nxt.z_m
        if p_land < sig:
            land_s += fm * (math.cos(sig) - math.cos(p_land))
            land_z += fm * (math.sin(sig) - math.sin(p_land))
        hz = h0[1] + (land_z - h0[1]) * _min_jerk(wz)
        if not step:
            ahead = self._strike_ahead_m(nxt.j - self._first_j)
            return (h0[0] + (ahead + land_s - nxt.s_m - h0[0]) * mw, hz), p
        # on stairs, from the toe-off place to the landing over the ground (not carried
        # forward with the pelvis while it rises or drops)
        pelvis, _ = self.forward_m(land.j / 2.0 + g.stance_share + w * (1.0 - g.stance_share))
        hs = h0[0] + off_m
        return (hs + (land_s - hs) * mw - pelvis, hz), p

    def _swing_lift(self, f: int, land: Footfall, nxt: Footfall) -> float:
        """The least lift (m) of a stair swing from ``land`` to ``nxt`` that keeps the
        foot's lowest point ``stair_clearance_m`` (times sin(pi w)) above the highest
        surface under it (sampled over the swing)."""
        clear = self.terrain.t.stair_clearance_m
        fm = self.foot_m[f]
        b = self.g.stance_share
        need = 0.0
        for w in np.linspace(0.02, 0.98, 49).tolist():
            (hs, hz), p = self._swing_base(f, land, nxt, w)
            pelvis, _ = self.forward_m(land.j / 2.0 + b + w * (1.0 - b))
            ts, tz = hs + fm * math.cos(p), hz + fm * math.sin(p)
            ground = self.terrain.max_height_m(pelvis + min(hs, ts) - 0.01,
                                               pelvis + max(hs, ts) + 0.01)
            s = math.sin(math.pi * w)
            need = max(need, (ground + clear * s - min(hz, tz)) / s)
        return min(0.5, need)

    # -- what the servos follow ---------------------------------------------------------------
    def _row(self, phase: float) -> tuple[int, float] | None:
        """The solved span's row and fraction at ``phase`` (None outside it)."""
        xk = (phase - self.span_start) * self.n
        if xk < 0.0 or xk >= self.setpoints.shape[0] - 1:
            return None
        i = int(xk)
        return i, xk - i

    def _level(self, tab: np.ndarray, phase: float) -> np.ndarray:
        """The level pattern's table ``tab`` (or its slopes) at ``phase``, periodic."""
        xk = (phase % 1.0) * self.n
        i = int(xk)
        f = xk - i
        return tab[i % self.n] * (1.0 - f) + tab[(i + 1) % self.n] * f

    def at(self, phase: float) -> np.ndarray:
        r = self._row(phase)
        if r is None:
            lvl = self._level(self.level_setpoints, phase)
            return lvl + (self._z_start if phase < self.span_start else self._z_end)
        i, f = r
        t = self.setpoints
        return t[i] * (1.0 - f) + t[i + 1] * f

    def slope(self, phase: float) -> np.ndarray:
        r = self._row(phase)
        if r is None:
            return self._level(self._level_slope, phase)
        i, f = r
        s = self._span_slope
        return s[i] * (1.0 - f) + s[i + 1] * f

    def dz_dphase(self, phase: float) -> float:
        r = self._row(phase)
        if r is None:
            t = self.level_setpoints
            i = int((phase % 1.0) * self.n)
            return float(t[(i + 1) % self.n, 0] - t[i % self.n, 0]) * self.n
        i, _ = r
        t = self.setpoints
        return float(t[i + 1, 0] - t[i, 0]) * self.n

def _model_file(cfg: MuJoCoConfig, override: Path | None) -> Path:
    if override is not None:
        return override
    try:
        import myo_sim
    except ImportError:
        raise InputError("--device mujoco needs the myo-sim models: pip install "
                         "'kneectl[mujoco]'") from None
    return Path(myo_sim.__file__).resolve().parent / cfg.model.path


_LAST_WARNING: list[str] = [""]


def _on_warning(msg: str) -> None:
    """MuJoCo's warnings (by default printed and appended to MUJOCO_LOG.TXT in the working
    folder): kept for the error that ends the run (the device reads MuJoCo's warning
    counters, which are what it acts on)."""
    _LAST_WARNING[0] = str(msg).strip()


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise InputError("--device mujoco needs MuJoCo: pip install 'kneectl[mujoco]' "
                         f"({exc})") from None
    mujoco.set_mju_user_warning(_on_warning)
    return mujoco


def build_model(cfg: MuJoCoConfig, model_path: Path | None = None) -> Any:
    """The compiled ``MjModel``: myo-sim's OSL model with a plane floor, the human joints'
    servos and the pelvis guide added, the muscles switched off."""
    mj = _mujoco()
    path = _model_file(cfg, model_path)
    if not path.is_file():
        raise InputError(f"{path}: no such model file")
    try:
        spec = mj.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with the parser's message
        msg = " ".join(ln.strip() for ln in str(exc).splitlines() if ln.strip())
        raise InputError(f"{path}: MuJoCo cannot load it: {msg}") from None
    floor = None
    for g in spec.geoms:
        if g.name == "terrain":
            g.type = mj.mjtGeom.mjGEOM_PLANE
            g.size = [0.0, 0.0, 1.0]
            g.pos = [0.0, 0.0, 0.0]
            g.hfieldname = ""
            g.rgba = [0.35, 0.35, 0.38, 1.0]  # seen in the rendered frames
            floor = g
    if floor is not None:
        _add_terrain(spec, floor, Terrain(cfg.terrain))
    spec.option.integrator = getattr(mj.mjtIntegrator, INTEGRATORS[cfg.model.integrator])
    spec.option.timestep = cfg.model.timestep_s
    gains = cfg.servo.model_dump()
    try:
        for joint, gain, _col in SERVOS:
            a = spec.add_actuator(name="servo_" + joint, target=joint,
                                  trntype=mj.mjtTrn.mjTRN_JOINT)
            a.set_to_position(kp=float(gains[gain]), dampratio=1.0)
            a.ctrllimited = False
            a.forcelimited = False
        spec.worldbody.add_site(name="kneectl_guide_ref", pos=[0.0, 0.0, 0.0])
        kp_x = cfg.guide.position_stiffness_n_per_m
        kp_r = cfg.guide.rotation_stiffness_nm_per_rad
        for ax, kp in (("x", kp_x), ("y", kp_x), ("rx", kp_r), ("ry", kp_r), ("rz", kp_r)):
            a = spec.add_actuator(name="guide_" + ax, target="pelvis",
                                  trntype=mj.mjtTrn.mjTRN_SITE, refsite="kneectl_guide_ref")
            gear = [0.0] * 6
            gear[("x", "y", "", "rx", "ry", "rz").index(ax)] = 1.0
            a.gear = gear
            a.set_to_position(kp=float(kp), dampratio=1.0)
            a.ctrllimited = False
            a.forcelimited = False
        # the harness: the pelvis height pulled towards the height at which the gait's
        # lowest foot point touches the floor, with at most support_share of the body weight
        # (up or down) - the legs carry the rest, and a knee that gives way drops the pelvis
        a = spec.add_actuator(name="guide_z", target="pelvis",
                              trntype=mj.mjtTrn.mjTRN_SITE, refsite="kneectl_guide_ref")
        a.gear = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        a.set_to_position(kp=float(cfg.guide.height_stiffness_n_per_m), dampratio=1.0)
        a.ctrllimited = False
        a.forcelimited = True
        a.forcerange = [-1.0, 1.0]  # set from the body weight once compiled
        # a vertical damper on the pelvis's speed relative to the pattern's (no force at
        # rest: it carries no weight) that takes the bounce out of the foot impacts
        a = spec.add_actuator(name="guide_vz", target="pelvis",
                              trntype=mj.mjtTrn.mjTRN_SITE, refsite="kneectl_guide_ref")
        a.gear = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        a.set_to_velocity(kv=float(cfg.guide.height_damping_ns_per_m))
        a.ctrllimited = False
        a.forcelimited = True
        a.forcerange = [-1.0, 1.0]
        model = spec.compile()
    except Exception as exc:
        raise InputError(f"{path}: not the myolegs_osl model kneectl expects "
                         f"({str(exc).splitlines()[0]})") from None
    z = model.actuator("guide_z").id
    cap = cfg.guide.support_share * float(model.body_subtreemass[0]) * 9.81
    model.actuator_forcerange[z] = (-cap, cap)
    model.actuator_forcelimited[z] = cap > 0
    vz = model.actuator("guide_vz").id
    dcap = cfg.guide.damping_share * float(model.body_subtreemass[0]) * 9.81
    model.actuator_forcerange[vz] = (-dcap, dcap)
    if cap == 0:
        model.actuator_gainprm[z, 0] = 0.0
        model.actuator_biasprm[z, :] = 0.0
    # the feet's contacts as soft as a shoe's sole and heel (MuJoCo's solref time constant,
    # critically damped): the stiff default bounces a servoed heel off the floor
    feet = {int(model.body(b).id) for names in FEET for b in names}
    for g in range(model.ngeom):
        if int(model.geom_bodyid[g]) in feet:
            model.geom_solref[g] = (cfg.model.foot_contact_timeconst_s, 1.0)
    muscle = model.actuator_dyntype == mj.mjtDyn.mjDYN_MUSCLE
    model.actuator_gainprm[muscle, :] = 0.0
    model.actuator_biasprm[muscle, :] = 0.0
    model.actuator_gaintype[muscle] = mj.mjtGain.mjGAIN_FIXED
    model.actuator_biastype[muscle] = mj.mjtBias.mjBIAS_NONE
    return model


def _add_terrain(spec: Any, floor: Any, terrain: Terrain) -> None:
    """The terrain's static boxes added to the world, with the floor's contact parameters
    (the feet then meet a step as they meet the floor). Forward is the world's -y; a box
    pitched toes-up by p is turned by -p about the world's x."""
    mj = _mujoco()
    for k, ((s, x, z), (hs, hx, hz), pitch) in enumerate(terrain.boxes()):
        g = spec.worldbody.add_geom(name=f"kneectl_terrain_{k}", type=mj.mjtGeom.mjGEOM_BOX,
                                    pos=[x, -s, z], size=[hx, hs, hz],
                                    quat=[math.cos(-pitch / 2.0), math.sin(-pitch / 2.0),
                                          0.0, 0.0])
        for attr in ("contype", "conaffinity", "condim", "friction", "solref", "solimp",
                     "solmix", "margin", "gap", "priority", "group"):
            setattr(g, attr, getattr(floor, attr))
        g.rgba = [0.55, 0.50, 0.42, 1.0] if k % 2 else [0.50, 0.46, 0.40, 1.0]


class _Truth:
    """The simulator's own state per control period, in fixed blocks (no per-row
    allocation; a block of 10 000 rows more every 10 s at 1 kHz)."""

    BLOCK = 10000

    def __init__(self) -> None:
        self.blocks: list[np.ndarray] = []
        self.n = 0

    def add(self, *values: float) -> None:
        k = self.n % self.BLOCK
        if k == 0:
            self.blocks.append(np.empty((self.BLOCK, len(TRUTH_COLUMNS))))
        self.blocks[-1][k] = values
        self.n += 1

    def table(self) -> dict[str, np.ndarray]:
        if not self.blocks:
            arr = np.empty((0, len(TRUTH_COLUMNS)))
        else:
            arr = np.concatenate(self.blocks)[:self.n]
        return {c: arr[:, j].copy() for j, c in enumerate(TRUTH_COLUMNS)}


class OSLMuJoCo(Device):
    """The OSL of myo-sim's ``myolegs_osl`` in MuJoCo (see the module docstring).

    Parameters
    ----------
    control_rate_hz : float
        The controller's rate; a whole multiple of the insoles' rate and a whole fraction
        of the simulation's (1 kHz at the 1 ms time step: one ``mj_step`` per period).
    cfg : MuJoCoConfig, optional
        Default: the packaged ``mujoco.toml``.
    model_path : Path, optional
        Another copy of the model file (default: the myo-sim wheel's).
    seed : int, optional
        Sensor noise seed (default ``[sensors] seed``).
    """

    tag = "mujoco-osl"

    def __init__(self, control_rate_hz: float = 1000.0, cfg: MuJoCoConfig | None = None,
                 model_path: Path | None = None, seed: int | None = None) -> None:
        super().__init__()
        self.cfg = c = cfg or load_mujoco_config()
        self.rate = float(control_rate_hz)
        sub = 1.0 / (self.rate * c.model.timestep_s)
        per = self.rate / c.insoles.rate_hz
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise InputError(f"--rate {self.rate:g} Hz: the MuJoCo device needs a whole "
                             f"number of {c.model.timestep_s * 1e3:g} ms steps per period")
        if abs(per - round(per)) > 1e-9 or round(per) < 1:
            raise InputError(f"--rate {self.rate:g} Hz: the MuJoCo device needs a whole "
                             f"number of periods per {c.insoles.rate_hz:g} Hz insole sample")
        self.substeps = int(round(sub))
        self.periods_per_sample = int(round(per))
        self.model_path = model_path
        self.seed = c.sensors.seed if seed is None else int(seed)
        self.pattern: WalkPattern | None = None
        self.model: Any = None
        self.data: Any = None
        self.mass_kg = float("nan")
        self.ankle_torque_override_nm: float | None = None  # a peer controller's ankle torque
        self.load_factor: Any = None     # fault hooks (runtime.faults): unused by the physics
        self.actuator_gain: Any = None   # delivered / commanded knee torque at time t

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        if self.is_started:
            return
        mj = _mujoco()
        self._mj = mj
        m = self.model = build_model(self.cfg, self.model_path)
        self.data = mj.MjData(m)
        self.mass_kg = float(m.body_subtreemass[0])
        try:
            self._bind(m)
        except KeyError as exc:  # mujoco: "Invalid name 'x'. Valid names: [...]"
            found = re.search(r"Invalid name '([^']*)'", str(exc))
            what = f"no element named '{found.group(1)}'" if found else str(exc)[:80]
            raise InputError(f"{self.model_path or 'the myo-sim model'}: not the myolegs_osl "
                             f"model kneectl expects ({what})") from None
        self._reset_pose()
        self._i = 0
        self._seq = -1
        self._phase_cycles = 0.0
        self._last_phase = 0.0
        self._pressures: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._contacts()
        self._ankle_ref = float(self.pattern.at(0.0)[5]) if self.pattern is not None else 0.0
        self._bad_seen: dict[int, int] = {}
        # the last SNAPSHOTS states, one every SNAPSHOT_EVERY_S (pictures of the run's end)
        self._snap_every = max(1, int(round(SNAPSHOT_EVERY_S * self.rate)))
        self._snap_q = np.empty((SNAPSHOTS, m.nq))
        self._snap_t = np.full(SNAPSHOTS, np.nan)
        self._snap_n = 0
        self._settle()
        self.truth_log = _Truth()
        self.applied_knee_nm = 0.0
        super().start()

    def _bind(self, m: Any) -> None:
        """Look up the model's joints, actuators, bodies and sites by name."""
        self._rng = random.Random(self.seed)
        self._rng_gyro = random.Random(self.seed + 1)
        self._jq = {n: int(m.joint(n).qposadr[0]) for n, _g, _c in SERVOS}
        self._servo = [(int(m.actuator("servo_" + n).id), col) for n, _g, col in SERVOS]
        self._guide = [int(m.actuator("guide_" + a).id)
                       for a in ("x", "y", "rx", "ry", "rz", "z")]
        self._guide_vz = int(m.actuator("guide_vz").id)
        # each position actuator's kv / kp (s): the lead of its velocity feed-forward
        self._lead = np.zeros(m.nu)
        for a in range(m.nu):
            if m.actuator_gainprm[a, 0] > 0 and m.actuator_biasprm[a, 1] < 0:
                self._lead[a] = -float(m.actuator_biasprm[a, 2]) / float(m.actuator_gainprm[a, 0])
        self._knee_q = int(m.joint(KNEE_JOINT).qposadr[0])
        self._knee_v = int(m.joint(KNEE_JOINT).dofadr[0])
        self._knee_j = int(m.joint(KNEE_JOINT).id)
        self._ankle_q = int(m.joint(ANKLE_JOINT).qposadr[0])
        self._ankle_v = int(m.joint(ANKLE_JOINT).dofadr[0])
        self._knee_a = int(m.actuator(KNEE_MOTOR).id)
        self._ankle_a = int(m.actuator(ANKLE_MOTOR).id)
        self._knee_gear = float(m.actuator_gear[self._knee_a][0])
        self._ankle_gear = float(m.actuator_gear[self._ankle_a][0])
        self._knee_peak = self._knee_gear * float(m.actuator_ctrlrange[self._knee_a][1])
        self._ankle_peak = self._ankle_gear * float(m.actuator_ctrlrange[self._ankle_a][1])
        self._pelvis = int(m.body("pelvis").id)
        self._femur = int(m.body("femur_r").id)
        self._tibia_l = int(m.body("tibia_l").id)
        self._hip_site = int(m.site("hip_r").id)
        self._foot_of_body = np.full(m.nbody, -1, dtype=np.int64)
        for f, names in enumerate(FEET):
            for b in names:
                self._foot_of_body[int(m.body(b).id)] = f
        self._geom_foot = [int(self._foot_of_body[int(b)]) for b in m.geom_bodyid]
        self._sites = [(int(m.site(h).id), int(m.site(t).id)) for h, t in FOOT_SITES]
        self._force6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self._insole_acc = [0.0, 0.0, 0.0, 0.0]  # heel, MP of each foot summed (N)
        self._insole_n = 0  # ... over this many periods since the last sample
        self._q = (2.0 * math.pi / (1 << self.cfg.sensors.encoder_bits)
                   if self.cfg.sensors.encoder_bits > 0 else 0.0)

    def _settle(self) -> None:
        """Let the body settle onto its feet for ``[model] settle_s`` before the first frame
        (the knee held at its start angle by a stiff spring, the human in the first pose):
        the first contact after placing the feet is a transient, not a reading."""
        mj, m, d = self._mj, self.model, self.data
        q0 = float(d.qpos[self._knee_q])
        for _ in range(int(round(self.cfg.model.settle_s / self.cfg.model.timestep_s))):
            tau = 300.0 * (q0 - float(d.qpos[self._knee_q])) - 10.0 * float(d.qvel[self._knee_v])
            d.ctrl[self._knee_a] = min(self._knee_peak, max(-self._knee_peak, tau)) \
                / self._knee_gear
            d.ctrl[self._ankle_a] = min(self._ankle_peak, max(-self._ankle_peak, self._ankle())) \
                / self._ankle_gear
            mj.mj_step(m, d)
            self._contacts()
        d.ctrl[self._knee_a] = 0.0
        self._insole_acc[:] = [0.0, 0.0, 0.0, 0.0]
        self._insole_n = 0
        self._check_state(0.0)

    def _reset_pose(self) -> None:
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetDataKeyframe(m, d, 0)  # 'stand': upright, facing -y
        mj.mj_forward(m, d)
        self._guide_zero = [float(d.actuator_length[a]) for a in self._guide]
        self._z_offset = float(d.qpos[2]) - self._guide_zero[5]  # root z - guide length
        terrain = self._terrain = Terrain(self.cfg.terrain)
        self.pattern = (WalkPattern(m, d.qpos, self.cfg.gait) if terrain.kind == "level"
                        else TerrainPattern(m, d.qpos, self.cfg.gait, terrain))
        p = self.pattern.at(0.0)
        for n, _g, col in SERVOS:
            if col is not None:
                d.qpos[self._jq[n]] = p[col]
        d.qpos[self._knee_q] = knee_nominal_rad(self.cfg.gait.knee_knots, 0.0)
        d.qpos[self._ankle_q] = p[5]
        d.qpos[2] = p[0]
        self.pattern._couple_into(d)
        mj.mj_forward(m, d)
        lowest = min(float(d.site_xpos[s][2]) for pair in self._sites for s in pair)
        d.qpos[2] -= lowest  # feet on the floor
        if terrain.start_height_m:
            d.qpos[2] += terrain.start_height_m  # ... on the terrain's start platform
        mj.mj_forward(m, d)
        # and not in it: the feet's collision geoms may reach below their sites (a first
        # step out of a penetration kicks like an impact of tens of body weights)
        dist = [float(d.contact[c].dist) for c in range(d.ncon)]
        if dist and min(dist) < 0.0:
            d.qpos[2] -= min(dist)
            mj.mj_forward(m, d)
        for a, col in self._servo:
            d.ctrl[a] = p[col] if col is not None else 0.0
        for a, v in zip(self._guide, self._guide_zero, strict=True):
            d.ctrl[a] = v
        d.ctrl[self._guide[5]] = p[0] - self._z_offset
        self._ankle_ref = float(p[5])

    def stop(self) -> None:
        super().stop()

    # -- what the controller needs to know once -----------------------------------------------
    @property
    def pressure_rate_hz(self) -> float:
        return self.cfg.insoles.rate_hz

    @property
    def available(self) -> tuple[bool, bool, bool, bool]:
        return (True, True, True, True)

    @property
    def aux_channels(self) -> frozenset[str]:
        # the sound shank's rate and the prosthetic thigh's angle (its IMU), from the model
        return frozenset({"gyro_shank_sound", "thigh_angle"})

    @property
    def source(self) -> str:
        return f"mujoco:{self.cfg.model.path}"

    @property
    def true_knee_angle_rad(self) -> float:
        return float(self.data.qpos[self._knee_q]) if self.data is not None else NAN

    @property
    def ankle_angle_rad(self) -> float:
        return float(self.data.qpos[self._ankle_q])

    @property
    def ankle_velocity_rad_s(self) -> float:
        return float(self.data.qvel[self._ankle_v])

    @property
    def body_weight_n(self) -> float:
        return self.mass_kg * 9.81

    # -- the world ----------------------------------------------------------------------------
    def _contacts(self) -> None:
        """Each foot's total normal force (N), its heel and MP shares, the prosthetic foot's
        ground-reaction moment about the knee (N·m, as the flexion torque cancelling it)."""
        mj, m, d = self._mj, self.model, self.data
        f6 = self._force6
        tot = [0.0, 0.0]
        mp = [0.0, 0.0]
        moment = 0.0
        hs, ms = self.cfg.insoles.heel_site, self.cfg.insoles.mp_site
        axes = []
        for h, t in self._sites:
            a = d.site_xpos[h]
            u = d.site_xpos[t] - a
            ln = float(u @ u)
            axes.append((a, u, ln))
        knee_pos = d.xanchor[self._knee_j]
        knee_axis = d.xaxis[self._knee_j]
        gf = self._geom_foot
        for c in range(d.ncon):
            con = d.contact[c]
            f = gf[con.geom1]
            if f < 0:
                f = gf[con.geom2]
                if f < 0:
                    continue
            mj.mj_contactForce(m, d, c, f6)
            fn = float(f6[0])
            if fn <= 0.0:
                continue
            a, u, ln = axes[f]
            s = float((con.pos - a) @ u) / ln if ln > 0 else 0.5
            w = min(1.0, max(0.0, (s - hs) / (ms - hs)))
            tot[f] += fn
            mp[f] += fn * w
            if f == 1:
                # the contact force in world coordinates (the frame's rows are its axes)
                fw = con.frame.reshape(3, 3).T @ f6[:3]
                r = con.pos - knee_pos
                moment -= float(np.cross(r, fw) @ knee_axis)
        self._grf = (tot[0], tot[1])
        self._mp = (mp[0], mp[1])
        self._knee_moment = moment
        # the insoles' front end: each sample the mean over its sampling period (a contact
        # that chatters for 1-3 ms is not read as 0 or full load by the one instant sampled)
        acc = self._insole_acc
        acc[0] += tot[0] - mp[0]
        acc[1] += mp[0]
        acc[2] += tot[1] - mp[1]
        acc[3] += mp[1]
        self._insole_n += 1

    def _sample_pressures(self) -> tuple[float, float, float, float]:
        ins = self.cfg.insoles
        g = self._rng.gauss
        out = []
        acc, n = self._insole_acc, self._insole_n
        if n:
            mean = [v / n for v in acc]
        else:  # the first sample: the present contacts
            mean = [self._grf[0] - self._mp[0], self._mp[0], self._grf[1] - self._mp[1],
                    self._mp[1]]
        acc[:] = [0.0, 0.0, 0.0, 0.0]
        self._insole_n = 0
        for f in (0, 1):
            for v in (mean[2 * f], mean[2 * f + 1]):
                if ins.noise_n:
                    v += g(0.0, ins.noise_n)
                if ins.quantum_n:
                    v = ins.quantum_n * round(v / ins.quantum_n)
                out.append(max(0.0, v))
        return (out[0], out[1], out[2], out[3])

    def _thigh(self) -> tuple[float, float]:
        d = self.data
        hip = d.site_xpos[self._hip_site]
        knee = d.xanchor[self._knee_j]
        v = knee - hip
        # forward is world -y, the sagittal plane's normal world x (rotation about -x swings
        # the thigh forward)
        angle = math.atan2(-float(v[1]), -float(v[2]))
        self._mj.mj_objectVelocity(self.model, d, self._mj.mjtObj.mjOBJ_BODY, self._femur,
                                   self._vel6, 0)
        return angle, -float(self._vel6[0])

    def _shank_rate_sound(self) -> float:
        self._mj.mj_objectVelocity(self.model, self.data, self._mj.mjtObj.mjOBJ_BODY,
                                   self._tibia_l, self._vel6, 0)
        return -float(self._vel6[0])

    # -- per control period -------------------------------------------------------------------
    def read(self) -> SensorFrame:
        d = self.data
        s = self.cfg.sensors
        k = self._i // self.periods_per_sample
        if k != self._seq:
            self._seq = k
            self._pressures = self._sample_pressures()
        g = self._rng.gauss
        theta = float(d.qpos[self._knee_q])
        if self._q:
            theta = self._q * round(theta / self._q)
        dtheta = float(d.qvel[self._knee_v]) + (g(0.0, s.velocity_noise_rad_s)
                                                 if s.velocity_noise_rad_s else 0.0)
        moment = self._knee_moment + (g(0.0, s.moment_noise_nm) if s.moment_noise_nm else 0.0)
        fz = self._grf[1]
        if s.force_noise_n and fz > 0.0:
            fz = max(0.0, fz + g(0.0, s.force_noise_n))
        thigh, gyro = self._thigh()
        if s.gyro_noise_rad_s:
            gyro += self._rng_gyro.gauss(0.0, s.gyro_noise_rad_s)
        return SensorFrame(self._i / self.rate, self._pressures, k, theta, dtheta, moment,
                           self.applied_knee_nm, NAN, fz, thigh, gyro,
                           self._shank_rate_sound(), k / self.cfg.insoles.rate_hz)

    def _human(self, t: float) -> float:
        """The human side's targets at ``t``; returns the gait phase (cycles)."""
        gc = self.cfg.gait
        dt = 1.0 / self.rate
        if t >= gc.stand_s:
            ramp = 1.0 if gc.ramp_s <= 0 else min(1.0, (t - gc.stand_s) / gc.ramp_s)
            self._phase_cycles += dt / gc.cycle_s * ramp
        ph = self._phase_cycles
        rate_cycles_s = (self._phase_cycles - self._last_phase) * self.rate
        self._last_phase = self._phase_cycles
        d = self.data
        assert self.pattern is not None
        p = self.pattern.at(ph)
        # velocity feed-forward: a servo's set point led by kv/kp times the pattern's rate, so
        # that its damping acts on the tracking error's rate rather than on the joint's (a
        # critically damped servo otherwise lags a moving target by kv/kp, 16-48 ms)
        ff = self.cfg.servo.velocity_feedforward
        dp = self.pattern.slope(ph) * rate_cycles_s if ff else None
        for a, col in self._servo:
            if col is not None:
                d.ctrl[a] = p[col] if dp is None else p[col] + self._lead[a] * dp[col]
        z = self._guide_zero
        d.ctrl[self._guide[0]] = z[0]
        g1 = self._guide[1]
        if isinstance(self.pattern, TerrainPattern):
            fwd_m, fwd_rate = self.pattern.forward_m(ph)
            d.ctrl[g1] = z[1] - fwd_m - (self._lead[g1] * fwd_rate * rate_cycles_s if ff else 0.0)
        else:
            d.ctrl[g1] = z[1] - gc.stride_m * (ph + (self._lead[g1] * rate_cycles_s
                                                     if ff else 0.0))
        for j in (2, 3, 4):
            d.ctrl[self._guide[j]] = z[j]
        d.ctrl[self._guide[5]] = p[0] - self._z_offset
        # the damper acts on the pelvis's vertical speed relative to the pattern's
        d.ctrl[self._guide_vz] = float(self.pattern.dz_dphase(ph)) * rate_cycles_s
        self._ankle_ref = float(p[5])
        return ph

    def _ankle(self) -> float:
        if self.ankle_torque_override_nm is not None:
            return self.ankle_torque_override_nm
        a = self.cfg.ankle
        th = float(self.data.qpos[self._ankle_q])
        dth = float(self.data.qvel[self._ankle_v])
        ref = self._ankle_ref  # the walking pattern's ankle angle
        loaded = self._grf[1] > a.stance_load_share * self.body_weight_n
        if a.mode == "two_stage":
            u = self._phase_cycles % 1.0
            if not loaded or u >= a.stance_until:
                return (a.swing_stiffness_nm_per_rad * (ref - th)
                        - a.swing_damping_nms_per_rad * dth)
            w = _min_jerk(min(1.0, max(0.0, (u - a.late_from) / (a.late_until - a.late_from))))
            k = a.early_stiffness_nm_per_rad + w * (a.late_stiffness_nm_per_rad
                                                    - a.early_stiffness_nm_per_rad)
            ref = a.early_angle_rad + w * (a.late_angle_rad - a.early_angle_rad)
            return k * (ref - th) - a.stance_damping_nms_per_rad * dth
        if loaded:
            if a.stance_angle_rad is not None:
                ref = a.stance_angle_rad
            return (a.stance_stiffness_nm_per_rad * (ref - th)
                    - a.stance_damping_nms_per_rad * dth)
        return (a.swing_stiffness_nm_per_rad * (ref - th)
                - a.swing_damping_nms_per_rad * dth)

    def write(self, command: Command) -> None:
        mj, m, d = self._mj, self.model, self.data
        t = self._i / self.rate
        tau = float(command.torque_nm)
        if not math.isfinite(tau):
            tau = 0.0  # the motor driver refuses a non-finite set point: no torque
        if self.actuator_gain is not None:
            tau *= float(self.actuator_gain(t))
        tau = min(self._knee_peak, max(-self._knee_peak, tau))
        d.ctrl[self._knee_a] = tau / self._knee_gear
        ank = self._ankle()
        if not math.isfinite(ank):
            ank = 0.0  # as for the knee: a non-finite set point applies no torque
        ank = min(self._ankle_peak, max(-self._ankle_peak, ank))
        d.ctrl[self._ankle_a] = ank / self._ankle_gear
        ph = self._human(t)
        if self.load_factor is not None:
            # an overload fault: the body pressed onto the prosthesis by (factor - 1) times
            # the prosthetic foot's present load (a push, a jump down)
            lf = float(self.load_factor(t))
            d.xfrc_applied[self._femur, 2] = -(lf - 1.0) * self._grf[1] if lf != 1.0 else 0.0
        for _ in range(self.substeps):
            mj.mj_step(m, d)
        self._check_state(t)
        self.applied_knee_nm = tau
        self._contacts()
        if self._i % self._snap_every == 0:
            k = self._snap_n % SNAPSHOTS
            self._snap_q[k] = d.qpos
            self._snap_t[k] = t + 1.0 / self.rate
            self._snap_n += 1
        pelvis = d.xpos[self._pelvis]
        # the pelvis's height above the surface under it (a fall on a flight of stairs is
        # as low above its tread as one on the floor)
        ground = self._terrain.height_m(-float(pelvis[1])) if self._terrain.kind != "level" \
            else 0.0
        self.truth_log.add(t + 1.0 / self.rate, float(pelvis[2]) - ground,
                           float(d.qpos[self._knee_q]), self._grf[0], self._grf[1], tau, ph,
                           self._portion_code(ph))
        self._i += 1

    def _portion_code(self, ph: float) -> int:
        """What the user is doing at the cycle's phase ``ph``: an index into
        :data:`~kneectl.plant.terrain.TERRAIN_PORTIONS` (standing until the first step)."""
        if isinstance(self.pattern, TerrainPattern):
            return TERRAIN_PORTIONS.index(self.pattern.portion(ph))
        return 0 if ph <= 0.0 else 1

    def snapshots(self) -> tuple[np.ndarray, np.ndarray]:
        """The last states kept (times in s, ``qpos`` rows), oldest first."""
        n = min(self._snap_n, SNAPSHOTS)
        order = (np.arange(n) + (self._snap_n - n)) % SNAPSHOTS
        return self._snap_t[order].copy(), self._snap_q[order].copy()

    def _check_state(self, t: float) -> None:
        """Raise :class:`PlantDivergedError` when MuJoCo found a NaN, Inf or huge position,
        velocity or acceleration (it then resets the state to the model's start and goes on:
        a run would carry on from there as if nothing happened) or the pelvis left the
        world."""
        mj, d = self._mj, self.data
        w = mj.mjtWarning
        for kind, what in ((w.mjWARN_BADQPOS, "positions"), (w.mjWARN_BADQVEL, "velocities"),
                           (w.mjWARN_BADQACC, "accelerations")):
            if int(d.warning[kind].number) > self._bad_seen.get(int(kind), 0):
                said = f"; MuJoCo: {_LAST_WARNING[0]}" if _LAST_WARNING[0] else ""
                raise PlantDivergedError(f"the MuJoCo simulation blew up at t = {t:.3f} s "
                                         f"(bad {what}: NaN, Inf or huge{said})")
        z = float(d.qpos[2])
        if not (math.isfinite(z) and abs(z) < 10.0):
            raise PlantDivergedError(f"the MuJoCo simulation blew up at t = {t:.3f} s "
                                     f"(pelvis at z = {z:.3g} m)")

    def truth(self) -> dict[str, np.ndarray]:
        """The simulator's state after each period (columns :data:`TRUTH_COLUMNS`; forces in
        N, angles in rad, heights in m, ``gait_cycles`` the human's cycles so far;
        ``pelvis_height_m`` above the terrain's surface under the pelvis,
        ``terrain_portion_code`` an index into :data:`~kneectl.plant.terrain.
        TERRAIN_PORTIONS`, what the user is doing)."""
        return self.truth_log.table()
