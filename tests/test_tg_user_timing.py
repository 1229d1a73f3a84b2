"""Timing from the user (issue 24): the TG's ``[timing] mode = "user_split"`` (the packaged mode),
its streaming step and batch face, and its leave-one-subject-out scores on ../shared/data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kneectl.errors import ConfigError
from kneectl.recognition.portion import Portion
from kneectl.trajectory.build import TrainingCycle, build_table
from kneectl.trajectory.config import TGConfig, TimingConfig, load_tg_config
from kneectl.trajectory.generator import TrajectoryGenerator, generate_batch
from kneectl.trajectory.table import (
    PHASE_OVERRUN,
    STANCE_HELD,
    SWING_FROM_STANDING,
    CompiledTable,
)

from .test_trajectory import SRC, synthetic

FS_HZ = 100.0
CADENCE = 100.0  # steps/min: a stride of 1.2 s, 120 frames
STRIDE = 120


@pytest.fixture
def table() -> CompiledTable:
    return CompiledTable(build_table([synthetic(90.0, 50.0), synthetic(120.0, 60.0)], [SRC]))


def user_split(**kw: float) -> TGConfig:
    return TGConfig(timing=TimingConfig(mode="user_split", **kw))


def strides(shares: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heel strikes, toe-offs and cadence of consecutive strides with these stance shares."""
    hs, to = [], []
    for sh in shares:
        h = np.zeros(STRIDE, dtype=bool)
        t = np.zeros(STRIDE, dtype=bool)
        h[0] = True
        t[int(round(sh * STRIDE))] = True
        hs.append(h)
        to.append(t)
    n = STRIDE * len(shares)
    return np.concatenate(hs), np.concatenate(to), np.full(n, CADENCE)


def test_packaged_timing_is_the_users_and_the_models_default_the_table() -> None:
    """The packaged tg.toml ships user_split (issue 24); TimingConfig's own default stays the
    table's clock, so that a configuration written without [timing] keeps its behaviour."""
    from kneectl.evaluation.tg import SWING_PEAK_FLOOR_DEG

    cfg = load_tg_config()
    assert cfg.timing.mode == "user_split"
    # the evaluation's USER_FLOOR method is the packaged timing
    assert cfg.timing.swing_peak_min_deg == SWING_PEAK_FLOOR_DEG
    assert TGConfig().timing.mode == "table"
    assert TGConfig().timing.swing_peak_min_deg is None


def test_bad_timing_field_names_file_and_field(tmp_path: Path) -> None:
    p = tmp_path / "tg.toml"
    p.write_text('[timing]\nmode = "phase_variable"\n')
    with pytest.raises(ConfigError, match=r"tg\.toml: field 'timing\.mode'"):
        load_tg_config(p)
    p.write_text("[timing]\nstance_share_min = 0.7\nstance_share_max = 0.6\n")
    with pytest.raises(ConfigError, match="stance_share_min < stance_share_max"):
        load_tg_config(p)


def test_table_mode_ignores_toe_offs(table: CompiledTable) -> None:
    """The table's clock ("table" mode) does not read toe-off events."""
    hs, to, cad = strides([0.66, 0.66, 0.66])
    por = np.full(hs.size, int(Portion.CTW))
    a = generate_batch(table, FS_HZ, por, hs, cad, config=TGConfig())
    b = generate_batch(table, FS_HZ, por, hs, cad, config=TGConfig(), toe_off_prosthetic=to)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_batch_is_the_step_loop_exactly(table: CompiledTable) -> None:
    hs, to, cad = strides([0.62, 0.66, 0.55, 0.7])
    por = np.full(hs.size, int(Portion.CTW))
    cfg = user_split()
    out = generate_batch(table, FS_HZ, por, hs, cad, config=cfg, toe_off_prosthetic=to)
    tg = TrajectoryGenerator.from_config(table, FS_HZ, config=cfg)
    for k in range(hs.size):
        o = tg.step(Portion.CTW, bool(hs[k]), float(cad[k]), toe_off_prosthetic=bool(to[k]))
        assert out["knee_angle_deg"][k] == o.knee_angle_deg
        assert out["cycle_fraction"][k] == o.cycle_fraction
        assert out["flags"][k] == o.flags


