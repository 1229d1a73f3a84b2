"""Validation of the Trajectory Generator on data its table was not built from, beside the
trivial baselines on the same folds.

Every fold leaves out whole subjects (or a whole data set), so that near-duplicate curves of one
population - Bovi's adult Natural and S tasks, cadence 109.8 vs 109.7 steps/min - always fall
in the same fold:

* **Bovi, leave-one-age-group-out**: a table from one age group's five level-walking speed
  classes predicts each curve of the other group at its cadence (stairs: the other group's one
  curve per portion);
* **cross-dataset**: a table from Bovi (adults) predicts Schwartz (children) and back;
* **gait-lab, leave-one-subject-out**: the shipped table's recipe (the measured cycles pooled at
  their mean cadence + the speed model's modelled cadences, :mod:`kneectl.trajectory.build`)
  from every other subject's cycles - BMClab's pilot subject (walk1 + walk2) and
  BiomecII2018_gait_n, gait-pig.c3d, and the four biomechZoo children's Straight and Turn
  trials (a Turn trial's approach, turning and exit strides) - predicts each cycle of the
  held-out subject;
* **unseen gait-lab trials, shipped table** (item: a knee zero that fits the user): the
  packaged table on the C3D trials it was not built from, without offset, with the offset from
  a standing calibration (biomechZoo's Static trials) and with the offset learned from the
  knee's first stride (scored on the later strides only);
* **timing from the user** (issue 24): on the gait-lab folds, beside the shipped TG, the TG
  with ``[timing] mode = "user_split"`` run as at run time - the streaming
  :class:`~kneectl.trajectory.generator.TrajectoryGenerator` over each held-out knee's strides
  in time order, fed the heel strikes, the files' toe-offs and the cadence, so that the stance
  share it uses is learned from that knee's earlier strides only (:func:`stream_user_timed`);
* **modelled entries**: the extended table's modelled cadences against Bovi and Schwartz at
  those cadences, beside the measured-only tables that clamp to their nearest entry.

Baselines on every fold: the **mean of the training curves** (a constant curve, ignoring
cadence and pressures) and the **nearest-cadence training curve**. Errors: RMSE over complete
cycles of the knee angle (deg) and moment (N·m/kg). The targets below were fixed before
measuring; a protocol passes when the TG meets them and beats both baselines.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kneectl.datasets.tg_cycles import (
    BIOMECHZOO_DIR,
    BOVI_SOURCE,
    C3D_FILE,
    SCHWARTZ_FILE,
    biomechzoo_cycles,
    bmclab_cycles,
    bovi_cycles,
    c3d_cycles,
    c3d_standing_knee_deg,
    load_wbds,
    schwartz_cycles,
    speed_model,
    subject_of,
    wbds_model_cadences,
)
from kneectl.errors import InputError
from kneectl.recognition.portion import Portion
from kneectl.trajectory.build import (
    SpeedModel,
    TrainingCycle,
    build_table,
    modelled_cycles,
    pooled_cycle,
)
from kneectl.trajectory.config import GateConfig, TGConfig, TimingConfig
from kneectl.trajectory.generator import TrajectoryGenerator
from kneectl.trajectory.knee_zero import offset_from_standing, offset_from_strides
from kneectl.trajectory.table import CompiledTable, SpeedFitInfo, TableFile, load_table

# fixed before measuring (pre-registered; never loosened after a measurement)
ANGLE_TARGET_DEG = 5.0
MOMENT_TARGET = 0.15
UNSEEN_ANGLE_TARGET_DEG = 6.0   # unseen gait-lab trial, shipped table, with the user's offset
UNSEEN_ANGLE_AIM_DEG = 3.0

METHODS = ("TG", "mean curve", "nearest curve")
PAIRED_ALPHA = 0.05  # the paired comparison's two-sided level (fixed before it was first run)
PAIRED_TIE = 1e-9    # |RMSE difference| below this is a tie (deg or N·m/kg)


def predict_cycle(table: CompiledTable, portion: str, cadence: float, cycle: np.ndarray,
                  pressures: np.ndarray | None = None, mode: str = "time",
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    n = table.n_phases
    ang = np.empty(cycle.size)
    mom = np.empty(cycle.size)
    flags = 0
    por = Portion[portion]  # the training cycle's label -> the enum the table is keyed by
    for k, c in enumerate(np.clip(cycle, 0.0, 1.0 - 1e-9)):
        pos = c * n
        ph = int(pos)
        p = None if pressures is None else (float(pressures[k, 0]), float(pressures[k, 1]),
                                            float(pressures[k, 2]), float(pressures[k, 3]))
        a, m, f = table.evaluate(por, ph, pos - ph, cadence, p, mode)
        ang[k], mom[k] = a, m
        flags |= f
    return ang, mom, flags


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMSE over the samples where both are finite (C3D outputs have gaps)."""
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean((a[ok] - b[ok]) ** 2))) if ok.any() else float("nan")


def _bias(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.mean(a[ok] - b[ok])) if ok.any() else float("nan")


def _at(c: TrainingCycle, x: np.ndarray, moment: bool = False) -> np.ndarray:
    y = c.knee_moment_nm_per_kg if moment else c.knee_angle_deg
    if y is None:
        raise ValueError(f"{c.label}: no knee moment (a cycle without one cannot be scored "
                         "on the moment)")
    return np.asarray(np.interp(x, c.cycle, y), dtype=np.float64)


def _normative_table(cycles: list[TrainingCycle]) -> CompiledTable:
    """A table from normative curves: the speed dimension by regression, the cadence model
    chosen by inner CV over the training curves only (``build_table``'s ``speed_fit="cv"``)."""
    return CompiledTable(build_table(cycles, [BOVI_SOURCE], linear_variant=True,
                                     group_of=lambda c: subject_of(c.label)))


