"""The fault sweep: every injectable kind at evenly spaced points of the gait cycle.

One clean run of the bundled walk gives the prosthetic side's heel strikes (``loop.parquet``
``contact``, ``t``); each of ``strides`` strides after the TG engages is cut into ``points``
evenly spaced fractions, and every kind of :data:`~kneectl.runtime.faults.FAULT_KINDS` is
injected there (its default duration and channel, the start on a pressure frame), one closed
loop per injection (:func:`~kneectl.evaluation.closed_loop.run_closed_loop`, walking leg, PID,
the walk's own 83 kg). Per injection (:class:`SweepPoint`): whether the kind's hazard was
raised, its latency in control periods from the injection, the latency to the safe state (any
lock or torque-off hazard), a buckle, whether normal control came back after the fault ended
(a latched hazard: must not), and how often normal control resumed while the fault was still
there after it had been detected (must be 0). Per kind (:class:`KindSummary`): detected,
latency worst and median, buckles, recoveries, recoveries under the fault; and the kind's
stated bound (:func:`latency_bound_periods`).

``python -m kneectl.reports.safety --sweep`` (``make fault-sweep``) runs the whole sweep (every
kind x 10 points x 3 strides, minutes) into ``docs/fault_sweep.json``; docs/safety.md renders
its figures; ``tests/test_fault_sweep.py`` runs a small one (3 kinds x 10 points) and asserts
the bounds.
"""

from __future__ import annotations

import hashlib
import math
import statistics
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kneectl._config import package_data_path
from kneectl.evaluation.closed_loop import run_closed_loop
from kneectl.runtime.faults import FAULT_KINDS, Injection
from kneectl.runtime.safety import SafetyConfig, load_safety_config

POINTS = 10
"""Evenly spaced fractions of a stride (0, 0.1, ... 0.9)."""
STRIDES = 3
"""Strides of the bundled walk swept (from the first after the TG engages + 1 s)."""
TAIL_S = 2.5
"""Each run lasts until the fault's end + this (the recovery's healthy time and a resume)."""
PERIOD_S = 0.001
"""The control period of the bundled walk's run (1 kHz)."""
FRAME_S = 0.01
"""Its pressure frames' period (100 Hz): injections start on a frame."""


@dataclass(frozen=True)
class SweepPoint:
    """One injection of the sweep and what the supervisor made of it."""

    kind: str
    stride: int
    fraction: float
    t_s: float
    duration_s: float
    hazard: str
    detected: bool
    latency_periods: int | None  # injection -> the kind's hazard raised (control periods)
    safe_latency_periods: int | None  # injection -> the safe state (any lock / torque-off)
    first_hazard: str  # the first hazard raised at or after the injection ("" if none)
    buckled: bool
    latched: bool
    recovered: bool  # back in normal control after the fault ended (by the run's end)
    resumed_under_fault: int  # returns to normal control between detection and the fault's end
    other_hazards: tuple[str, ...]  # hazards other than the kind's raised after the injection
    bound_periods: int | None = None  # the kind's stated bound at this point (periods)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["other_hazards"] = list(self.other_hazards)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SweepPoint:
        return cls(**{**d, "other_hazards": tuple(d["other_hazards"])})


@dataclass(frozen=True)
class KindSummary:
    """A kind's figures over the sweep."""

    kind: str
    hazard: str
    n: int
    detected: int
    latency_worst: int | None
    latency_median: float | None
    safe_latency_worst: int | None
    bound_periods: int | None  # the fixed bound, or the worst of the per-point ones
    within_bound: int  # points whose latency is within their bound
    buckles: int
    latched: bool
    recoveries: int
    resumed_under_fault: int