def test_swing_starts_at_the_users_toe_off_and_fills_the_stride(table: CompiledTable) -> None:
    """A user whose stance takes 0.66 of the stride (the table's 0.6): from the second stride
    on the table's stance lasts until the toe-off and its swing ends with the stride."""
    hs, to, cad = strides([0.66, 0.66, 0.66])
    por = np.full(hs.size, int(Portion.CTW))
    user = generate_batch(table, FS_HZ, por, hs, cad, config=user_split(),
                          toe_off_prosthetic=to)
    shipped = generate_batch(table, FS_HZ, por, hs, cad, config=TGConfig())
    k_off = int(round(0.66 * STRIDE))
    for s in (1, 2):
        f = user["cycle_fraction"][s * STRIDE: (s + 1) * STRIDE]
        # the stance plays the table's 0-0.6 over the user's 0-0.66 (no swing before toe-off)
        assert f[k_off - 1] < 0.6 <= f[k_off]
        assert f[k_off - 1] > 0.58
        assert f[k_off] == pytest.approx(0.6)
        # and the swing the table's 0.6-1 over what is left: it ends with the stride
        assert f[-1] == pytest.approx(1.0 - 0.4 / (STRIDE - k_off), abs=1e-9)
        assert not user["flags"][s * STRIDE: (s + 1) * STRIDE].any() & PHASE_OVERRUN
    # the table's clock reaches the table's toe-off 0.06 of a stride before the user's
    g = shipped["cycle_fraction"][STRIDE: 2 * STRIDE]
    assert g[k_off - 1] > 0.6


def test_a_first_step_from_standing_is_on_the_tables_timing(table: CompiledTable) -> None:
    """A first step from standing (the default cadence's clock, nothing measured): the table's
    swing. Stretched over the rest of a default stride it had landed the foot on a knee flexed
    52 deg in MuJoCo (red team)."""
    n = 200
    contact = np.ones((n, 2), dtype=bool)
    contact[60:, 0] = False  # the prosthetic foot leaves at 60 and stays up
    load = np.where(np.arange(n) < 55, 0.5, 0.0)
    thigh = np.where(np.arange(n) >= 58, 1.0, 0.0)  # the thigh swings forward
    args = (table, FS_HZ, np.full(n, int(Portion.STA)), np.zeros(n, dtype=bool),
            np.full(n, np.nan))
    user = generate_batch(*args, contact=contact, load_prosthetic=load, config=user_split(),
                          thigh_rate_rad_s=thigh)
    shipped = generate_batch(*args, contact=contact, load_prosthetic=load, config=TGConfig(),
                             thigh_rate_rad_s=thigh)
    assert (shipped["flags"] & SWING_FROM_STANDING).any()  # the case is a first step
    np.testing.assert_array_equal(user["cycle_fraction"], shipped["cycle_fraction"])


def test_stance_waits_for_the_toe_off(table: CompiledTable) -> None:
    """A learned user whose toe-off comes late in this stride: the stance is held before the
    table's swing (flag stance_held), as a gate would."""
    hs, to, cad = strides([0.6, 0.6])
    to[STRIDE + int(0.6 * STRIDE)] = False
    late = STRIDE + int(0.7 * STRIDE)
    to[late] = True
    por = np.full(hs.size, int(Portion.CTW))
    out = generate_batch(table, FS_HZ, por, hs, cad, config=user_split(),
                         toe_off_prosthetic=to)
    f = out["cycle_fraction"]
    held = slice(STRIDE + int(0.61 * STRIDE), late)
    assert (f[held] < 0.6).all()
    assert (out["flags"][held] & STANCE_HELD).all()
    assert f[late] == pytest.approx(0.6)


def test_learned_share_is_rate_bounded_and_believes_plausible_strides(
        table: CompiledTable) -> None:
    tg = TrajectoryGenerator.from_config(table, FS_HZ, config=user_split(
        max_stance_share_change_per_stride=0.02))
    hs, to, cad = strides([0.6, 0.7, 0.7, 0.3, 0.6])
    shares = []
    for k in range(hs.size):
        tg.step(Portion.CTW, bool(hs[k]), CADENCE, toe_off_prosthetic=bool(to[k]))
        if k % STRIDE == 0:
            shares.append(tg._share)
    assert math.isnan(shares[0])  # nothing measured before the first whole stride
    assert shares[1] == pytest.approx(0.6)  # the first measured stride is taken as it is
    assert shares[2] == pytest.approx(0.62)  # 0.7 measured: moved by the bound only
    assert shares[3] == pytest.approx(0.64)
    assert shares[4] == pytest.approx(0.64)  # 0.3: an event lost, not believed


