"""The closed loop on a recording: a run of the runtime on a device, judged.

The run itself - device, controller, loop, log, summary - is :mod:`kneectl.runtime` (composed
by :mod:`kneectl.runtime.compose`); this module reads its log back as arrays
(:class:`LoopResult`), adds the tracking and buckling figures to the summary, and runs the
walking leg over every gaitpdb recording for the validation report. ``kneectl run``'s files
(``summary.json``, ``loop.png``) are :mod:`kneectl.apps.run`'s.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from kneectl.devices.device import Command, Device, DeviceWrapper, SensorFrame
from kneectl.errors import InputError
from kneectl.evaluation.buckle import (
    BUCKLE_FLEXION_DEG,
    BUCKLE_LOAD_SHARE,
    HELD_FLEXED_LOAD_SHARE,
    HELD_FLEXED_S,
    true_runs,
)
from kneectl.evaluation.flexion_load import FlexionUnderLoad, flexion_under_load
from kneectl.evaluation.mujoco_outcomes import log_labeller, mujoco_outcomes, save_snapshots
from kneectl.recognition.config import PRMConfig, load_prm_config
from kneectl.regulation.pid import load_regulator_config
from kneectl.runtime.compose import (
    DEFAULT_MASS_KG,
    SAMPLE_MASS_KG,
    plan_mujoco_run,
    plan_run,
)
from kneectl.runtime.config import RuntimeConfig
from kneectl.runtime.faults import Injection
from kneectl.runtime.log import iter_log
from kneectl.runtime.loop import LoopStats
from kneectl.runtime.safety import FaultRecord
from kneectl.runtime.session import Monitor, run_session

if TYPE_CHECKING:
    from kneectl.devices.osl_mujoco import MuJoCoConfig

__all__ = ["DEFAULT_MASS_KG", "SAMPLE_MASS_KG", "ClosedLoopRecord", "LoopResult",
           "closed_loop_results", "closed_loop_results_own_mass", "gaitpdb_body_masses_kg",
           "PLOT_SAMPLES", "StreamedFigures", "result_from_log", "result_from_table",
           "run_closed_loop", "tracking_summary"]


# A swing of the world's foot, for the swing-flexion figures: its recorded force below the
# simulated leg's contact floor (20 N) for at least a quarter of a second
SWING_FORCE_N = 20.0
MIN_SWING_S = 0.25

@dataclass
class LoopResult:
    """A run as arrays, one element per pressure sample (the controller's frame: 100 Hz on
    gaitpdb), taken at the sample's last control period - the knee where that period left it
    (read at the next one), torque, set point, safe state; angles in deg. The log
    (``loop.parquet``) has every control period. Read back from a log
    (:func:`result_from_log`), the arrays of a run longer than :data:`PLOT_SAMPLES` samples
    hold every :attr:`every`-th one and the last (for the plots), and the summary's figures
    over every sample are in :attr:`figures` (:func:`tracking_summary` uses them; the
    methods below judge the arrays held)."""

    t: np.ndarray
    portion: np.ndarray
    desired_deg: np.ndarray
    knee_deg: np.ndarray
    torque_nm: np.ndarray
    safe_state: np.ndarray
    step_us: np.ndarray
    faults: list[FaultRecord] = field(default_factory=list)
    tg_deg: np.ndarray | None = None             # the TG's angle before the rate limit (deg)
    thigh_deg: np.ndarray | None = None          # thigh angle (deg, knee forward +)
    grf_vertical_n: np.ndarray | None = None     # vertical force on the foot (N)
    engaged: np.ndarray | None = None            # False until the TG drives the knee
    safe_mode: np.ndarray | None = None          # index into MODES per sample
    rate_hz: float = 100.0                       # samples per second
    stop_reason: str = "end_of_input"
    stop_detail: str = ""
    # every control period (the log's rows): the knee where the period left it (deg) and
    # the foot's vertical force (N), for the figures a pressure sample would under-report
    period_knee_deg: np.ndarray | None = None
    period_grf_n: np.ndarray | None = None
    period_t: np.ndarray | None = None
    # the same figure kept while the log was read (:func:`result_from_log`): (body weight N,
    # load share, the largest flexion in deg over every control period with that load)
    period_flexion_under_load: tuple[float, float, float] | None = None
    # the graded flexion under load over every control period, kept while the log was read:
    # (body weight N, :func:`~kneectl.evaluation.flexion_load.FlexionUnderLoad.finish`)
    period_flexion_graded: tuple[float, dict[str, Any]] | None = None
    # the arrays hold every ``every``-th pressure sample and the last one (a long run read
    # back by :func:`result_from_log`: at most PLOT_SAMPLES + 1 samples; 1: every sample)
    every: int = 1
    # the summary's figures over every sample, computed while the log was read
    # (:class:`StreamedFigures`; :func:`tracking_summary` uses them)
    figures: dict[str, Any] | None = None

    @property
    def controlled(self) -> np.ndarray:
        """Samples the TG drives (engaged, no fault)."""
        ok = ~self.safe_state
        return ok if self.engaged is None else ok & self.engaged

    def _rms(self, ref: np.ndarray | None, mask: np.ndarray | None = None) -> float:
        ok = self.controlled if mask is None else mask
        if ref is None or not ok.any():
            return float("nan")
        return float(np.sqrt(np.mean((self.knee_deg[ok] - ref[ok]) ** 2)))

    @property
    def rms_error_deg(self) -> float:
        """Knee against its set point (the rate-limited TG angle) while the TG drives it."""
        return self._rms(self.desired_deg)

    @property
    def rms_error_all_deg(self) -> float:
        """Knee against its set point over the whole run, safe state included."""
        return self._rms(self.desired_deg, np.ones(self.t.size, dtype=bool))

    @property
    def rms_error_vs_tg_deg(self) -> float:
        """Knee against the TG's angle before the rate limit, while the TG drives it."""
        return self._rms(self.tg_deg)

    @property
    def max_error_deg(self) -> float:
        ok = self.controlled
        if not ok.any():
            return float("nan")
        return float(np.max(np.abs(self.knee_deg[ok] - self.desired_deg[ok])))

    def max_flexion_under_load_deg(self, body_weight_n: float, share: float = 0.5,
                                   flexing_only: bool = False) -> float:
        """The largest knee flexion (deg) while the foot carries at least ``share`` of the
        body weight (NaN without a load or when never loaded), over every control period when
        the log's are known (a pressure sample's last period misses the peaks between two
        samples); with ``flexing_only`` only where the knee is flexing (a knee landing flexed
        and extending under the load is not giving way), per pressure sample."""
        if self.grf_vertical_n is None or self.t.size < 2:
            return float("nan")
        kept = self.period_flexion_under_load
        if not flexing_only and kept is not None and kept[:2] == (body_weight_n, share):
            return kept[2]
        if not flexing_only and self.period_knee_deg is not None \
                and self.period_grf_n is not None:
            m = np.nan_to_num(self.period_grf_n) >= share * body_weight_n
            return float(np.max(self.period_knee_deg[m])) if m.any() else float("nan")
        m = np.nan_to_num(self.grf_vertical_n) >= share * body_weight_n
        if flexing_only:
            m &= np.gradient(self.knee_deg) > 0
        return float(np.max(self.knee_deg[m])) if m.any() else float("nan")

    def flexion_under_load_graded(self, body_weight_n: float) -> dict[str, Any]:
        """The graded flexion under load (:mod:`kneectl.evaluation.flexion_load`) over every
        control period when the log's are known, else over the pressure samples held."""
        kept = self.period_flexion_graded
        if kept is not None and kept[0] == body_weight_n:
            return kept[1]
        if self.period_knee_deg is not None and self.period_grf_n is not None \
                and self.period_t is not None:
            return flexion_under_load(self.period_t, self.period_knee_deg, self.period_grf_n,
                                      body_weight_n)
        grf = self.grf_vertical_n if self.grf_vertical_n is not None else np.zeros(self.t.size)
        return flexion_under_load(self.t, self.knee_deg, grf, body_weight_n)

    def swing_peak_flexion_deg(self, max_force_n: float = SWING_FORCE_N,
                               min_swing_s: float = MIN_SWING_S) -> np.ndarray:
        """The largest knee flexion (deg) of each swing of the world's foot (its force below
        ``max_force_n`` for ``min_swing_s`` or longer): a controller that kept the knee
        straight would never buckle, and would trip its user - swing flexion must stay."""
        if self.grf_vertical_n is None or self.t.size == 0:
            return np.empty(0)
        starts, ends = true_runs(np.nan_to_num(self.grf_vertical_n) < max_force_n)
        n = min_swing_s * self.rate_hz
        return np.array([float(np.max(self.knee_deg[a:b]))
                         for a, b in zip(starts, ends, strict=True) if b - a >= n])

    def longest_flexed_under_load_s(self, body_weight_n: float, flexion_deg: float,
                                    share: float) -> float:
        """The longest stretch (s) with the knee at ``flexion_deg`` or more while the foot
        carries ``share`` of the body weight or more: a knee that landed flexed and is held
        there (the brake, the motor at its limit) under the body, flexing or not."""
        if self.grf_vertical_n is None or self.t.size == 0:
            return 0.0
        m = (np.nan_to_num(self.grf_vertical_n) >= share * body_weight_n) & (
            self.knee_deg >= flexion_deg)
        if not m.any():
            return 0.0
        starts, ends = true_runs(m)
        return float(np.max(ends - starts)) / self.rate_hz