def gait_points(points: int = POINTS, strides: int = STRIDES, *, skip_s: float = 1.0
                ) -> list[tuple[int, float, float]]:
    """``(stride, fraction, t_s)`` for ``points`` evenly spaced fractions of each of
    ``strides`` strides of the bundled walk, from the prosthetic side's heel strikes of a clean
    run (``loop.parquet`` ``contact``), the first stride starting ``skip_s`` after the TG
    engages; times on the pressure frames (0.01 s)."""
    from kneectl.runtime.log import read_log

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        res, _ = run_closed_loop(None, None, None, max_duration_s=20.0 + 1.3 * strides,
                                 out=out)
        tab = read_log(out)
        t = tab.column("t").to_numpy()
        contact = np.asarray(tab.column("contact").to_numpy(), dtype=int)
    assert res.engaged is not None
    on = float(res.t[np.flatnonzero(res.engaged)[0]])
    strikes = t[np.flatnonzero(np.diff(contact) == 1) + 1]
    strikes = strikes[strikes >= on + skip_s]
    if strikes.size < strides + 1:
        raise ValueError(f"the clean run has {strikes.size} strikes after {on + skip_s:.2f} s; "
                         f"{strides + 1} needed")
    out_pts = []
    for s in range(strides):
        c0, c1 = float(strikes[s]), float(strikes[s + 1])
        for i in range(points):
            f = i / points
            out_pts.append((s, f, round(round((c0 + (c1 - c0) * f) / FRAME_S) * FRAME_S, 6)))
    return out_pts


def _first_held(mask: np.ndarray, k0: int, n: int) -> int | None:
    """The first index ``k >= k0`` ending ``n`` consecutive True of ``mask`` from ``k0`` on."""
    run = 0
    for k in range(k0, mask.size):
        run = run + 1 if mask[k] else 0
        if run >= n:
            return k
    return None


def _periods(s: float) -> int:
    return int(math.ceil(s / PERIOD_S - 1e-9))


def point_bound_periods(kind: str, t_s: float, log: dict[str, np.ndarray], mass_kg: float,
                        cfg: SafetyConfig) -> int | None:
    """The kind's latency bound at this injection (control periods): the fixed one of
    :func:`latency_bound_periods`, or, for the kinds whose rule waits for the gait, the rule's
    own precondition found in the run's log (``t``, ``torque_nm`` - the command leaving the
    supervisor -, ``knee_velocity_rad_s``, ``grf_vertical_n`` - the load cell) plus the
    rule's time: ``None`` when the precondition never came."""
    fixed = latency_bound_periods(kind, cfg)
    if fixed is not None and kind != "stuck":
        return fixed
    th = cfg.thresholds
    t = log["t"]
    k0 = int(np.searchsorted(t, t_s - 1e-9))
    slack = 2
    frame = _periods(FRAME_S)
    bw = mass_kg * 9.81
    k: int | None
    if kind == "stuck":
        # contradicted by the load cell once the leg unloads (in the air: at once), the
        # witness's time and two frames (the cell is the previous frame's) after that
        k = _first_held(log["grf_vertical_n"] < th.stuck_cell_unloaded * bw, k0, 1)
        extra = _periods(th.stuck_confirm_s) + 2 * frame
    elif kind in ("motor_dead", "motor_weak", "motor_reversed"):
        g = {"motor_dead": 0.0, "motor_weak": 0.2, "motor_reversed": -1.0}[kind]
        c = np.abs(log["torque_nm"])
        lo = _first_held(c * (1 - g) > max(th.disagreement_low_nm / 1.0, 0.0), k0,
                         _periods(th.disagreement_low_s))
        hi = _first_held(c * (1 - g) > th.disagreement_nm, k0, _periods(th.disagreement_s))
        cands = [x for x in (lo, hi) if x is not None]
        k = min(cands) if cands else None
        extra = 0
    elif kind == "encoder_frozen":
        v = log["knee_velocity_rad_s"]
        fast = _first_held(np.abs(v) > th.encoder_frozen_velocity_rad_s, k0,
                           _periods(th.encoder_frozen_s))
        w = _periods(th.encoder_frozen_window_s)
        drift = np.abs(np.cumsum(v[k0:k0 + w]) * PERIOD_S)
        over = np.flatnonzero(drift > th.encoder_frozen_drift_rad)
        drifted = (max(k0 + int(over[0]), k0 + _periods(th.encoder_frozen_s)) if over.size
                   else None)  # (the drift rule too waits for encoder_frozen_s unchanged)
        cands = [x for x in (fast, drifted) if x is not None]
        k = min(cands) if cands else None
        extra = 0
    elif kind == "overload":
        k = _first_held(log["grf_vertical_n"] > th.overload_body_weights * bw, k0, 1)
        extra = frame
    else:
        return None
    return None if k is None else k - k0 + extra + slack