@dataclass
class Fold:
    """One held-out curve: RMSE of the TG and of the two baselines (NaN: no moment)."""

    protocol: str
    label: str
    subject: str
    portion: str
    cadence_steps_per_min: float
    angle: dict[str, float]
    moment: dict[str, float]
    angle_bias_tg_deg: float
    flags: int
    angle_shape: dict[str, float] = field(default_factory=dict)
    """Angle RMSE after removing each method's own mean offset (deg): the error left once
    the user's knee offset is calibrated (:mod:`kneectl.trajectory.knee_zero`)."""
    angle_bias: dict[str, float] = field(default_factory=dict)
    """Each method's mean angle error (prediction minus curve, deg)."""
    angle_first_stride: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(METHODS, float("nan")))
    """Angle RMSE with each method's offset learned on the same knee's first stride of the
    held-out subject (NaN for that first stride itself, and where there is none)."""
    landmarks: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per method, :func:`landmark_errors` (prediction minus curve: swing peak deg and ms,
    stance-flexion peak deg)."""


def _shape(a: np.ndarray, ref: np.ndarray) -> float:
    return _rmse(a - _bias(a, ref), ref)


# the gait-cycle landmarks (fixed before they were first measured): the swing peak is the
# knee's largest flexion in 50-95 % of the cycle, the stance-flexion peak its largest in
# 0-35 %; a stride lasts 120 / cadence s (two steps)
SWING_WINDOW = (0.50, 0.95)
STANCE_WINDOW = (0.0, 0.35)
SWING_TIMING_BAR_MS = 40.0  # issue 24: the TG's mean swing-peak timing error, gait-lab LOSO
LANDMARKS = ("swing_peak_deg", "swing_peak_ms", "stance_peak_deg")


def _peak(x: np.ndarray, y: np.ndarray, window: tuple[float, float]) -> tuple[float, float]:
    """(value, cycle fraction) of the largest finite ``y`` with ``x`` in ``window``."""
    sel = (x >= window[0]) & (x <= window[1]) & np.isfinite(y)
    if not sel.any():
        return float("nan"), float("nan")
    i = np.flatnonzero(sel)[int(np.argmax(y[sel]))]
    return float(y[i]), float(x[i])


def landmark_errors(x: np.ndarray, pred: np.ndarray, ref: np.ndarray,
                    cadence_steps_per_min: float) -> dict[str, float]:
    """Prediction minus curve at the landmarks: swing peak height (deg) and time (ms), and
    the stance-flexion peak's height (deg)."""
    stride_ms = 120.0 / cadence_steps_per_min * 1000.0
    sp, sx = _peak(x, pred, SWING_WINDOW)
    rp, rx = _peak(x, ref, SWING_WINDOW)
    tp, _ = _peak(x, pred, STANCE_WINDOW)
    tr, _ = _peak(x, ref, STANCE_WINDOW)
    return {"swing_peak_deg": sp - rp, "swing_peak_ms": (sx - rx) * stride_ms,
            "stance_peak_deg": tp - tr}


def _fold(protocol: str, held: TrainingCycle, tab: CompiledTable,
          train: list[TrainingCycle], offsets: dict[str, float] | None = None,
          extra: dict[str, np.ndarray] | None = None) -> Fold:
    """The TG (``tab``) and the baselines from ``train`` (same portion) on ``held``;
    ``extra``: further methods' angle predictions at ``held.cycle`` (scored on the angle)."""
    x = held.cycle
    same = [c for c in train if c.portion == held.portion]
    a, m, f = predict_cycle(tab, held.portion, held.cadence_steps_per_min, x)
    mean_a = np.mean([_at(c, x) for c in same], axis=0)
    near = min(same, key=lambda c: abs(c.cadence_steps_per_min - held.cadence_steps_per_min))
    preds = {"TG": a, "mean curve": mean_a, "nearest curve": _at(near, x), **(extra or {})}
    ang = {k: _rmse(v, held.knee_angle_deg) for k, v in preds.items()}
    shape = {k: _shape(v, held.knee_angle_deg) for k, v in preds.items()}
    bias = {k: _bias(v, held.knee_angle_deg) for k, v in preds.items()}
    first = (dict.fromkeys(METHODS, float("nan")) if offsets is None else
             {k: _rmse(v + offsets[k], held.knee_angle_deg) for k, v in preds.items()})
    mom = dict.fromkeys(METHODS, float("nan"))
    if held.knee_moment_nm_per_kg is not None:
        with_m = [c for c in same if c.knee_moment_nm_per_kg is not None]
        ref = held.knee_moment_nm_per_kg
        near_m = min(with_m, key=lambda c: abs(c.cadence_steps_per_min
                                               - held.cadence_steps_per_min))
        mom = {"TG": _rmse(m, ref),
               "mean curve": _rmse(np.mean([_at(c, x, True) for c in with_m], axis=0), ref),
               "nearest curve": _rmse(_at(near_m, x, True), ref)}
    marks = {k: landmark_errors(x, v, held.knee_angle_deg, held.cadence_steps_per_min)
             for k, v in preds.items()}
    return Fold(protocol, held.label, subject_of(held.label), held.portion,
                held.cadence_steps_per_min, ang, mom, _bias(a, held.knee_angle_deg), f, shape,
                bias, first, marks)


# --- the protocols ---------------------------------------------------------------------------

BOVI_LOGO = "Bovi, leave-one-age-group-out (level walking)"
BOVI_STAIRS = "Bovi, leave-one-age-group-out (stairs)"
CROSS = "cross-dataset (Bovi <-> Schwartz)"
GAITLAB = "gait-lab, leave-one-subject-out (shipped recipe)"


SpeedFits = list[tuple[str, str, list[SpeedFitInfo]]]
"""(protocol, what the table was trained on, the inner CV's choices) per outer-fold table."""


def _bovi_folds(bovi: list[TrainingCycle], choices: SpeedFits | None = None) -> list[Fold]:
    out = []
    for group in ("young", "adult"):
        train = [c for c in bovi if f":{group}:" not in c.label]
        tab = _normative_table(train)
        if choices is not None:
            other = "adult" if group == "young" else "young"
            choices.append((BOVI_LOGO.split(" (")[0], f"Bovi {other}",
                            list(tab.table.speed_fit or [])))
        for held in bovi:
            if f":{group}:" in held.label:
                proto = BOVI_LOGO if held.portion == "CTW" else BOVI_STAIRS
                out.append(_fold(proto, held, tab, train))
    return out


def _cross_folds(bovi: list[TrainingCycle], sz: list[TrainingCycle],
                 choices: SpeedFits | None = None) -> list[Fold]:
    level = [c for c in bovi if c.portion == "CTW"]
    out = []
    for held_set, train, name in ((sz, level, "Bovi"), (level, sz, "Schwartz")):
        tab = _normative_table(train)
        if choices is not None:
            choices.append((CROSS, name, list(tab.table.speed_fit or [])))
        out += [_fold(CROSS, h, tab, train) for h in held_set]
    return out


@dataclass(frozen=True)
class Recipe:
    """The shipped table's recipe: the speed model and WBDS's cadences and leg length."""

    model: SpeedModel
    wbds_cadences: tuple[float, ...]
    leg_length_m: float