def test_user_split_with_contacts_ends_the_swing_with_the_stride(table: CompiledTable) -> None:
    """With the contact gate (a foot that leaves at 0.68 of the stride), the table's clock
    has played 0.32 of its 0.4 swing when the foot lands (the knee still flexed for the
    landing); the user's split plays all of it over the 0.32 left of the stride."""
    n = STRIDE * 3
    k = np.arange(n) % STRIDE
    own = k < int(0.68 * STRIDE)
    other = (k < int(0.1 * STRIDE)) | (k >= int(0.5 * STRIDE))
    hs = k == 0
    por = np.full(n, int(Portion.CTW))
    cad = np.full(n, CADENCE)
    ct = np.stack([own, other], axis=1)
    shipped = generate_batch(table, FS_HZ, por, hs, cad, contact=ct, config=TGConfig())
    user = generate_batch(table, FS_HZ, por, hs, cad, contact=ct, config=user_split())
    last = slice(2 * STRIDE, 3 * STRIDE)
    end = 3 * STRIDE - 1
    assert shipped["cycle_fraction"][end] < 0.93
    assert user["cycle_fraction"][end] > 0.98  # 1 - 0.4 / 39: one frame before the strike
    assert not (user["flags"][last] & PHASE_OVERRUN).any()
    assert user["knee_angle_deg"][end] < shipped["knee_angle_deg"][end] - 2.0


def test_stream_in_table_mode_is_the_offline_prediction(table: CompiledTable) -> None:
    """The evaluation's streamed TG with the table's timing places each frame where the
    offline prediction does (so that only the timing differs between the two TG columns)."""
    from kneectl.evaluation.tg import predict_cycle, stream_user_timed

    c = synthetic(100.0, 55.0)
    n = int(round(120.0 / 100.0 * 200.0))
    grid = np.arange(n) / n
    c = type(c)(c.label, c.portion, 100.0, grid, np.interp(grid, c.cycle, c.knee_angle_deg),
                None, None, 0.6)
    streamed = stream_user_timed(table, [c, c], TGConfig(), 200.0)
    offline, _, _ = predict_cycle(table, "CTW", 100.0, grid)
    for s in streamed:
        np.testing.assert_allclose(s, offline, atol=1e-9)