def run_point(kind: str, stride: int, fraction: float, t_s: float,
              cfg: SafetyConfig | None = None) -> SweepPoint:
    """One injection of ``kind`` at ``t_s`` on the bundled walk, judged."""
    from kneectl.runtime.log import read_log

    cfg = cfg or load_safety_config()
    fk = FAULT_KINDS[kind]
    inj = Injection(kind, t_s, fk.duration_s, fk.default_channel)
    with tempfile.TemporaryDirectory() as tmp:
        res, s = run_closed_loop(None, None, None, injections=[inj],
                                 max_duration_s=inj.end_s + TAIL_S, out=Path(tmp))
        tab = read_log(Path(tmp))
        log = {c: np.asarray(tab.column(c).to_numpy(), dtype=float)
               for c in ("t", "torque_nm", "knee_velocity_rad_s", "grf_vertical_n")}
    eps = 1e-9
    after = [f for f in res.faults if f.event == "start" and f.t >= t_s - eps]
    mine = [f for f in after if f.code == fk.hazard]
    locking = [f for f in after if cfg.hazards[f.code].action in ("lock", "torque_off")]
    lat = int(round((mine[0].t - t_s) / PERIOD_S)) if mine else None
    safe_lat = int(round((locking[0].t - t_s) / PERIOD_S)) if locking else None
    latched = cfg.hazards[fk.hazard].latched
    safe = np.asarray(res.safe_state, dtype=bool)
    tt = res.t
    # returns to normal control (safe -> not safe) after detection while the fault lasts
    resumed = 0
    if locking:
        k0 = int(np.searchsorted(tt, locking[0].t - eps))
        k1 = int(np.searchsorted(tt, inj.end_s - eps))
        seg = safe[k0:k1]
        resumed = int(np.count_nonzero(seg[:-1] & ~seg[1:])) if seg.size > 1 else 0
    recovered = bool(safe.size and not safe[-1])
    return SweepPoint(
        kind=kind, stride=stride, fraction=round(fraction, 6), t_s=t_s,
        duration_s=fk.duration_s, hazard=fk.hazard, detected=bool(mine),
        latency_periods=lat, safe_latency_periods=safe_lat,
        first_hazard=after[0].code if after else "", buckled=bool(s["buckled"]),
        latched=latched, recovered=recovered, resumed_under_fault=resumed,
        other_hazards=tuple(sorted({f.code for f in after} - {fk.hazard})),
        bound_periods=point_bound_periods(kind, t_s, log, float(s["body_mass_kg"]), cfg))


def run_sweep(kinds: Iterable[str] | None = None, points: int = POINTS,
              strides: int = STRIDES,
              progress: Callable[[str], None] | None = None) -> list[SweepPoint]:
    """Every kind (or those given) at every point of :func:`gait_points`."""
    cfg = load_safety_config()
    pts = gait_points(points, strides)
    out = []
    for kind in (list(kinds) if kinds is not None else list(FAULT_KINDS)):
        for stride, f, t in pts:
            p = run_point(kind, stride, f, t, cfg)
            out.append(p)
            if progress is not None:
                progress(f"{kind} stride {stride} {f:.1f} ({t:.2f} s): latency "
                         f"{p.latency_periods} periods, buckled {p.buckled}")
    return out


def latency_bound_periods(kind: str, cfg: SafetyConfig | None = None) -> int | None:
    """The stated worst-case latency of ``kind`` (control periods from an injection on a
    pressure frame to its hazard) on the bundled walk; ``None``: no bound independent of the
    gait (see :func:`bound_text`)."""
    cfg = cfg or load_safety_config()
    th = cfg.thresholds
    per = PERIOD_S

    def n(s: float) -> int:
        return int(math.ceil(s / per - 1e-9))

    frame = 2  # a frame's rules: at the frame (one period of slack each side)
    return {
        "nan": frame, "inf": frame, "out_of_range": frame, "spike": frame,
        "stuck": n(th.stuck_confirm_s) + 2 * n(FRAME_S) + frame,  # in the air
        "dropout": n(max(th.max_frame_age_s, 3 * FRAME_S)) + frame,
        "time_back": frame, "time_jump": frame,
        "overrun": th.overrun_budget + frame,
        "encoder_nan": frame, "encoder_jump": frame, "velocity_spike": frame,
        "command_nan": frame,
    }.get(kind)