def recipe_table(cycles: list[TrainingCycle], recipe: Recipe) -> TableFile:
    """A table by the shipped recipe (``table build bmclab wbds``) from ``cycles``: the level
    cycles pooled at their mean cadence plus the modelled cadences."""
    from kneectl.datasets.tg_cycles import WbdsCadence

    cads = [c.cadence_steps_per_min for c in cycles]
    base = pooled_cycle(cycles, "pooled", model=recipe.model, leg_length_m=recipe.leg_length_m)
    wb = WbdsCadence((), recipe.wbds_cadences, recipe.leg_length_m, 0)
    targets = wbds_model_cadences(wb, (min(cads), max(cads)))
    mod = modelled_cycles(base, recipe.model, targets, recipe.leg_length_m)
    # the bins are one pooled curve and the speed model's curves made from it: the speed
    # dimension already is a regression, with nothing independent to cross-validate over
    return build_table([base, *mod], [BOVI_SOURCE], linear_variant=False, speed_fit="bins")


GAITLAB_BIOMECHZOO = ("Straight", "Turn")
"""The biomechZoo conditions in the gait-lab pool (issue 24: the straight and the turning
trials; a Turn trial's cycles are its approach, turn and exit strides, scored as level
walking: the TG has no curve entries, docs/turns.md)."""


def gait_lab_pool(data_dir: Path) -> list[TrainingCycle]:
    """Every gait-lab cycle the project may use for the leave-one-subject-out protocol, each
    knee's strides in time order: BMClab (walk1, walk2, BiomecII2018_gait_n), gait-pig.c3d,
    and the biomechZoo Straight and Turn trials (:data:`GAITLAB_BIOMECHZOO`)."""
    pool = bmclab_cycles(data_dir)
    if (data_dir / C3D_FILE).exists():
        pool += c3d_cycles(data_dir / C3D_FILE)
    if (data_dir / BIOMECHZOO_DIR).is_dir():
        pool += biomechzoo_cycles(data_dir, GAITLAB_BIOMECHZOO)
    return pool


USER_TIMED = "TG, user timing"
"""The TG with ``[timing] mode = "user_split"`` and no swing floor (issue 24), scored on the
gait-lab folds."""
USER_FLOOR = "TG, user timing + swing floor"
"""The same with the swing-peak floor (``swing_peak_min_deg``) at :data:`SWING_PEAK_FLOOR_DEG`:
the packaged ``tg.toml``'s timing, i.e. the shipped TG."""
SWING_PEAK_FLOOR_DEG = 55.0  # issue 24: the swing peak that clears the toe (fixed, not fitted)
USER_TIMING_FS_HZ = 200.0
"""Frame rate (Hz) at which the evaluation streams the TG over a held-out stride."""
USER_METHODS = (USER_TIMED, USER_FLOOR, *METHODS)


def user_timing_config(train: list[TrainingCycle],
                       timing: TimingConfig | None = None) -> TGConfig:
    """The packaged TG configuration with ``user_split`` timing and the table's toe-off (the
    gate's ``stance_fraction``) at the training cycles' mean toe-off fraction: the table's
    swing begins where its training curves' did (training data only)."""
    from kneectl.trajectory.config import load_tg_config

    offs = [c.foot_off_fraction for c in train if c.foot_off_fraction is not None]
    if not offs:
        raise ValueError("user_timing_config: no training cycle with a measured toe-off")
    cfg = load_tg_config()
    gate = GateConfig.model_validate({**cfg.gate.model_dump(),
                                      "stance_fraction": float(np.mean(offs))})
    # the packaged timing settings with user_split and without the swing floor (the floor is
    # its own method, USER_FLOOR)
    tm = timing or TimingConfig.model_validate({**cfg.timing.model_dump(),
                                                "mode": "user_split",
                                                "swing_peak_min_deg": None})
    return TGConfig(gate=gate, timing=tm, knee=cfg.knee, build=cfg.build)


def stream_user_timed(tab: CompiledTable, strides: list[TrainingCycle], config: TGConfig,
                      fs_hz: float = USER_TIMING_FS_HZ) -> list[np.ndarray]:
    """The streaming TG over one knee's strides in time order, as the PRM would feed it: a
    heel strike at each stride's start, a toe-off at its measured ``foot_off_fraction`` (none
    where it is not measured) and the stride's cadence, at ``fs_hz`` frames a second (the
    stride lasts 120 / cadence s). Returns per stride the knee angle (deg) at its
    ``cycle`` samples. The generator's state carries over from stride to stride, so that what
    it learns of the user comes from the earlier strides only."""
    tg = TrajectoryGenerator.from_config(tab, fs_hz, "right", "time", config)
    out = []
    for c in strides:
        n = max(2, int(round(120.0 / c.cadence_steps_per_min * fs_hz)))
        k_off = (-1 if c.foot_off_fraction is None
                 else int(np.ceil(c.foot_off_fraction * n)))
        ang = np.empty(n)
        for k in range(n):
            ang[k] = tg.step(Portion.CTW, k == 0, c.cadence_steps_per_min,
                             toe_off_prosthetic=k == k_off).knee_angle_deg
        out.append(np.asarray(np.interp(c.cycle, np.arange(n) / n, ang), dtype=np.float64))
    return out


def _gaitlab_folds(pool: list[TrainingCycle], recipe: Recipe) -> list[Fold]:
    out = []
    for subj in dict.fromkeys(subject_of(c.label) for c in pool):
        train = [c for c in pool if subject_of(c.label) != subj]
        tab = CompiledTable(recipe_table(train, recipe))
        cfg = user_timing_config(train)
        cfg_floor = cfg.model_copy(update={"timing": cfg.timing.model_copy(
            update={"swing_peak_min_deg": SWING_PEAK_FLOOR_DEG})})
        held = [h for h in pool if subject_of(h.label) == subj]
        user: dict[str, dict[str, np.ndarray]] = {h.label: {} for h in held}
        for knee in dict.fromkeys(_knee_of(h.label) for h in held):
            strides = [h for h in held if _knee_of(h.label) == knee]  # in time order
            for name, c in ((USER_TIMED, cfg), (USER_FLOOR, cfg_floor)):
                for h, a in zip(strides, stream_user_timed(tab, strides, c), strict=True):
                    user[h.label][name] = a
        learned: dict[str, dict[str, float]] = {}
        for h in held:
            knee = _knee_of(h.label)
            f = _fold(GAITLAB, h, tab, train, learned.get(knee), user[h.label])
            # the knee's first stride: every method learns its offset there (not scored)
            learned.setdefault(knee, {k: -b for k, b in f.angle_bias.items()})
            out.append(f)
    return out


