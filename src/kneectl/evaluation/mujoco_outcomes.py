"""What a run on the MuJoCo Open-Source Leg did to the simulated body, and how well the PRM saw
its steps: the outcomes of ``kneectl run --device mujoco`` (``summary.json``, ``truth.parquet``).

The simulator's truth (:meth:`kneectl.devices.osl_mujoco.OSLMuJoCo.truth`) gives each foot's total
ground force per control period. A foot's **contact onset** (the reference heel strike) is where
its force rises above ``[outcome] contact_force_n`` after at least ``min_gap_s`` without
contact: a contact that breaks for less than that (a heel bouncing, a toe scuffing) is the same
contact. The PRM's heel strikes are its batch face's (:func:`kneectl.recognition.prm.
recognize_batch`, the kernel the controller ran frame by frame) over the insole samples the
run logged (one per ``pressure_seq``), calibrated as the run was (zero 0 N, the model's
weight). The trivial method beside it is a plain threshold on the raw insole sum (heel + MP of
the foot above the same force, same gap rule). Matching: one-to-one within ``tolerance_s``
(:func:`kneectl.evaluation.events.match_events`), recall and precision both.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.evaluation.buckle import (
    BUCKLE_FLEXION_DEG,
    BUCKLE_LOAD_SHARE,
    HELD_FLEXED_LOAD_SHARE,
    HELD_FLEXED_S,
    true_runs,
)
from kneectl.evaluation.events import EventMatch, match_events
from kneectl.recognition.config import PRMConfig
from kneectl.runtime.log import read_log

STRIKE_TOLERANCE_S = 0.030   # issue 19: within 30 ms of the simulator's contacts
MIN_GAP_S = 0.2              # a contact broken for less than this is the same contact


def onsets(t: np.ndarray, on: np.ndarray, min_gap_s: float = MIN_GAP_S) -> np.ndarray:
    """Times (s) where ``on`` becomes true after at least ``min_gap_s`` of being false (the
    first sample counts as an onset only after such a gap, i.e. never)."""
    on = np.asarray(on, dtype=bool)
    t = np.asarray(t, dtype=float)
    if on.size == 0:
        return np.zeros(0)
    rise = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    fall = np.flatnonzero(~on[1:] & on[:-1]) + 1   # first sample off
    out = []
    for r in rise.tolist():
        # the last time the signal went off before this rise
        k = np.searchsorted(fall, r, side="right") - 1
        if k < 0:
            continue  # on since the start: its onset was not seen
        if t[r] - t[fall[k]] >= min_gap_s:
            out.append(t[r])
    return np.asarray(out, dtype=float)


def score(m: EventMatch) -> dict[str, Any]:
    def r(v: float, nd: int = 4) -> float | None:
        return None if v != v else round(float(v), nd)
    return {"reference": m.n_reference, "detected": m.n_detected, "matched": m.tp,
            "recall": r(m.recall), "precision": r(m.precision),
            "median_abs_dt_s": r(m.median_abs_dt_s), "p95_abs_dt_s": r(
                m.abs_dt_percentile_s(95.0))}


def prm_heel_strikes(tab: Any, body_weight_n: float, rate_hz: float,
                     config: PRMConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The PRM's heel strike times (s; left, right) over the insole samples of a run's log
    (``tab``: the log's table, :func:`kneectl.runtime.log.read_log`)."""
    from kneectl.recognition.config import load_prm_config
    from kneectl.recognition.prm import recognize_batch
    from kneectl.sensing.calibration import Calibration

    seq = tab.column("pressure_seq").to_numpy()
    first = np.flatnonzero(np.r_[True, seq[1:] != seq[:-1]] & (seq >= 0))
    if first.size < 3:
        return np.zeros(0), np.zeros(0)
    raw = np.stack([tab.column(f"pressure_{k}").to_numpy()[first] for k in (1, 2, 3, 4)],
                   axis=1)
    t = tab.column("pressure_t").to_numpy()[first]
    cal = Calibration((0.0, 0.0, 0.0, 0.0), body_weight_n, "given",
                      (float(t[0]), float(t[-1])))
    res, _ = recognize_batch(config or load_prm_config(), cal, rate_hz,
                             np.nan_to_num(raw, nan=0.0))
    hs = res.heel_strike
    return t[hs[:, 0]], t[hs[:, 1]]