def bound_text(kind: str, cfg: SafetyConfig | None = None) -> str:
    """The kind's bound in words (with its figure where it has one)."""
    cfg = cfg or load_safety_config()
    th = cfg.thresholds
    b = latency_bound_periods(kind, cfg)
    if kind == "stuck":
        return (f"{b} periods with the foot in the air (the redundant witnesses' "
                f"{th.stuck_confirm_s:g} s + a frame); frozen on a loaded foot, where the "
                "frozen value is a plausible reading, the first period the load cell reads "
                f"the leg below {th.stuck_cell_unloaded:g} body weights, + the witnesses' "
                "time and two frames: a function of the gait phase")
    if kind in ("motor_dead", "motor_reversed", "motor_weak"):
        return ("the first period the command reaches the disagreement's threshold (what the "
                "motor fails to deliver above the low tier's "
                f"{th.disagreement_low_nm:g} N·m) + {th.disagreement_low_s:g} s: a function "
                "of the gait phase")
    if kind == "encoder_frozen":
        return ("the first period the knee's rate reaches "
                f"{th.encoder_frozen_velocity_rad_s:g} rad/s, or its dead reckoning "
                f"{th.encoder_frozen_drift_rad:g} rad (after {th.encoder_frozen_s:g} s "
                "unchanged), "
                f"+ {th.encoder_frozen_s:g} s at the rate: a "
                "function of the gait phase")
    if kind == "overload":
        return ("the first frame a prosthetic pressure exceeds its range or the load cell "
                f"{th.overload_body_weights:g} body weights: a function of the gait phase")
    return f"{b} periods"


def summarize(points: list[SweepPoint], cfg: SafetyConfig | None = None) -> list[KindSummary]:
    """Per kind, in :data:`FAULT_KINDS`' order."""
    cfg = cfg or load_safety_config()
    by: dict[str, list[SweepPoint]] = {}
    for p in points:
        by.setdefault(p.kind, []).append(p)
    out = []
    for kind in FAULT_KINDS:
        ps = by.get(kind)
        if not ps:
            continue
        lats = [p.latency_periods for p in ps if p.latency_periods is not None]
        safe = [p.safe_latency_periods for p in ps if p.safe_latency_periods is not None]
        bounds = [p.bound_periods for p in ps if p.bound_periods is not None]
        out.append(KindSummary(
            kind=kind, hazard=ps[0].hazard, n=len(ps), detected=sum(p.detected for p in ps),
            latency_worst=max(lats) if lats else None,
            latency_median=float(statistics.median(lats)) if lats else None,
            safe_latency_worst=max(safe) if safe else None,
            bound_periods=max(bounds) if bounds else None,
            within_bound=sum(p.latency_periods is not None and p.bound_periods is not None
                             and p.latency_periods <= p.bound_periods for p in ps),
            buckles=sum(p.buckled for p in ps), latched=ps[0].latched,
            recoveries=sum(p.recovered for p in ps),
            resumed_under_fault=sum(p.resumed_under_fault for p in ps)))
    return out


def config_digest() -> str:
    """What a sweep's figures depend on beyond the code: ``data/safety.toml`` and the fault
    kinds (sha256, 16 hex digits); a sweep of another digest is stale."""
    h = hashlib.sha256(package_data_path("safety.toml").read_bytes())
    for k in FAULT_KINDS.values():
        h.update(repr((k.name, k.duration_s, k.hazard, k.default_channel)).encode())
    return h.hexdigest()[:16]


def clean_walks(gaitpdb: Path, records: Iterable[str] | None = None,
                mass_kg: float = 70.0) -> list[dict[str, Any]]:
    """False detections: every hazard the supervisor raises on clean gaitpdb walks (no
    injection; walking leg, PID, ``mass_kg``), per walk ``{"record", "hazards": {code:
    starts}}``; ``records``: stems (default every ``Ga*_01``)."""
    names = (list(records) if records is not None
             else sorted(f.stem for f in gaitpdb.glob("Ga*_01.txt")))
    out = []
    for name in names:
        res, _ = run_closed_loop(gaitpdb / f"{name}.txt", mass_kg, None)
        counts: dict[str, int] = {}
        for f in res.faults:
            if f.event == "start":
                counts[f.code] = counts.get(f.code, 0) + 1
        out.append({"record": name, "hazards": dict(sorted(counts.items()))})
    return out