_LOG_COLUMNS = ("t", "portion_code", "knee_desired_deg", "knee_deg", "torque_nm",
                "safe", "safe_mode", "compute_us", "tg_knee_angle_deg", "thigh_deg",
                "grf_vertical_n", "engaged", "knee_true_rad")
_SAMPLE_FIELDS = ("t", "portion", "desired_deg", "knee_deg", "torque_nm", "safe_state",
                  "step_us", "tg_deg", "thigh_deg", "grf_vertical_n", "engaged", "safe_mode")


def _sample_slots(t: np.ndarray, rate: float) -> np.ndarray:
    return np.floor(t * rate + 1e-9).astype(np.int64)


def _reduce(c: dict[str, np.ndarray], n: int, final: bool, rate: float
            ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The per-sample values of rows ``[0, n)`` of ``c`` (whole sample slots; row ``n``, the
    next slot's first, is there unless ``final``) and the knee of each of those control
    periods (deg): the simulation's, else the next period's reading."""
    seq = _sample_slots(c["t"][:n], rate)
    nxt = np.flatnonzero(np.diff(seq) != 0) + 1
    if n:
        first = np.insert(nxt, 0, 0)
        last = np.append(nxt - 1, n - 1)
        after = np.append(nxt, n - 1 if final else n)
    else:
        first = last = after = nxt
    # the work of one sample: the compute time of its periods summed
    step = np.add.reduceat(c["compute_us"][:n], first) if first.size else c["compute_us"][:0]
    # the knee where the sample's last period left it: a simulation's own (its sensors may be
    # faulty), else the reading at the next period
    true = np.degrees(c["knee_true_rad"][last])
    knee = np.where(np.isfinite(true), true, c["knee_deg"][after])
    sample = {"t": c["t"][first], "portion": c["portion_code"][last],
              "desired_deg": c["knee_desired_deg"][last], "knee_deg": knee,
              "torque_nm": c["torque_nm"][last], "safe_state": c["safe"][last],
              "step_us": step, "tg_deg": c["tg_knee_angle_deg"][last],
              "thigh_deg": c["thigh_deg"][last], "grf_vertical_n": c["grf_vertical_n"][last],
              "engaged": c["engaged"][last], "safe_mode": c["safe_mode"][last]}
    # the same per control period: the simulation's knee, else the next period's reading
    p_true = np.degrees(c["knee_true_rad"][:n])
    p_next = (np.append(c["knee_deg"][1:n], c["knee_deg"][n - 1:n]) if final
              else c["knee_deg"][1:n + 1])
    return sample, np.where(np.isfinite(p_true), p_true, p_next)


def _result(samples: dict[str, np.ndarray], faults: list[dict[str, Any]], rate: float,
            stop_reason: str, stop_detail: str) -> LoopResult:
    recs = [FaultRecord(f["t"], f["code"], f["detail"], f.get("channel", ""),
                        f.get("event", "start")) for f in faults]
    g = samples
    return LoopResult(g["t"], g["portion"], g["desired_deg"], g["knee_deg"], g["torque_nm"],
                      g["safe_state"], g["step_us"], recs, g["tg_deg"], g["thigh_deg"],
                      g["grf_vertical_n"], g["engaged"], g["safe_mode"], rate, stop_reason,
                      stop_detail)


def result_from_table(tab: Any, faults: list[dict[str, Any]], stop_reason: str = "",
                      stop_detail: str = "", pressure_rate_hz: float = 100.0) -> LoopResult:
    """:func:`result_from_log` of a log held whole (a pyarrow table, :func:`read_log`), with
    every control period's knee and force (``period_knee_deg``, ``period_grf_n``): the
    reference the streaming reader is checked against; memory grows with the run."""
    c = {n: tab.column(n).to_numpy() for n in _LOG_COLUMNS}
    rate = float(pressure_rate_hz)
    sample, p_knee = _reduce(c, c["t"].size, True, rate)
    res = _result(sample, faults, rate, stop_reason, stop_detail)
    res.period_knee_deg, res.period_grf_n = p_knee, c["grf_vertical_n"]
    res.period_t = c["t"]
    return res


PLOT_SAMPLES = 40000
"""Pressure samples a :class:`LoopResult` read back from a log holds at most (plus the last):
every sample up to 400 s at 100 Hz, then every 2nd, 4th, ... (:class:`~kneectl.runtime.log.Thinned`;
the plots draw at most about 40 000 points a line anyway)."""


def _pmax(a: float, b: float) -> float:
    """``max`` that keeps a NaN (as ``numpy.max`` over both would)."""
    return a if a != a else b if b != b else max(a, b)


def _chunk_max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else float("-inf")


class StreamedFigures:
    """The per-sample figures of :func:`tracking_summary`, computed from consecutive chunks of
    pressure samples in fixed memory: running sums (RMS), maxima (errors, torque, flexion
    under load), runs carried across chunks (swings, the knee held flexed under load), a
    one-sample lookahead for "flexing" (``numpy.gradient``'s central difference), and each
    sample's compute time (the only per-sample array kept, 8 bytes a sample: the exact p50
    and p99) and each swing's peak (8 bytes a swing: the median). The same figures as the
    whole-array methods of :class:`LoopResult` (``tests/test_log_memory.py``)."""

    def __init__(self, body_weight_n: float | None, rate_hz: float, torque_limit_nm: float
                 ) -> None:
        self.body_weight_n = body_weight_n
        self.rate_hz = rate_hz
        self.lim = torque_limit_nm
        self.n = 0
        self._sq = {"ctrl": 0.0, "tg": 0.0, "all": 0.0}
        self._n_ctrl = 0
        self._max_err = float("-inf")
        self._torque_peak = float("-inf")
        self._saturated = 0
        self._steps: list[np.ndarray] = []
        self._flexing = float("-inf")  # flexing under load (per sample)
        self._pend: tuple[float, float] | None = None  # the last sample (knee, force)
        self._before: float | None = None  # the knee of the sample before it
        self._held_run = 0
        self._held_longest = 0
        self._swing_len = 0
        self._swing_peak = float("-inf")
        self._swings: list[float] = []

    def add(self, s: dict[str, np.ndarray]) -> None:
        """The next samples (the per-sample fields of :class:`LoopResult`, in order)."""
        knee = s["knee_deg"]
        m = knee.size
        if not m:
            return
        self.n += m
        grf = np.nan_to_num(s["grf_vertical_n"])
        ctrl = ~s["safe_state"] & s["engaged"]
        err = knee[ctrl] - s["desired_deg"][ctrl]
        self._n_ctrl += int(ctrl.sum())
        self._sq["ctrl"] += float(np.sum(err ** 2))
        self._sq["tg"] += float(np.sum((knee[ctrl] - s["tg_deg"][ctrl]) ** 2))
        self._sq["all"] += float(np.sum((knee - s["desired_deg"]) ** 2))
        self._max_err = _pmax(self._max_err, _chunk_max(np.abs(err)))
        tq = np.abs(s["torque_nm"])
        self._torque_peak = _pmax(self._torque_peak, _chunk_max(tq))
        self._saturated += int(np.sum(tq >= self.lim * (1 - 1e-9)))
        self._steps.append(np.array(s["step_us"], dtype=float))
        if self.body_weight_n is not None:
            self._flexing_add(knee, grf)
            self._held_add((grf >= HELD_FLEXED_LOAD_SHARE * self.body_weight_n)
                           & (knee >= BUCKLE_FLEXION_DEG))
        self._swings_add(knee, grf < SWING_FORCE_N)

    def _flexing_add(self, knee: np.ndarray, grf: np.ndarray) -> None:
        assert self.body_weight_n is not None
        x = knee if self._pend is None else np.concatenate(([self._pend[0]], knee))
        g = grf if self._pend is None else np.concatenate(([self._pend[1]], grf))
        if x.size >= 2:
            # the samples but the last, whose next one is known: numpy.gradient's differences
            if self._before is None:
                grad = np.concatenate(([(x[1] - x[0]) / 1.0], (x[2:] - x[:-2]) / 2.0))
            else:
                xx = np.concatenate(([self._before], x))
                grad = (xx[2:] - xx[:-2]) / 2.0
            self._judge(x[:-1], g[:-1], grad)
            self._before = float(x[-2])
        self._pend = (float(x[-1]), float(g[-1]))

    def _judge(self, knee: np.ndarray, grf: np.ndarray, grad: np.ndarray) -> None:
        assert self.body_weight_n is not None
        m = (grf >= BUCKLE_LOAD_SHARE * self.body_weight_n) & (grad > 0)
        if m.any():
            self._flexing = _pmax(self._flexing, float(np.max(knee[m])))

    def _held_add(self, m: np.ndarray) -> None:
        starts, ends = true_runs(m)
        if not starts.size:
            self._held_run = 0
            return
        lens = ends - starts
        if starts[0] == 0:
            lens[0] += self._held_run
        self._held_longest = max(self._held_longest, int(np.max(lens)))
        self._held_run = int(lens[-1]) if ends[-1] == m.size else 0

    def _swings_add(self, knee: np.ndarray, swing: np.ndarray) -> None:
        n_min = MIN_SWING_S * self.rate_hz
        if self._swing_len and not swing[0]:  # the carried run ended with the last chunk
            if self._swing_len >= n_min:
                self._swings.append(self._swing_peak)
            self._swing_len, self._swing_peak = 0, float("-inf")
        starts, ends = true_runs(swing)
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
            length, peak = b - a, float(np.max(knee[a:b]))
            if a == 0:  # the run carried from the chunk before
                length += self._swing_len
                peak = _pmax(self._swing_peak, peak)
            if b == swing.size:  # open: carried into the next chunk
                self._swing_len, self._swing_peak = length, peak
                return
            if length >= n_min:
                self._swings.append(peak)
        self._swing_len, self._swing_peak = 0, float("-inf")

    def finish(self) -> dict[str, Any]:
        """The figures (:func:`tracking_summary`'s, unrounded)."""
        nan = float("nan")
        if self._swing_len and self._swing_len >= MIN_SWING_S * self.rate_hz:
            self._swings.append(self._swing_peak)
            self._swing_len = 0
        flexing = nan
        if self.body_weight_n is not None and self.n >= 2 and self._pend is not None:
            assert self._before is not None
            self._judge(np.array([self._pend[0]]), np.array([self._pend[1]]),
                        np.array([(self._pend[0] - self._before) / 1.0]))
            self._pend = None
            flexing = self._flexing if self._flexing > float("-inf") else nan
        steps = np.concatenate(self._steps) if self._steps else np.empty(0)

        def rms(sq: float, n: int) -> float:
            return float(np.sqrt(sq / n)) if n else nan

        return {
            "body_weight_n": self.body_weight_n, "n": self.n,
            "flexing_under_load_deg": flexing,
            "held_s": (float(self._held_longest) / self.rate_hz
                       if self.body_weight_n is not None and self.n else 0.0),
            "swing_peaks_deg": np.array(self._swings) if self.n else np.empty(0),
            "rms": rms(self._sq["ctrl"], self._n_ctrl),
            "rms_tg": rms(self._sq["tg"], self._n_ctrl),
            "rms_all": rms(self._sq["all"], self.n),
            "max_error": self._max_err if self._n_ctrl else nan,
            "torque_peak": self._torque_peak if self.n else None,
            "saturated": self._saturated,
            "step_p50": float(np.percentile(steps, 50)) if steps.size else None,
            "step_p99": float(np.percentile(steps, 99)) if steps.size else None,
        }


def result_from_log(out: Path, faults: list[dict[str, Any]], stop_reason: str = "",
                    stop_detail: str = "", pressure_rate_hz: float = 100.0,
                    body_weight_n: float | None = None) -> LoopResult:
    """The per-sample view of a run's log (see :class:`LoopResult`): the control periods
    grouped by the insoles' sample slots (``floor(t * rate)``; a sample that never arrived
    still has its slot).

    The log is read a row group at a time (:func:`~kneectl.runtime.log.iter_log`), a slot cut
    by a row group's end carried into the next, and nothing grows with the run's length but
    a few bytes per sample and per swing (:class:`StreamedFigures`): the summary's figures
    (``body_weight_n``: the body weight the flexion under load is judged against) are computed
    chunk by chunk (:attr:`LoopResult.figures`; the largest flexion under load over every
    control period as a running maximum, :attr:`LoopResult.period_flexion_under_load`), and
    the arrays kept for the plots are every sample up to :data:`PLOT_SAMPLES`, thinned beyond
    (:attr:`LoopResult.every`). The whole log read at once had peaked at 1.2 GB after a 20
    min run, the per-sample arrays of the whole run at 589 MB after an hour (issue 21)."""
    from kneectl.runtime.log import Thinned

    rate = float(pressure_rate_hz)
    thr = None if body_weight_n is None else BUCKLE_LOAD_SHARE * body_weight_n
    kept = Thinned(PLOT_SAMPLES)
    figs = StreamedFigures(body_weight_n, rate, load_regulator_config().output_limit_nm)
    peak = float("-inf")
    graded = None if body_weight_n is None else FlexionUnderLoad(body_weight_n)

    def take(c: dict[str, np.ndarray], n: int, final: bool) -> None:
        nonlocal peak
        sample, p_knee = _reduce(c, n, final, rate)
        kept.add(sample)
        figs.add(sample)
        if graded is not None:
            graded.add(c["t"][:n], p_knee, c["grf_vertical_n"][:n])
        if thr is not None:
            m = np.nan_to_num(c["grf_vertical_n"][:n]) >= thr
            if m.any():
                peak = _pmax(peak, float(np.max(p_knee[m])))

    carry: dict[str, np.ndarray] | None = None
    for chunk in iter_log(out, _LOG_COLUMNS):
        c = chunk if carry is None else {k: np.concatenate((carry[k], chunk[k]))
                                         for k in _LOG_COLUMNS}
        seq = _sample_slots(c["t"], rate)
        cut = np.flatnonzero(np.diff(seq) != 0)
        if cut.size:  # rows before the last slot's first are whole slots
            n = int(cut[-1]) + 1
            take(c, n, False)
            c = {k: v[n:] for k, v in c.items()}
        carry = c
    if carry is None:
        carry = {k: np.empty(0) for k in _LOG_COLUMNS}
    take(carry, carry["t"].size, True)
    res = _result(kept.arrays(_SAMPLE_FIELDS), faults, rate, stop_reason, stop_detail)
    res.every = kept.every
    res.figures = figs.finish()
    if body_weight_n is not None:
        res.period_flexion_under_load = (body_weight_n, BUCKLE_LOAD_SHARE,
                                         peak if peak > float("-inf") else float("nan"))
    if graded is not None and body_weight_n is not None:
        res.period_flexion_graded = (body_weight_n, graded.finish())
    return res


def run_closed_loop(path: Path | None, mass_kg: float | None, inject_nan_at_s: float | None,
                    fmt: str | None = None, layout: str | None = None,
                    table: Path | None = None, leg: str = "walking", regulator: str = "pid",
                    tg_mode: str = "time", injections: list[Injection] | None = None,
                    max_duration_s: float | None = None, *, out: Path | None = None,
                    device: str = "sim", calibration: Path | None = None,
                    rate_hz: float | None = None, duration_s: float | None = None,
                    realtime: bool = False,
                    status: Callable[[SensorFrame, Command, LoopStats], None] | None = None,
                    runtime: RuntimeConfig | None = None, stance_envelope: bool = True,
                    prm: PRMConfig | None = None, time_unit: str = "s",
                    nan_policy: Literal["error", "hold"] = "hold",
                    monitor: Monitor | None = None, terrain: str | None = None,
                    mujoco_config: MuJoCoConfig | None = None,
                    ) -> tuple[LoopResult, dict[str, Any]]:
    """Run the controller on a recording and judge it: the run composed by
    :func:`kneectl.runtime.compose.plan_run` (every argument but ``out``, ``realtime`` and
    ``status`` is its), run by :func:`kneectl.runtime.session.run_session`, its log read back
    per pressure sample (:class:`LoopResult`) and the tracking and buckling figures added to
    the summary. ``out``: where the run's outputs go (``None``: a temporary directory,
    removed); ``monitor``: watches it live (:class:`kneectl.runtime.session.Monitor`);
    ``terrain``: what the human walks on, and ``mujoco_config`` the simulation's
    configuration, ``--device mujoco`` only (:func:`kneectl.runtime.compose.plan_mujoco_run`)."""
    if terrain is not None and device != "mujoco":
        raise InputError(f"--terrain {terrain}: only with --device mujoco")
    if device == "mujoco":
        if path is not None or inject_nan_at_s is not None:
            raise InputError("--device mujoco: the simulator makes its own sensor frames "
                             "(no INPUT recording, no --inject-nan-at; --inject works)")
        for name, v in (("--mass", mass_kg), ("--format", fmt), ("--layout", layout)):
            if v is not None:
                raise InputError(f"{name}: not with --device mujoco (the model's body, "
                                 "73.7 kg, and its simulated insoles)")
        if leg != "walking":
            raise InputError(f"--leg {leg}: not with --device mujoco (the leg is the model's)")
        from kneectl.evaluation.mujoco_peer import PEER_OUTPUTS, check_mujoco_duration

        if duration_s is not None:
            check_mujoco_duration(duration_s)
        if out is not None:
            for name in PEER_OUTPUTS:  # a peer's run in the same folder: not this run's
                (out / name).unlink(missing_ok=True)
        plan = plan_mujoco_run(duration_s, table, regulator, tg_mode, injections,
                               calibration=calibration, rate_hz=rate_hz, runtime=runtime,
                               stance_envelope=stance_envelope, prm=prm, terrain=terrain,
                               mujoco_config=mujoco_config)
    else:
        plan = plan_run(path, mass_kg, inject_nan_at_s, fmt, layout, table, leg, regulator,
                        tg_mode, injections, max_duration_s, device=device,
                        calibration=calibration, rate_hz=rate_hz, duration_s=duration_s,
                        runtime=runtime, stance_envelope=stance_envelope, prm=prm,
                        time_unit=time_unit, nan_policy=nan_policy)
    tmp = None
    if out is None:
        tmp = out = Path(tempfile.mkdtemp(prefix="kneectl-run-"))
    try:
        summary = run_session(plan.controller, plan.device, out, plan.manifest, plan.n_periods,
                              realtime, plan.loop, status, extra=plan.extra, monitor=monitor)
        res = result_from_log(out, summary["faults"], summary["stop_reason"],
                              summary["stop_detail"], plan.device.pressure_rate_hz,
                              body_weight_n=plan.mass_kg * 9.81)
        if device == "mujoco":
            summary.update(_mujoco_summary(plan.device, out, prm))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    res.t = res.t + plan.t0_s
    summary.update(tracking_summary(res, plan.mass_kg))
    return res, summary


def _mujoco_summary(device: Device, out: Path, prm: PRMConfig | None) -> dict[str, Any]:
    """The body's outcomes and the strike scores of a MuJoCo run (truth.parquet written)."""
    from kneectl.devices.osl_mujoco import OSLMuJoCo

    inner = device.inner if isinstance(device, DeviceWrapper) else device
    assert isinstance(inner, OSLMuJoCo)
    cfg = inner.cfg
    g = cfg.gait
    save_snapshots(out / "snapshots.npz", inner, log_labeller(out))
    # the start from standing is not scored: the stand and the ramp to full speed
    return mujoco_outcomes(inner.truth(), out, inner.body_weight_n, cfg.outcome.fall_height_m,
                           cfg.outcome.contact_force_n, skip_s=g.stand_s + g.ramp_s,
                           pressure_rate_hz=device.pressure_rate_hz, config=prm)


def buckle_criterion() -> str:
    """What counts as a buckle, in words (the summary's and the reports')."""
    return (f"{BUCKLE_FLEXION_DEG:g} deg of flexion or more while flexing with "
            f"{BUCKLE_LOAD_SHARE:g} body weight or more on the foot, or held at "
            f"{BUCKLE_FLEXION_DEG:g} deg or more under {HELD_FLEXED_LOAD_SHARE:g} body weight "
            f"for {HELD_FLEXED_S:g} s or longer")


def _array_figures(res: LoopResult, bw: float, lim: float) -> dict[str, Any]:
    """:func:`tracking_summary`'s figures from the result's arrays (every sample held)."""
    return {
        "body_weight_n": bw, "n": int(res.t.size),
        "flexing_under_load_deg": res.max_flexion_under_load_deg(bw, BUCKLE_LOAD_SHARE,
                                                                 flexing_only=True),
        "held_s": res.longest_flexed_under_load_s(bw, BUCKLE_FLEXION_DEG,
                                                  HELD_FLEXED_LOAD_SHARE),
        "swing_peaks_deg": res.swing_peak_flexion_deg(),
        "rms": res.rms_error_deg, "rms_tg": res.rms_error_vs_tg_deg,
        "rms_all": res.rms_error_all_deg, "max_error": res.max_error_deg,
        "torque_peak": float(np.max(np.abs(res.torque_nm))) if res.torque_nm.size else None,
        "saturated": int(np.sum(np.abs(res.torque_nm) >= lim * (1 - 1e-9))),
        "step_p50": float(np.percentile(res.step_us, 50)) if res.step_us.size else None,
        "step_p99": float(np.percentile(res.step_us, 99)) if res.step_us.size else None,
    }


def tracking_summary(res: LoopResult, mass_kg: float) -> dict[str, Any]:
    """The tracking and buckling figures of a run (per pressure sample): those computed while
    its log was read (:attr:`LoopResult.figures`, for this body mass), else from the arrays."""
    lim = load_regulator_config().output_limit_nm
    bw = mass_kg * 9.81
    f = res.figures
    if f is None or f["body_weight_n"] != bw:
        if res.every != 1:
            raise ValueError(f"the result holds every {res.every}th sample only and its "
                             f"figures were computed for {f and f['body_weight_n']} N, not "
                             f"{bw} N: read the log with body_weight_n")
        f = _array_figures(res, bw, lim)
    under_load = res.max_flexion_under_load_deg(bw, BUCKLE_LOAD_SHARE)
    giving_way = f["flexing_under_load_deg"]
    held_s = f["held_s"]
    swing = f["swing_peaks_deg"]
    fs = res.rate_hz

    def r(v: float, nd: int = 3) -> float | None:
        return None if v != v else round(v, nd)

    def r2(v: float | None) -> float | None:
        return None if v is None else round(v, 2)

    return {
        "pressure_samples": int(f["n"]),
        "buckled": bool((giving_way == giving_way and giving_way > BUCKLE_FLEXION_DEG)
                        or held_s >= HELD_FLEXED_S),
        "knee_max_flexion_under_load_deg": r(under_load, 2),
        "knee_max_flexion_while_flexing_under_load_deg": r(giving_way, 2),
        "knee_held_flexed_under_load_s": round(held_s, 3),
        "flexion_under_load": res.flexion_under_load_graded(bw),
        "swings": int(swing.size),
        "knee_swing_peak_flexion_median_deg": (round(float(np.median(swing)), 2)
                                               if swing.size else None),
        "buckle_criterion": buckle_criterion(),
        "knee_rms_error_deg": r(f["rms"]),
        "knee_rms_error_whole_run_deg": r(f["rms_all"]),
        "knee_rms_error_vs_tg_deg": r(f["rms_tg"]),
        "knee_max_error_deg": r(f["max_error"]),
        "knee_torque_peak_nm": r2(f["torque_peak"]),
        "knee_torque_saturated_s": round(float(f["saturated"]) / fs, 3),
        "loop_step_us_p50": r2(f["step_p50"]),
        "loop_step_us_p99": r2(f["step_p99"]),
    }


@dataclass(frozen=True)
class ClosedLoopRecord:
    """One recording through the walking leg: tracking, hazards, safe state, load."""

    name: str
    duration_s: float
    rms_deg: float
    rms_vs_tg_deg: float
    rms_whole_run_deg: float
    saturated_s: float
    hazards: tuple[str, ...]
    safe_state_s: float
    max_flexion_under_load_deg: float
    max_flexion_flexing_under_load_deg: float
    buckled: bool
    baseline_max_flexion_flexing_under_load_deg: float
    baseline_buckled: bool
    mass_kg: float = DEFAULT_MASS_KG
    side: str = "right"
    swings: int = 0
    swing_peak_median_deg: float = float("nan")
    baseline_swing_peak_median_deg: float = float("nan")
    # the graded flexion under load (kneectl.evaluation.flexion_load): its two event counts
    # and the worst event's description ("" without one)
    loaded_swing_starts: int = 0
    flexed_landings: int = 0
    worst_flexion_event: str = ""


def gaitpdb_body_masses_kg(gaitpdb: Path) -> dict[str, float]:
    """Each subject's body mass (kg) from gaitpdb's ``demographics.txt`` (tab-separated, a
    header row with ``ID`` and ``Weight``); subjects without a finite weight are left out."""
    path = gaitpdb / "demographics.txt"
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror or e}") from None
    if not lines:
        raise InputError(f"{path}: empty")
    head = [h.strip() for h in lines[0].split("\t")]
    if "ID" not in head or "Weight" not in head:
        raise InputError(f"{path}: the header has no 'ID' or 'Weight' column")
    i, w = head.index("ID"), head.index("Weight")
    out: dict[str, float] = {}
    for ln in lines[1:]:
        c = ln.split("\t")
        if len(c) <= max(i, w):
            continue
        try:
            m = float(c[w])
        except ValueError:
            continue
        if np.isfinite(m) and m > 0:
            out[c[i].strip()] = m
    return out


def _record(f: Path, mass_kg: float, side: str, baseline: bool) -> ClosedLoopRecord:
    prm = load_prm_config().model_copy(update={"prosthetic_side": side})

    def run(**kw: Any) -> dict[str, Any]:
        s = run_closed_loop(f, mass_kg, None, prm=prm, **kw)[1]
        if s["stop_reason"] in ("SIGINT", "SIGTERM"):
            # the session stopped the run cleanly; a report must not take it for a whole one
            raise KeyboardInterrupt(f"{f.name}: stopped by {s['stop_reason']}")
        return s

    s = run()
    b = run(stance_envelope=False) if baseline else None
    fl = s["flexion_under_load"]
    w = fl["worst"][0] if fl["worst"] else None
    worst = ("" if w is None else f"{w['kind'].replace('_', ' ')} at {w['t_s']:.2f} s: "
             f"{w['knee_deg']:.1f} deg on {w['load_bw']:.2f} body weight")
    starts = [x for x in s["faults"] if x["event"] == "start"
              and x["code"] != "implausible_event"]
    nan = float("nan")
    return ClosedLoopRecord(
        f.name, s["duration_s"], float(s["knee_rms_error_deg"] or np.nan),
        float(s["knee_rms_error_vs_tg_deg"] or np.nan),
        float(s["knee_rms_error_whole_run_deg"] or np.nan), s["knee_torque_saturated_s"],
        tuple(f"{x['code']} at {x['t']:.2f} s" for x in starts), s["safe_state_s"],
        float(s["knee_max_flexion_under_load_deg"] or np.nan),
        float(s["knee_max_flexion_while_flexing_under_load_deg"] or np.nan), s["buckled"],
        nan if b is None else float(b["knee_max_flexion_while_flexing_under_load_deg"] or nan),
        False if b is None else b["buckled"], mass_kg, side, int(s["swings"]),
        float(s["knee_swing_peak_flexion_median_deg"] or nan),
        nan if b is None else float(b["knee_swing_peak_flexion_median_deg"] or nan),
        int(fl["loaded_swing_starts"]), int(fl["flexed_landings"]), worst)


def _record_args(a: tuple[Path, float, str, bool]) -> ClosedLoopRecord:
    return _record(*a)


def _map_records(jobs: list[tuple[Path, float, str, bool]]) -> list[ClosedLoopRecord]:
    """The runs on up to 2 processes (each run is deterministic and independent)."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    workers = min(2, os.cpu_count() or 1, len(jobs))
    if workers <= 1:
        return [_record_args(j) for j in jobs]
    ex = ProcessPoolExecutor(workers)
    try:
        futures = [ex.submit(_record_args, j) for j in jobs]
        out = [fu.result() for fu in futures]
    except BaseException:
        # Ctrl-C, SIGTERM (which the CLI turns into an exception in this process only), a
        # failed run: no run more. The pool has already handed a worker its next run (its
        # queue runs one ahead), and a run that gets no signal takes a minute, so the
        # workers are killed (their runs write only to temporary folders)
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.kill()
        raise
    ex.shutdown()
    return out


def closed_loop_results(gaitpdb: Path) -> list[ClosedLoopRecord]:
    """The walking leg (PID, time equations, 70 kg) on every gaitpdb recording, and the same
    with the stance envelope off (the baseline: what the envelope buys)."""
    return _map_records([(f, DEFAULT_MASS_KG, "right", True)
                         for f in sorted(gaitpdb.glob("Ga*_01.txt"))])


def closed_loop_results_own_mass(gaitpdb: Path) -> list[ClosedLoopRecord]:
    """The walking leg at each subject's own body mass (``demographics.txt``; 70 kg where it
    has none), with the prosthesis on the right and on the left: the new user's run of the
    issue that found the buckles (a heavier body loads the same knee more)."""
    masses = gaitpdb_body_masses_kg(gaitpdb)
    jobs = []
    for f in sorted(gaitpdb.glob("Ga*_01.txt")):
        m = masses.get(f.name.split("_")[0], DEFAULT_MASS_KG)
        jobs += [(f, m, "right", False), (f, m, "left", False)]
    return _map_records(jobs)