def mujoco_outcomes(truth: dict[str, np.ndarray], out: Path, body_weight_n: float,
                    fall_height_m: float, contact_force_n: float,
                    skip_s: float = 0.0, pressure_rate_hz: float = 100.0,
                    config: PRMConfig | None = None) -> dict[str, Any]:
    """The body's outcomes and the strike scores of a MuJoCo run whose log is in ``out``;
    writes ``out/truth.parquet`` (the truth table, one row per control period).

    ``skip_s``: events before this time are not scored (the start from standing)."""
    res = body_outcomes(truth, out, body_weight_n, fall_height_m, contact_force_n, skip_s)
    tab = read_log(out)
    t_log = tab.column("t").to_numpy()
    tt = truth["t"]
    strikes: dict[str, Any] = {"tolerance_s": STRIKE_TOLERANCE_S, "min_gap_s": MIN_GAP_S,
                               "contact_force_n": contact_force_n, "scored_from_s": skip_s}
    hs_left, hs_right = prm_heel_strikes(tab, body_weight_n, pressure_rate_hz, config)
    for foot, grf, det, chans in (("prosthetic", "grf_right_n", hs_right, (3, 4)),
                                  ("sound", "grf_left_n", hs_left, (1, 2))):
        ref = onsets(tt, truth[grf] > contact_force_n)
        ref = ref[ref >= skip_s]
        det = det[det >= skip_s - STRIKE_TOLERANCE_S]
        raw = (tab.column(f"pressure_{chans[0]}").to_numpy()
               + tab.column(f"pressure_{chans[1]}").to_numpy())
        base = onsets(t_log, raw > contact_force_n)
        base = base[base >= skip_s - STRIKE_TOLERANCE_S]
        strikes[foot] = {
            "prm": score(match_events(det, ref, STRIKE_TOLERANCE_S, "mujoco", foot)),
            "raw_threshold": score(match_events(base, ref, STRIKE_TOLERANCE_S, "mujoco",
                                                 foot))}
    res["strikes"] = strikes
    if "terrain_portion_code" in truth:
        from kneectl.evaluation.terrain import score_run

        # what the PRM said the user was doing, per control period, against the truth's
        portions = tab.column("portion").to_pylist()
        res["terrain_portions"] = score_run(truth, portions)
        res["segments"] = truth_segments(truth, body_weight_n, fall_height_m, skip_s, portions)
    return res


def body_outcomes(truth: dict[str, np.ndarray], out: Path, body_weight_n: float,
                  fall_height_m: float, contact_force_n: float,
                  skip_s: float = 0.0) -> dict[str, Any]:
    """What a MuJoCo run did to the simulated body, whichever controller ran it; writes
    ``out/truth.parquet`` (the truth table, one row per control period)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({k: np.asarray(v) for k, v in truth.items()}),
                   out / "truth.parquet")
    pelvis = truth["pelvis_height_m"]
    ref = onsets(truth["t"], truth["grf_right_n"] > contact_force_n)
    return {
        "fell": bool(pelvis.size and float(pelvis.min()) < fall_height_m),
        "fall_height_m": fall_height_m,
        "pelvis_min_height_m": round(float(pelvis.min()), 4) if pelvis.size else None,
        "gait_cycles_walked": (round(float(truth["gait_cycles"][-1]), 3)
                               if pelvis.size else 0.0),
        # completed strides: from one prosthetic contact onset to the next
        "strides": max(0, int(ref.size) - 1),
        "body_weight_n": round(body_weight_n, 2),
        "body": body_metrics(truth, body_weight_n, contact_force_n, skip_s),
        **({"segments": truth_segments(truth, body_weight_n, fall_height_m, skip_s)}
           if "terrain_portion_code" in truth else {}),
    }


def truth_segments(truth: dict[str, np.ndarray], body_weight_n: float, fall_height_m: float,
                   skip_s: float = 0.0, predicted: Any = None) -> list[dict[str, Any]]:
    """The run's stretches of what the user was doing (the truth's ``terrain_portion``) and
    what the knee did on each, whichever controller ran it
    (:func:`kneectl.evaluation.terrain.segment_outcomes`; buckles as :func:`buckle_frames`
    after ``skip_s``); ``predicted``: the PRM's portion names per control period."""
    from kneectl.evaluation.terrain import portion_family, segment_outcomes
    from kneectl.plant.terrain import TERRAIN_PORTIONS

    t = truth["t"]
    keep = t >= skip_s  # as body_metrics: the criterion on the scored frames alone
    buckle = np.zeros(t.size, dtype=bool)
    buckle[keep] = buckle_frames(np.degrees(truth["knee_true_rad"][keep]),
                                 truth["grf_right_n"][keep], t[keep], body_weight_n)
    fam = np.array(TERRAIN_PORTIONS, dtype=object)[truth["terrain_portion_code"].astype(
        np.int64)]
    pred = None
    if predicted is not None:
        names = np.asarray(predicted, dtype=object)[: t.size]
        pred = np.full(t.size, "unknown", dtype=object)
        pred[: names.size] = portion_family(names)
    return segment_outcomes(fam, t, truth["gait_cycles"], buckle,
                            truth["pelvis_height_m"] < fall_height_m, pred)