def _knee_of(label: str) -> str:
    """Which knee a cycle is of: subject and side ('bmclab:walk1:R' -> 'bmclab:pilot:R')."""
    parts = label.split(":")
    side = parts[-1] if label.startswith("bmclab:") else parts[1]
    return f"{subject_of(label)}:{side[0].upper()}"


SHIPPED_SOURCES = "BMClab table (the shipped sources)"
POOL_TABLE = "every other gait-lab subject's table"
TABLE_CHOICES = (SHIPPED_SOURCES, POOL_TABLE, "mean curve")


@dataclass(frozen=True)
class TableChoice:
    """Issue 24's "more people in the table", measured before shipping: one held-out subject
    (not a BMClab one), its curves' mean angle RMSE (deg) per table, each streamed with the
    shipped timing (``user_split`` + swing floor)."""

    subject: str
    curves: int
    rmse_deg: dict[str, float]
    per_curve: dict[str, list[float]] = field(default_factory=dict)


def table_choice(pool: list[TrainingCycle], recipe: Recipe, folds: list[Fold],
                 ) -> list[TableChoice]:
    """Per gait-lab subject outside BMClab: the shipped recipe's table from BMClab's cycles only
    (the sources ``make table`` ships), streamed over the held-out knee's strides with the
    shipped timing, against the same recipe from every other subject's cycles (BMClab,
    gait-pig.c3d and the other biomechZoo children) and the mean of every other subject's
    curves - both as the leave-one-subject-out ``folds`` scored them (:data:`USER_FLOOR`,
    ``mean curve``: the same table, timing and strides)."""
    scored = {f.label: f for f in folds if f.protocol == GAITLAB}
    # the BMClab table: the same for every held-out subject (none of them is BMClab's)
    bmc = [c for c in pool if c.label.startswith("bmclab:")]
    tab = CompiledTable(recipe_table(bmc, recipe))
    cfg = user_timing_config(bmc)
    cfg = cfg.model_copy(update={"timing": cfg.timing.model_copy(
        update={"swing_peak_min_deg": SWING_PEAK_FLOOR_DEG})})
    out = []
    for subj in dict.fromkeys(subject_of(c.label) for c in pool):
        if subj.startswith("bmclab:"):
            continue
        held = [c for c in pool if subject_of(c.label) == subj]
        bmc_rmse: dict[str, float] = {}
        for knee in dict.fromkeys(_knee_of(h.label) for h in held):
            strides = [h for h in held if _knee_of(h.label) == knee]  # in time order
            for h, a in zip(strides, stream_user_timed(tab, strides, cfg), strict=True):
                bmc_rmse[h.label] = _rmse(a, h.knee_angle_deg)
        per = {SHIPPED_SOURCES: [bmc_rmse[h.label] for h in held],
               POOL_TABLE: [scored[h.label].angle[USER_FLOOR] for h in held],
               "mean curve": [scored[h.label].angle["mean curve"] for h in held]}
        out.append(TableChoice(subj, len(held), {k: float(np.mean(v)) for k, v in per.items()},
                               per))
    return out


TRAJ_TG = "TG (kneectl trajectory)"
TRAJ_TABLE_CLOCK = "TG, table clock"
TRAJ_BOVI = "Bovi natural-speed mean"
TRAJ_METHODS = (TRAJ_TG, TRAJ_TABLE_CLOCK, TRAJ_BOVI)


@dataclass(frozen=True)
class TrialKnee:
    """One knee of a gait-lab C3D trial run as ``kneectl trajectory`` runs it (the shipped
    table and TG on the file's strikes, toe-offs and cadence, no plantar pressures): per method
    the per-cycle angle RMSE (deg) over the complete cycles between the file's strikes."""

    trial: str
    side: str
    subject: str
    per_cycle: dict[str, list[float]]
    bias_deg: float
    """The shipped TG's mean error over the cycles (prediction minus the file, deg)."""

    @property
    def cycles(self) -> int:
        return len(self.per_cycle[TRAJ_TG])

    def rmse(self, method: str) -> float:
        return float(np.mean(self.per_cycle[method]))


def trajectory_trials(data_dir: Path, shipped: TableFile) -> list[TrialKnee]:
    """Every knee of the biomechZoo Straight and Turn trials and gait-pig.c3d through the
    shipped TG as ``kneectl trajectory`` runs a C3D trial (:func:`kneectl.datasets.c3d.
    trial_events`; the packaged ``tg.toml``), beside the same TG on the table's own clock and
    Bovi et al.'s two natural-speed curves' mean stretched between the same strikes (the
    textbook curve of issue 24; Bovi's data has no licence: used to check, not shipped)."""
    from kneectl.datasets.c3d import read_c3d_trial, trial_events
    from kneectl.trajectory.config import load_tg_config
    from kneectl.trajectory.generator import generate_batch

    natural = [c for c in bovi_cycles(data_dir) if c.label.endswith(":Natural")]
    files = []
    if (data_dir / BIOMECHZOO_DIR).is_dir():
        files += sorted((data_dir / BIOMECHZOO_DIR).glob("Straight_*.c3d"))
        files += sorted((data_dir / BIOMECHZOO_DIR).glob("Turn_*.c3d"))
    if (data_dir / C3D_FILE).exists():
        files.append(data_dir / C3D_FILE)
    tab = CompiledTable(shipped)
    cfg = load_tg_config()
    table_clock = cfg.model_copy(update={"timing": cfg.timing.model_copy(
        update={"mode": "table"})})
    out = []
    for f in files:
        for side in ("right", "left"):
            tr = read_c3d_trial(f, side)
            if tr.knee_angle_deg is None:
                continue
            ev = trial_events(tr, side)
            por = np.full(tr.t.size, int(Portion.CTW), dtype=np.int64)
            pred = {m: generate_batch(tab, tr.rate_hz, por, ev.heel_strike,
                                      ev.cadence_steps_per_min, None, side, "time",
                                      config=c, toe_off_prosthetic=ev.toe_off)["knee_angle_deg"]
                    for m, c in ((TRAJ_TG, cfg), (TRAJ_TABLE_CLOCK, table_clock))}
            per: dict[str, list[float]] = {m: [] for m in TRAJ_METHODS}
            errs = []
            st = tr.strikes[side]
            for a, b in zip(st[:-1], st[1:], strict=True):
                sel = (tr.t >= a) & (tr.t < b)
                ref = tr.knee_angle_deg[sel]
                if sel.sum() < 10 or not np.isfinite(ref).any():
                    continue
                x = (tr.t[sel] - a) / (b - a)
                bovi = np.mean([np.interp(x, c.cycle, c.knee_angle_deg) for c in natural],
                               axis=0)
                for m in (TRAJ_TG, TRAJ_TABLE_CLOCK):
                    per[m].append(_rmse(pred[m][sel], ref))
                per[TRAJ_BOVI].append(_rmse(bovi, ref))
                errs.append(_bias(pred[TRAJ_TG][sel], ref))
            if per[TRAJ_TG]:
                out.append(TrialKnee(f.name, side, subject_of(f"{f.name}:{side}"), per,
                                     float(np.mean(errs))))
    return out