def swing_peaks(out: dict[str, np.ndarray]) -> list[float]:
    f, a = out["cycle_fraction"], out["knee_angle_deg"]
    return [float(a[s * STRIDE:(s + 1) * STRIDE][f[s * STRIDE:(s + 1) * STRIDE] >= 0.6].max())
            for s in range(f.size // STRIDE)]


def swing_table() -> CompiledTable:
    """A table whose swing peak (0.8 of the cycle; toe-off at 0.6) is 45 deg at 90 and 55 deg
    at 120 steps/min."""
    cyc = []
    for cadence, amp in ((90.0, 45.0), (120.0, 55.0)):
        c = np.linspace(0, 1, 201)
        ang = np.where(c < 0.6, 10.0 * np.sin(np.pi * c / 0.6) ** 2,
                       amp * np.sin(np.pi * (c - 0.6) / 0.4) ** 2)
        cyc.append(TrainingCycle(f"swing{cadence}", "CTW", cadence, c, ang, 0.0 * c, None))
    return CompiledTable(build_table(cyc, [SRC]))


def test_swing_floor_lifts_a_low_swing_peak_at_a_bounded_rate() -> None:
    """At 100 steps/min the table's swing peak is about 48 deg: with a floor of 55 it rises
    to 55 by at most the scale's step per stride; stance untouched, no jump at toe-off."""
    table = swing_table()
    hs, to, cad = strides([0.6] * 12)
    por = np.full(hs.size, int(Portion.CTW))
    off = generate_batch(table, FS_HZ, por, hs, cad, config=TGConfig())
    cfg = TGConfig(timing=TimingConfig(swing_peak_min_deg=55.0,
                                       max_swing_gain_change_per_stride=0.02))
    on = generate_batch(table, FS_HZ, por, hs, cad, config=cfg)
    p_off, p_on = swing_peaks(off), swing_peaks(on)
    assert 46.0 < max(p_off) < 51.0
    # the scale moves at the first heel strike (frame 0) by one step, then one per stride
    assert all(b >= a - 1e-9 for a, b in zip(p_on, p_on[1:], strict=False))  # monotone
    assert p_on[0] - p_off[0] < 0.02 * p_off[0] + 0.05
    assert np.diff(p_on).max() < 0.02 * max(p_off) + 0.05  # bounded: about 1 deg per stride
    assert p_on[-1] == pytest.approx(55.0, abs=0.5)  # reached within the twelve strides
    assert p_on[3] < 54.0  # ... but not at once
    st = off["cycle_fraction"] < 0.6
    np.testing.assert_array_equal(on["knee_angle_deg"][st], off["knee_angle_deg"][st])
    assert np.abs(np.diff(on["knee_angle_deg"])).max() <= \
        np.abs(np.diff(off["knee_angle_deg"])).max() * 1.2 + 1e-9


def test_swing_floor_is_off_below_its_cadence() -> None:
    table = swing_table()
    hs, to, _ = strides([0.6] * 6)
    cad = np.full(hs.size, 80.0)
    por = np.full(hs.size, int(Portion.CTW))
    cfg = TGConfig(timing=TimingConfig(swing_peak_min_deg=55.0,
                                       swing_floor_min_cadence_steps_per_min=90.0))
    a = generate_batch(table, FS_HZ, por, hs, cad, config=cfg)
    b = generate_batch(table, FS_HZ, por, hs, cad, config=TGConfig())
    np.testing.assert_array_equal(a["knee_angle_deg"], b["knee_angle_deg"])


@pytest.fixture(scope="module")
def gait_lab_folds() -> list:  # type: ignore[type-arg]
    from kneectl.datasets.tg_cycles import load_wbds, speed_model
    from kneectl.evaluation.tg import Recipe, _gaitlab_folds, gait_lab_pool

    from .conftest import SHARED_DATA

    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    wbds = load_wbds(SHARED_DATA)
    recipe = Recipe(speed_model(SHARED_DATA, "schwartz"), wbds.cadence_steps_per_min,
                    wbds.leg_length_m)
    return _gaitlab_folds(gait_lab_pool(SHARED_DATA), recipe)


def test_gait_lab_scores_the_user_timed_tg(gait_lab_folds: list) -> None:  # type: ignore[type-arg]
    """Every gait-lab LOSO curve has the user-timed TG scored beside the others, its RMSE
    split exactly into offset and shape, and the bar's parts computed from the folds."""
    from kneectl.evaluation.tg import USER_FLOOR, USER_TIMED, method_scores, user_timing_bar

    assert gait_lab_folds and all(USER_TIMED in f.angle for f in gait_lab_folds)
    for f in gait_lab_folds:
        assert f.angle[USER_TIMED] ** 2 == pytest.approx(
            f.angle_bias[USER_TIMED] ** 2 + f.angle_shape[USER_TIMED] ** 2, rel=1e-9)
    scores = method_scores(gait_lab_folds)
    assert [s.method for s in scores] == [USER_TIMED, USER_FLOOR, "TG", "mean curve",
                                          "nearest curve"]
    # the learned timing moves the swing: not the shipped TG's prediction on every curve
    assert any(abs(f.angle[USER_TIMED] - f.angle["TG"]) > 0.1 for f in gait_lab_folds)
    bar = user_timing_bar(gait_lab_folds)
    assert bar["met"] == float(bar["rmse_below_mean_curve"] and bar["paired_p_below_alpha"]
                               and bar["swing_timing_within_bar"])
    assert 0.0 < bar["p_value"] <= 1.0


def test_a_first_stride_begun_before_any_cadence_keeps_its_time(table: CompiledTable) -> None:
    """Without contacts (a gait-lab trial begun mid-walk) the first heel strike comes before
    any cadence: the stride runs on the default cadence's clock, and once the cadence is
    known the time since the strike still counts - not a stride held at phase 0 and then
    replayed late (which had cost 20-25 deg RMSE on single-stride C3D knees)."""
    hs, to, cad = strides([0.6, 0.6])
    first_cadence = 40  # the other foot's strike: a cadence from frame 40 on
    cad[:first_cadence] = np.nan
    por = np.full(hs.size, int(Portion.CTW))
    default = TrajectoryGenerator.from_config(table, FS_HZ, config=user_split())
    stride_default = 120.0 * FS_HZ / default._default_cadence  # frames
    for cfg in (user_split(), TGConfig()):
        out = generate_batch(table, FS_HZ, por, hs, cad, config=cfg, toe_off_prosthetic=to)
        frac = out["cycle_fraction"]
        # the clock runs from the strike on the default cadence
        assert frac[first_cadence - 1] == pytest.approx((first_cadence - 1) / stride_default)
        assert frac[first_cadence - 1] > 0.2
        if cfg.timing.mode == "user_split":
            # ... and goes on from where it was: no jump back to the strike's phase
            assert frac[first_cadence] >= frac[first_cadence - 1] - 1e-12
            assert frac[first_cadence] - frac[first_cadence - 1] < 0.05
        else:  # the table's clock: the time since the strike over the stride at the cadence
            assert frac[first_cadence] == pytest.approx(first_cadence / STRIDE)
    # with contacts the gate decides a first step: the knee waits at the strike's phase
    ct = np.zeros((hs.size, 2), dtype=bool)
    ct[:72, 0] = True
    ct[60:, 1] = True
    gated = generate_batch(table, FS_HZ, por, hs, cad, config=user_split(), contact=ct)
    assert np.all(gated["cycle_fraction"][:first_cadence] == 0.0)


def test_a_lone_strike_without_cadence_plays_one_stance_and_stands(table: CompiledTable) -> None:
    """No contacts, one strike and never a cadence (a stray event in a standing trial): the
    default cadence's clock plays the stance up to terminal stance and holds there - no swing
    on an assumed cadence."""
    n = 600
    hs = np.zeros(n, dtype=bool)
    hs[10] = True
    cad = np.full(n, np.nan)
    por = np.full(n, int(Portion.CTW))
    for cfg in (user_split(), TGConfig()):
        tg = TrajectoryGenerator.from_config(table, FS_HZ, config=cfg)
        out = generate_batch(table, FS_HZ, por, hs, cad, config=cfg)
        frac = out["cycle_fraction"]
        assert frac.max() < tg.terminal
        assert frac[-1] == pytest.approx(tg.terminal, abs=1e-6)
        assert np.all(out["flags"][-100:] & STANCE_HELD)
        assert out["knee_angle_deg"][-1] == out["knee_angle_deg"][-100]


def test_a_missing_toe_off_releases_the_stance_at_the_largest_share(table: CompiledTable) -> None:
    """user_split without contacts: a stride whose toe-off event is missing is held at the
    table's toe-off only up to stance_share_max of the stride, then swings; it teaches no
    stance share (the next strides keep the learned one)."""
    hs, to, cad = strides([0.6, 0.6, 0.6, 0.6, 0.6])
    third = slice(2 * STRIDE, 3 * STRIDE)
    lost = to.copy()
    lost[third] = False
    por = np.full(hs.size, int(Portion.CTW))
    cfg = user_split()
    ref = generate_batch(table, FS_HZ, por, hs, cad, config=cfg, toe_off_prosthetic=to)
    out = generate_batch(table, FS_HZ, por, hs, cad, config=cfg, toe_off_prosthetic=lost)
    peak_ref = ref["knee_angle_deg"][third].max()
    peak = out["knee_angle_deg"][third].max()
    assert peak > 0.9 * peak_ref  # it swings (held all stride it had peaked at stance level)
    held = int(np.count_nonzero(out["flags"][third] & STANCE_HELD))
    assert held <= (cfg.timing.stance_share_max - 0.6) * STRIDE + 2
    # the stride taught nothing: the next stride is the reference's, frame for frame
    np.testing.assert_array_equal(out["knee_angle_deg"][3 * STRIDE:],
                                  ref["knee_angle_deg"][3 * STRIDE:])


def test_a_toe_off_before_any_cadence_starts_no_swing(table: CompiledTable) -> None:
    """No contacts: a toe-off event while the stride still runs on the assumed cadence (an
    event lost from the other foot) starts no swing - the fraction never jumps to the table's
    toe-off and back - and the clock goes on once a cadence is measured."""
    n = 300
    hs = np.zeros(n, dtype=bool)
    hs[10] = True
    to = np.zeros(n, dtype=bool)
    to[40] = True
    cad = np.full(n, np.nan)
    cad[120:] = CADENCE
    por = np.full(n, int(Portion.CTW))
    out = generate_batch(table, FS_HZ, por, hs, cad, config=user_split(), toe_off_prosthetic=to)
    frac = out["cycle_fraction"][10:]
    assert np.diff(frac).min() >= -1e-12  # forward only
    assert frac[120 - 10] > frac[119 - 10]  # the measured cadence moves it on