def buckle_frames(knee_deg: np.ndarray, grf_n: np.ndarray, t_s: np.ndarray,
                  body_weight_n: float) -> np.ndarray:
    """Per frame, whether the knee buckles there (:func:`body_metrics`'s criterion): the true
    knee (deg) at 40 deg or more while flexing with a quarter of the body weight or more on
    the prosthetic foot (``grf_n``), or a frame of a stretch held there under half of it for
    0.05 s or longer."""
    n = knee_deg.size
    if n < 3:
        return np.zeros(n, dtype=bool)
    dt = float(np.median(np.diff(t_s)))
    flexing = np.r_[False, np.diff(knee_deg) > 0]
    out = ((knee_deg >= BUCKLE_FLEXION_DEG) & flexing
           & (grf_n >= BUCKLE_LOAD_SHARE * body_weight_n))
    held = (knee_deg >= BUCKLE_FLEXION_DEG) & (grf_n >= HELD_FLEXED_LOAD_SHARE * body_weight_n)
    for a, b in zip(*(r.tolist() for r in true_runs(held)), strict=True):
        if (b - a) * dt >= HELD_FLEXED_S:
            out[a:b] = True
    return out


def body_metrics(truth: dict[str, np.ndarray], body_weight_n: float, contact_force_n: float,
                 skip_s: float = 0.0) -> dict[str, Any]:
    """What any controller did to the simulated knee, from the simulator's truth alone (so
    kneectl and a peer controller are judged by the same code), after ``skip_s``:

    * ``buckled``: the true knee at 40 deg or more while flexing with a quarter of the body
      weight or more on the prosthetic foot, or held there under half of it for 0.05 s or
      longer (the closed loop's criterion, :func:`kneectl.evaluation.closed_loop.
      buckle_criterion`, on the true knee and the true ground force);
    * per stride (prosthetic contact onset to the next), medians of the largest flexion
      under a quarter body weight (``stance_flexion_deg``) and of the largest flexion with
      the foot off the ground (``swing_peak_deg``);
    * ``knee_torque_peak_nm`` (largest |torque| applied) and ``knee_energy_per_stride_j``
      (Popović Eq. 17, ``sum |M| |dtheta|`` on the control periods, over the scored strides).
    """
    t = truth["t"]
    keep = t >= skip_s
    knee = np.degrees(truth["knee_true_rad"][keep])
    grf = truth["grf_right_n"][keep]
    tau = truth["knee_torque_applied_nm"][keep]
    tt = t[keep]
    res: dict[str, Any] = {"buckled": False, "stance_flexion_deg": None, "swing_peak_deg": None,
                           "knee_torque_peak_nm": None, "knee_energy_per_stride_j": None}
    if tt.size < 3:
        return res
    res["buckled"] = bool(buckle_frames(knee, grf, tt, body_weight_n).any())
    on = onsets(tt, grf > contact_force_n)
    idx = np.searchsorted(tt, on)
    stance, swing, energy = [], [], []
    for a, b in itertools.pairwise(idx.tolist()):
        k, g, q = knee[a:b], grf[a:b], tau[a:b]
        loaded = g >= BUCKLE_LOAD_SHARE * body_weight_n
        off = g <= contact_force_n
        if loaded.any():
            stance.append(float(k[loaded].max()))
        if off.any():
            swing.append(float(k[off].max()))
        energy.append(float(np.sum(np.abs(q[:-1]) * np.abs(np.diff(np.radians(k))))))
    res["stance_flexion_deg"] = round(float(np.median(stance)), 2) if stance else None
    res["swing_peak_deg"] = round(float(np.median(swing)), 2) if swing else None
    res["knee_torque_peak_nm"] = round(float(np.max(np.abs(tau))), 2)
    res["knee_energy_per_stride_j"] = round(float(np.median(energy)), 2) if energy else None
    return res


FRAMES = 8  # pictures of a run's end: frames over its last gait cycle


def save_snapshots(path: Path, dev: Any, label_at: Any, frames: int = FRAMES) -> bool:
    """Keep ``frames`` of the device's last states, evenly over its last gait cycle, with a
    label and a colour each (``label_at(t) -> (label, colour)``), for
    :mod:`kneectl.apps.mujoco_frames` to render; False when the run kept none."""
    t, q = dev.snapshots()
    if t.size == 0:
        return False
    span = float(dev.cfg.gait.cycle_s)
    want = np.linspace(float(t[-1]) - span, float(t[-1]), frames)
    idx = np.unique(np.clip(np.searchsorted(t, want), 0, t.size - 1))
    labels, colours = zip(*(label_at(float(t[i])) for i in idx), strict=True)
    np.savez(path, t=t[idx], qpos=q[idx], labels=np.array(labels), colours=np.array(colours),
             model_path=np.array(str(dev.model_path or "")))
    return True


def log_labeller(out: Path) -> Any:
    """The knee's state at a time, from a kneectl run's log: the safe state (red), or the
    prosthetic foot's stance (blue) or swing (green) with the TG's cycle fraction."""
    tab = read_log(out)
    t = tab.column("t").to_numpy()
    safe = tab.column("safe").to_numpy()
    contact = tab.column("contact").to_numpy()
    frac = tab.column("cycle_fraction").to_numpy()

    def at(x: float) -> tuple[str, str]:
        i = int(np.clip(np.searchsorted(t, x) - 1, 0, t.size - 1))
        if safe[i]:
            return "safe state", "tab:red"
        what = "stance" if contact[i] else "swing"
        return f"{what}, TG {frac[i]:.2f}", "tab:blue" if contact[i] else "tab:green"

    return at