@dataclass
class UnseenCycle:
    """One cycle of a gait-lab trial the shipped table was not built from (angle RMSE, deg)."""

    label: str
    subject: str
    cadence_steps_per_min: float
    no_offset: dict[str, float]            # TG, mean curve, nearest curve
    standing: dict[str, float] | None      # offset from the subject's Static trial
    first_stride: dict[str, float] | None  # offset learned from the knee's first stride
    offsets_deg: tuple[float, float]       # standing, first stride (NaN: not available)


def _unseen(data_dir: Path, shipped: TableFile) -> list[UnseenCycle]:
    """The shipped table on the C3D level-walking cycles it was not built from."""
    cycles: list[TrainingCycle] = []
    if (data_dir / BIOMECHZOO_DIR).is_dir():
        cycles += biomechzoo_cycles(data_dir)
    if (data_dir / C3D_FILE).exists():
        cycles += c3d_cycles(data_dir / C3D_FILE)
    tab = CompiledTable(shipped)
    bmc = bmclab_cycles(data_dir)
    standing: dict[tuple[str, str], float] = {}
    for f in sorted((data_dir / BIOMECHZOO_DIR).glob("Static_*.c3d")):
        for side in ("left", "right"):
            standing[(f.stem.split("_", 1)[1][:6], side)] = offset_from_standing(
                c3d_standing_knee_deg(f, side), shipped)
    out = []
    first: dict[tuple[str, str], float] = {}
    for c in cycles:  # cycles of one side come in time order
        side = c.label.split(":")[1]
        key = (c.label.split(":")[0], side)
        a, _, _ = predict_cycle(tab, "CTW", c.cadence_steps_per_min, c.cycle)
        mean_a = np.mean([_at(b, c.cycle) for b in bmc], axis=0)
        near = min(bmc, key=lambda b: abs(b.cadence_steps_per_min - c.cadence_steps_per_min))
        base = {"TG": a, "mean curve": mean_a, "nearest curve": _at(near, c.cycle)}
        res = {k: _rmse(v, c.knee_angle_deg) for k, v in base.items()}
        st = standing.get((subject_of(c.label), side))
        st_res = (None if st is None else
                  {k: _rmse(v + st, c.knee_angle_deg) for k, v in base.items()})
        fs_res = None
        if key in first:
            off = first[key]
            fs_res = {k: _rmse(v + off, c.knee_angle_deg) for k, v in base.items()}
        else:  # the knee's first complete stride: learn, do not score
            first[key] = offset_from_strides(c.knee_angle_deg, a)
        out.append(UnseenCycle(c.label, subject_of(c.label), c.cadence_steps_per_min, res,
                               st_res, fs_res,
                               (float("nan") if st is None else st,
                                first[key] if fs_res is not None else float("nan"))))
    return out


@dataclass
class ModelledCheck:
    """A normative curve at a modelled cadence: angle RMSE (deg, after removing each
    prediction's mean offset: the labs' knee zeros differ) and moment RMSE (N·m/kg)."""

    label: str
    cadence_steps_per_min: float
    speed_model: str
    angle: dict[str, float]
    moment: dict[str, float]


MODELLED_METHODS = ("modelled entries", "clamped nearest entry (pooled)",
                    "clamped nearest entry (per-cycle bins)")


def _modelled_checks(data_dir: Path, bovi: list[TrainingCycle], sz: list[TrainingCycle],
                     recipe_s: Recipe, recipe_b: Recipe) -> list[ModelledCheck]:
    """Bovi against the shipped recipe (Schwartz's slopes) and Schwartz against the recipe with
    Bovi's slopes (each speed model tested on the other laboratory's curves), at the cadences in
    84-126 steps/min outside the measured BMClab span, beside the tables without modelled
    entries (the pooled measured bin; the per-cycle bins of the earlier default table), which
    clamp to their nearest entry."""
    from kneectl.datasets.tg_cycles import MODELLED_RANGE_STEPS_PER_MIN

    bmc = bmclab_cycles(data_dir)
    cads = [c.cadence_steps_per_min for c in bmc]
    lo, hi = MODELLED_RANGE_STEPS_PER_MIN
    pooled = CompiledTable(build_table([pooled_cycle(bmc, "pooled")], [BOVI_SOURCE]))
    per_cycle = CompiledTable(build_table(bmc, [BOVI_SOURCE], speed_fit="bins"))
    out = []
    for held_set, recipe in ((bovi, recipe_s), (sz, recipe_b)):
        ext = CompiledTable(recipe_table(bmc, recipe))
        for h in held_set:
            c = h.cadence_steps_per_min
            if h.portion != "CTW" or not lo <= c <= hi or min(cads) <= c <= max(cads):
                continue
            ang, mom = {}, {}
            for name, tab in zip(MODELLED_METHODS, (ext, pooled, per_cycle), strict=True):
                a, m, _ = predict_cycle(tab, "CTW", c, h.cycle)
                ang[name] = _rmse(a - _bias(a, h.knee_angle_deg), h.knee_angle_deg)
                mom[name] = _rmse(m, h.knee_moment_nm_per_kg if h.knee_moment_nm_per_kg
                                  is not None else np.full_like(m, np.nan))
            out.append(ModelledCheck(h.label, c, recipe.model.name, ang, mom))
    return out


def standing_vs_late_stance(data_dir: Path) -> list[tuple[str, str, float, float]]:
    """The assumption behind :func:`~kneectl.trajectory.knee_zero.offset_from_standing`,
    checked where a subject has a Static trial: (subject, side, knee angle in quiet standing,
    mean late-stance extension of the same knee's walking cycles), deg."""
    from kneectl.trajectory.build import terminal_stance_extension_deg

    cycles = biomechzoo_cycles(data_dir) if (data_dir / BIOMECHZOO_DIR).is_dir() else []
    out = []
    for f in sorted((data_dir / BIOMECHZOO_DIR).glob("Static_*.c3d")):
        subj = f.stem.split("_", 1)[1][:6]
        for side in ("left", "right"):
            own = [c for c in cycles if subject_of(c.label) == subj
                   and c.label.split(":")[1] == side]
            if own:
                out.append((subj, side, c3d_standing_knee_deg(f, side),
                            terminal_stance_extension_deg(own)))
    return out


@dataclass
class TGResults:
    folds: list[Fold]
    unseen: list[UnseenCycle]
    modelled: list[ModelledCheck]
    inverse_dynamics: list[tuple[str, float, float, float]]
    shipped_created_by: str
    standing_check: list[tuple[str, str, float, float]] = field(default_factory=list)
    summary: dict[str, float] = field(default_factory=dict)
    speed_fits: SpeedFits = field(default_factory=list)
    """The cadence model each outer-fold table's inner CV chose (normative protocols)."""
    table_choice: list[TableChoice] = field(default_factory=list)
    """The BMClab-only table against every other gait-lab subject's (:func:`table_choice`)."""
    trajectory_trials: list[TrialKnee] = field(default_factory=list)
    """The shipped TG on gait-lab C3D trials as ``kneectl trajectory`` runs them."""


def _stats(values: list[float]) -> tuple[float, float]:
    v = [x for x in values if np.isfinite(x)]
    return (float(np.mean(v)), float(np.max(v))) if v else (float("nan"), float("nan"))


def protocol_summary(folds: list[Fold]) -> dict[str, dict[str, tuple[float, float]]]:
    """Per protocol and quantity ('angle', 'moment'), per method: (mean, worst) RMSE."""
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for proto in dict.fromkeys(f.protocol for f in folds):
        fs = [f for f in folds if f.protocol == proto]
        for q in ("angle", "angle_first_stride", "angle_shape", "moment"):
            out[f"{proto}|{q}"] = {m: _stats([getattr(f, q)[m] for f in fs]) for m in METHODS}
    return out


def landmark_summary(folds: list[Fold]) -> dict[str, dict[str, dict[str, float]]]:
    """Per protocol, per method, per landmark: the mean absolute error ('abs'), the mean
    signed error ('bias') and the number of curves ('n') over the held-out curves."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for proto in dict.fromkeys(f.protocol for f in folds):
        fs = [f for f in folds if f.protocol == proto and f.landmarks]
        per: dict[str, dict[str, float]] = {}
        for m in METHODS:
            for lm in LANDMARKS:
                v = np.array([f.landmarks[m][lm] for f in fs])
                v = v[np.isfinite(v)]
                per.setdefault(m, {})
                per[m][f"{lm}|abs"] = float(np.mean(np.abs(v))) if v.size else float("nan")
                per[m][f"{lm}|bias"] = float(np.mean(v)) if v.size else float("nan")
                per[m][f"{lm}|n"] = float(v.size)
        out[proto] = per
    return out


SIGN_FLIP_ENUMERATE_MAX = 24
"""Up to this many differences :func:`sign_flip_p` enumerates the sign patterns one by one;
beyond, it meets in the middle (:func:`_sign_flip_p_split`)."""
SIGN_FLIP_MAX = 44  # two halves of at most 2**22 signed sums each (~34 MB apiece)


def sign_flip_p(d: np.ndarray) -> float:
    """Two-sided p-value of the exact sign-flip (paired permutation) test that the paired
    differences ``d`` have mean 0: the share of the ``2**n`` sign patterns whose |mean| is at
    least the observed one (NaN without a finite difference; at most :data:`SIGN_FLIP_MAX`).

    Under the null hypothesis each difference is as likely positive as negative, so every
    pattern of signs is equally likely; with n differences the smallest p-value is
    ``2 / 2**n`` (n = 4: 0.125, so no four-curve comparison can reach 0.05).

    Up to :data:`SIGN_FLIP_ENUMERATE_MAX` differences the patterns are enumerated. Beyond,
    every pattern is still counted, by meeting in the middle: the ``2**h`` signed sums of the
    first half and the ``2**(n-h)`` of the second (sorted), and per first-half sum ``a`` the
    second-half sums ``b`` with ``|a + b|`` at least the observed (two binary searches), so
    that the test stays exact, ties included, at ``O(2**(n/2) n)`` (Horowitz & Sahni 1974's
    split for subset sums; Good 2005, *Permutation, Parametric and Bootstrap Tests of
    Hypotheses*, 3rd ed., sec. 3.6, for the test).

    Examples
    --------
    >>> sign_flip_p(np.array([-1.0, -2.0, -3.0, -4.0]))
    0.125
    """
    v = np.asarray(d, dtype=np.float64)
    v = v[np.isfinite(v)]
    n = v.size
    if n == 0:
        return float("nan")
    if n > SIGN_FLIP_MAX:
        raise ValueError(f"sign_flip_p: {n} differences (exact test for at most "
                         f"{SIGN_FLIP_MAX})")
    if n > SIGN_FLIP_ENUMERATE_MAX:
        return _sign_flip_p_split(v)
    obs = abs(float(v.sum())) * (1 - 1e-12)
    bits = np.arange(n, dtype=np.int64)
    hits = 0
    chunk = 1 << min(n, 16)
    for start in range(0, 1 << n, chunk):
        codes = np.arange(start, start + chunk, dtype=np.int64)[:, None]
        signs = 1.0 - 2.0 * ((codes >> bits) & 1)
        hits += int(np.count_nonzero(np.abs(signs @ v) >= obs))
    return hits / float(1 << n)


def _signed_sums(v: np.ndarray) -> np.ndarray:
    """Every ``sum(s_i v_i)`` over the ``2**len(v)`` sign patterns."""
    out = np.zeros(1)
    for x in v:
        out = np.concatenate((out + x, out - x))
    return out


def _sign_flip_p_split(v: np.ndarray) -> float:
    """:func:`sign_flip_p` by meeting in the middle (every pattern counted)."""
    obs = abs(float(v.sum())) * (1 - 1e-12)
    if obs == 0.0:
        return 1.0  # every pattern's |sum| is at least 0
    h = v.size // 2
    first = _signed_sums(v[:h])
    second = np.sort(_signed_sums(v[h:]))
    # a + b >= obs, or a + b <= -obs (disjoint: obs > 0)
    hi = second.size - np.searchsorted(second, obs - first, side="left")
    lo = np.searchsorted(second, -obs - first, side="right")
    return float(int(hi.sum()) + int(lo.sum())) / float(2 ** v.size)


def per_subject_differences(folds: list[Fold], method: str, baseline: str,
                            quantity: str = "angle") -> np.ndarray:
    """Per held-out subject, the mean over its curves of ``method``'s RMSE minus
    ``baseline``'s (``quantity``: as :func:`paired_methods`), in the folds' subject order: the
    paired test's unit when the curves of one subject are not independent."""
    per: dict[str, list[float]] = {}
    nan = float("nan")
    for f in folds:
        x = getattr(f, quantity).get(method, nan) - getattr(f, quantity).get(baseline, nan)
        if np.isfinite(x):
            per.setdefault(f.subject, []).append(x)
    d = np.array([float(np.mean(v)) for v in per.values()])
    d[np.abs(d) < PAIRED_TIE] = 0.0
    return d


@dataclass(frozen=True)
class Paired:
    """The TG against one baseline over the held-out curves of a protocol and quantity."""

    protocol: str
    quantity: str
    baseline: str
    n: int
    mean_difference: float
    """Mean over the curves of TG RMSE minus the baseline's (negative: the TG is better)."""
    tg_better: int
    """Curves on which the TG's RMSE is the lower."""
    p_value: float

    @property
    def verdict(self) -> str:
        if not np.isfinite(self.p_value) or self.p_value >= PAIRED_ALPHA:
            return "no difference shown"
        return "TG better" if self.mean_difference < 0 else "TG worse"


def paired_comparison(folds: list[Fold]) -> list[Paired]:
    """Per protocol, quantity and baseline: the per-curve RMSE differences TG minus baseline,
    their mean and the exact sign-flip test (:func:`sign_flip_p`). The curves are taken as
    independent pairs; curves of one subject or one fold are not, so the p-values are if
    anything too small."""
    out = []
    for proto in dict.fromkeys(f.protocol for f in folds):
        fs = [f for f in folds if f.protocol == proto]
        for q in ("angle", "angle_first_stride", "angle_shape", "moment"):
            for base in METHODS[1:]:
                nan = float("nan")
                d = np.array([getattr(f, q).get("TG", nan) - getattr(f, q).get(base, nan)
                              for f in fs])
                d = d[np.isfinite(d)]
                # the same prediction by two routes (stairs: one training curve) differs in
                # the last bits only: a tie, not a win
                d[np.abs(d) < PAIRED_TIE] = 0.0
                if not d.size:
                    continue
                out.append(Paired(proto, q, base, int(d.size), float(d.mean()),
                                  int(np.count_nonzero(d < 0)), sign_flip_p(d)))
    return out


@dataclass(frozen=True)
class MethodScore:
    """One method over a protocol's held-out curves (angle, deg; swing-peak time, ms)."""

    method: str
    n: int
    rmse_mean_deg: float
    rmse_worst_deg: float
    offset_mean_deg: float
    """Mean over the curves of |the method's mean error| (its offset)."""
    shape_mean_deg: float
    """Mean over the curves of the RMSE left after removing that offset (RMSE^2 = offset^2 +
    shape^2 per curve)."""
    swing_peak_deg: float
    swing_peak_ms: float
    stance_peak_deg: float
    worst_subject: str
    worst_subject_rmse_deg: float
    """The subject whose curves' mean RMSE is the largest, and that mean."""


def method_scores(folds: list[Fold], protocol: str = GAITLAB,
                  methods: tuple[str, ...] = USER_METHODS) -> list[MethodScore]:
    """Per method (that every curve of ``protocol`` has): RMSE, offset and shape, landmark
    errors (mean absolute) and the worst subject."""
    fs = [f for f in folds if f.protocol == protocol]
    out = []
    for m in methods:
        if not fs or any(m not in f.angle for f in fs):
            continue
        rm = np.array([f.angle[m] for f in fs])
        per_subj: dict[str, list[float]] = {}
        for f in fs:
            per_subj.setdefault(f.subject, []).append(f.angle[m])
        worst = max(per_subj, key=lambda s: float(np.mean(per_subj[s])))

        def lm(key: str, name: str = m) -> float:
            v = np.array([f.landmarks[name][key] for f in fs])
            v = v[np.isfinite(v)]
            return float(np.mean(np.abs(v))) if v.size else float("nan")

        out.append(MethodScore(m, len(fs), float(np.mean(rm)), float(np.max(rm)),
                               float(np.mean([abs(f.angle_bias[m]) for f in fs])),
                               float(np.mean([f.angle_shape[m] for f in fs])),
                               lm("swing_peak_deg"), lm("swing_peak_ms"), lm("stance_peak_deg"),
                               worst, float(np.mean(per_subj[worst]))))
    return out


def paired_methods(folds: list[Fold], method: str, baseline: str, quantity: str = "angle",
                   protocol: str = GAITLAB) -> Paired:
    """``method`` against ``baseline`` over ``protocol``'s curves: per-curve RMSE differences
    (``quantity``: 'angle', 'angle_first_stride' or 'angle_shape'; curves without both are
    left out: a knee's first stride has no first-stride offset), their mean and the exact
    sign-flip test."""
    fs = [f for f in folds if f.protocol == protocol]
    nan = float("nan")
    d = np.array([getattr(f, quantity).get(method, nan) - getattr(f, quantity).get(baseline, nan)
                  for f in fs])
    d = d[np.isfinite(d)]
    d[np.abs(d) < PAIRED_TIE] = 0.0
    return Paired(protocol, quantity, baseline, int(d.size),
                  float(d.mean()) if d.size else float("nan"), int(np.count_nonzero(d < 0)),
                  sign_flip_p(d))


def user_timing_bar(folds: list[Fold], method: str = USER_TIMED) -> dict[str, float]:
    """Issue 24's bar for ``method`` on the gait-lab LOSO protocol (fixed before measuring):
    mean RMSE below the mean curve's, paired test p < ``PAIRED_ALPHA``, mean swing-peak timing
    error <= ``SWING_TIMING_BAR_MS``. 1.0 = met, 0.0 = not, per part."""
    sc = {s.method: s for s in method_scores(folds)}
    pr = paired_methods(folds, method, "mean curve")
    below = sc[method].rmse_mean_deg < sc["mean curve"].rmse_mean_deg
    sig = bool(np.isfinite(pr.p_value) and pr.p_value < PAIRED_ALPHA and pr.mean_difference < 0)
    timing = sc[method].swing_peak_ms <= SWING_TIMING_BAR_MS
    return {"rmse_below_mean_curve": float(below), "paired_p_below_alpha": float(sig),
            "swing_timing_within_bar": float(timing), "met": float(below and sig and timing),
            "p_value": pr.p_value}


def tg_results(data_dir: Path, shipped_path: Path | None = None) -> TGResults:
    """Every TG protocol on ``data_dir`` (see the module docstring)."""
    from kneectl.resources import default_table_path

    bovi = bovi_cycles(data_dir)
    choices: SpeedFits = []
    folds = _bovi_folds(bovi, choices)
    sz: list[TrainingCycle] = []
    if (data_dir / SCHWARTZ_FILE).exists():
        sz = schwartz_cycles(data_dir)
        folds += _cross_folds(bovi, sz, choices)
    wbds = load_wbds(data_dir)
    recipe_s = Recipe(speed_model(data_dir, "schwartz"), wbds.cadence_steps_per_min,
                      wbds.leg_length_m)
    recipe_b = Recipe(speed_model(data_dir, "bovi", wbds.leg_length_m),
                      wbds.cadence_steps_per_min, wbds.leg_length_m)
    pool = gait_lab_pool(data_dir)
    folds += _gaitlab_folds(pool, recipe_s)
    shipped = load_table(shipped_path or default_table_path())
    res = TGResults(folds, _unseen(data_dir, shipped),
                    _modelled_checks(data_dir, bovi, sz, recipe_s, recipe_b),
                    inverse_dynamics_check(data_dir), shipped.created_by,
                    standing_vs_late_stance(data_dir), speed_fits=choices,
                    table_choice=table_choice(pool, recipe_s, folds),
                    trajectory_trials=trajectory_trials(data_dir, shipped))
    summ = protocol_summary(folds)
    for key, per in summ.items():
        proto, q = key.split("|")
        tag = {BOVI_LOGO: "bovi", BOVI_STAIRS: "bovi_stairs", CROSS: "cross",
               GAITLAB: "gaitlab"}[proto]
        for m, (mean, worst) in per.items():
            mk = {"TG": "tg", "mean curve": "mean", "nearest curve": "nearest"}[m]
            res.summary[f"{tag}_{q}_{mk}_mean"] = mean
            res.summary[f"{tag}_{q}_{mk}_worst"] = worst
    for k, name in (("no_offset", "no"), ("standing", "standing"),
                    ("first_stride", "first_stride")):
        for m, mk in (("TG", "tg"), ("mean curve", "mean"), ("nearest curve", "nearest")):
            vals = [getattr(u, k)[m] for u in res.unseen if getattr(u, k) is not None]
            res.summary[f"unseen_{name}_{mk}_mean"], res.summary[f"unseen_{name}_{mk}_worst"] = (
                _stats(vals))
        res.summary[f"unseen_{name}_cycles"] = float(
            sum(1 for u in res.unseen if getattr(u, k) is not None))
    for m in MODELLED_METHODS:
        for q in ("angle", "moment"):
            mean, worst = _stats([getattr(c, q)[m] for c in res.modelled])
            res.summary[f"modelled_{q}_{m}_mean"] = mean
            res.summary[f"modelled_{q}_{m}_worst"] = worst
    res.summary["modelled_curves"] = float(len(res.modelled))
    if any(f.protocol == GAITLAB for f in folds):
        for method, tag in ((USER_TIMED, "user_timing"), (USER_FLOOR, "user_floor")):
            for k, v in user_timing_bar(folds, method).items():
                res.summary[f"gaitlab_{tag}_{k}"] = v
    return res


def inverse_dynamics_check(data_dir: Path) -> list[tuple[str, float, float, float]]:
    """kneectl's inverse dynamics (the model of :mod:`kneectl.plant.model` with the Table 1 body,
    ground reaction at the measured centre of pressure) against Plug-in-Gait's knee moment on
    the gait-pig cycles whose stance is on a force plate - the check behind using inverse
    dynamics as the BMClab reference moment.

    Returns (cycle, correlation, slope in kg, RMSE after the fit in N·m) per cycle: Plug-in-Gait
    reports N·m/kg and the file holds no body mass, so the slope of kneectl's N·m on it is the
    implied mass.
    """
    from kneectl.datasets.c3d import read_c3d_trial
    from kneectl.datasets.gait_input import load_c3d_cycle
    from kneectl.plant.model import AKPModel

    path = data_dir / C3D_FILE
    model = AKPModel()
    out = []
    for side in ("right", "left"):
        mo = load_c3d_cycle(path, side, h_s=0.005, lookahead_s=0.0)
        n = mo.n_cycle + 1
        u1, _ = model.inverse_dynamics(mo.phi_s, mo.phi_t, mo.dphi_s, mo.dphi_t, mo.ddphi_s,
                                       mo.ddphi_t, mo.inputs)
        tr = read_c3d_trial(path, side)
        if tr.knee_moment_nm_per_kg is None:
            raise InputError(f"{path}: no {side} knee moment in the file (the "
                             "inverse-dynamics check needs it)")
        pig = np.interp(mo.t[:n], tr.t, tr.knee_moment_nm_per_kg)
        ok = np.isfinite(pig)
        slope, icpt = np.polyfit(pig[ok], u1[:n][ok], 1)
        resid = u1[:n][ok] - (slope * pig[ok] + icpt)
        out.append((mo.source, float(np.corrcoef(pig[ok], u1[:n][ok])[0, 1]), float(slope),
                    float(np.sqrt(np.mean(resid**2)))))
    return out



__all__ = ["ANGLE_TARGET_DEG", "MOMENT_TARGET", "UNSEEN_ANGLE_TARGET_DEG", "USER_FLOOR",
           "USER_TIMED",
           "Fold", "MethodScore", "ModelledCheck", "Recipe", "TGResults", "TableChoice",
           "TrialKnee", "UnseenCycle",
           "inverse_dynamics_check", "method_scores", "paired_methods",
           "per_subject_differences", "predict_cycle", "protocol_summary", "recipe_table",
           "sign_flip_p", "stream_user_timed", "table_choice", "tg_results",
           "trajectory_trials",
           "user_timing_bar", "user_timing_config"]
