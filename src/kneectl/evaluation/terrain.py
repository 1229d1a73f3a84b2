"""How well the PRM tells what the user is doing on terrain: its portion family per frame
against the simulator's truth (``terrain_portion`` of a MuJoCo run, issue 20 item 3).

The PRM's portions (:class:`kneectl.recognition.portion.Portion`) fall into families
(:data:`PRM_FAMILY`): standing, level (linear and curve walking, beginning / cyclic /
ending), ramp up, ramp down, stairs up, stairs down, sit-stand. :func:`score_portions`
compares the two per frame, with the issue's three figures:

* **agreement**: the share of frames on which the families agree, outside ``grace_strides``
  (one stride) after each change of the truth (a recognizer needs a step to see a change);
* **transition delay** per change of the truth: strides (the human's gait cycles) from the
  change to the first frame where the PRM's family is the new one (``None``: not before the
  next change or the end);
* **false transitions**: changes of the PRM's family to one that is not the truth's there;
* the agreement per portion of the truth (``by_portion``).

:func:`segment_outcomes` splits a run into the truth's stretches (a course: level, ramp up,
level, stairs up, ...) and says per stretch whether the knee buckled or the body fell on it,
and whether the user completed it (its end reached with neither there or before, issue 20
item 5), with the PRM's agreement on it.

Pure numpy; no simulator needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kneectl.evaluation.buckle import true_runs

PRM_FAMILY: dict[str, str] = {
    "STA": "standing",
    **dict.fromkeys(("BTW", "CTW", "ETW", "ECW"), "level"),
    **dict.fromkeys(("BUW", "CUW", "EUW"), "ramp_up"),
    **dict.fromkeys(("BDW", "CDW", "EDW"), "ramp_down"),
    **dict.fromkeys(("BGU", "CGU", "EGU"), "stairs_up"),
    **dict.fromkeys(("BGD", "CGD", "EGD"), "stairs_down"),
    **dict.fromkeys(("SDW", "SIT", "SUP"), "sit_stand"),
}
"""The PRM's portion names (``portion`` of the run's log) -> family (the truth's names,
:data:`kneectl.plant.terrain.TERRAIN_PORTIONS`, and ``sit_stand``)."""


def portion_family(names: Any) -> np.ndarray:
    """The family of each PRM portion name (``unknown`` for a name not in
    :data:`PRM_FAMILY`)."""
    arr = np.asarray(names, dtype=object)
    return np.array([PRM_FAMILY.get(str(n), "unknown") for n in arr.tolist()], dtype=object)


@dataclass
class PortionScore:
    """:func:`score_portions`'s result (strides are the human's gait cycles)."""

    agreement: float
    frames_scored: int
    frames: int
    transitions: list[dict[str, Any]] = field(default_factory=list)
    false_transitions: int = 0
    by_portion: dict[str, float] = field(default_factory=dict)
    """The agreement on the scored frames of each of the truth's portions."""

    @property
    def max_delay_strides(self) -> float | None:
        """The longest delay over the truth's changes (None when one was never
        recognized, or there were none)."""
        d = [tr["delay_strides"] for tr in self.transitions]
        if not d or any(x is None for x in d):
            return None
        return float(max(d))

    def as_dict(self) -> dict[str, Any]:
        mx = self.max_delay_strides
        return {"agreement": round(self.agreement, 4) if self.agreement == self.agreement
                else None,
                "frames_scored": self.frames_scored, "frames": self.frames,
                "by_portion": {k: round(v, 4) for k, v in self.by_portion.items()},
                "transitions": self.transitions, "false_transitions": self.false_transitions,
                "max_delay_strides": None if mx is None else round(mx, 3)}


def score_portions(truth: Any, predicted: Any, cycles: Any,
                   grace_strides: float = 1.0) -> PortionScore:
    """Score the PRM's portion family per frame against the truth's.

    Parameters
    ----------
    truth, predicted : array-like of str
        Per frame: what the user is doing (the truth's family) and the PRM's family
        (:func:`portion_family` of its portion names); same length.
    cycles : array-like of float
        The human's gait cycles so far per frame (non-decreasing; strides).
    grace_strides : float
        Frames within this many strides after each change of the truth are not scored for
        agreement.
    """
    tr = np.asarray(truth, dtype=object)
    pr = np.asarray(predicted, dtype=object)
    cy = np.asarray(cycles, dtype=float)
    if not (tr.shape == pr.shape == cy.shape) or tr.ndim != 1:
        raise ValueError(f"truth, predicted and cycles need one value per frame each "
                         f"(got {tr.shape}, {pr.shape}, {cy.shape})")
    n = tr.size
    if n == 0:
        return PortionScore(float("nan"), 0, 0)
    same = tr == pr
    changes = np.flatnonzero(tr[1:] != tr[:-1]) + 1
    scored = np.ones(n, dtype=bool)
    transitions = []
    bounds = [*changes.tolist(), n]
    for c, nxt in zip(changes.tolist(), bounds[1:], strict=True):
        scored &= ~((cy >= cy[c]) & (cy < cy[c] + grace_strides) & (np.arange(n) >= c))
        hit = np.flatnonzero(same[c:nxt])
        delay = None if hit.size == 0 else float(cy[c + int(hit[0])] - cy[c])
        transitions.append({"frame": int(c), "from": str(tr[c - 1]), "to": str(tr[c]),
                            "at_cycles": round(float(cy[c]), 3),
                            "delay_strides": None if delay is None else round(delay, 3)})
    k = int(scored.sum())
    agreement = float(same[scored].mean()) if k else float("nan")
    pchg = np.flatnonzero(pr[1:] != pr[:-1]) + 1
    false = int(np.sum(pr[pchg] != tr[pchg]))
    by = {str(p): float(same[scored & (tr == p)].mean())
          for p in dict.fromkeys(tr.tolist()) if np.any(scored & (tr == p))}
    return PortionScore(agreement, k, n, transitions, false, by)


def score_run(truth: dict[str, np.ndarray], prm_portions: Any,
              grace_strides: float = 1.0) -> dict[str, Any]:
    """:func:`score_portions` of a MuJoCo run: the simulator's truth
    (:meth:`kneectl.devices.osl_mujoco.OSLMuJoCo.truth`, one row per control period) against
    the PRM's portion per control period (the log's ``portion``), with the truth's time per
    portion (s)."""
    from kneectl.plant.terrain import TERRAIN_PORTIONS

    names = np.asarray(prm_portions, dtype=object)
    n = min(names.size, truth["t"].size)
    codes = truth["terrain_portion_code"][:n].astype(np.int64)
    fam = np.array(TERRAIN_PORTIONS, dtype=object)[codes]
    res = score_portions(fam, portion_family(names[:n]), truth["gait_cycles"][:n],
                         grace_strides).as_dict()
    dt = float(np.median(np.diff(truth["t"][:n]))) if n > 1 else 0.0
    res["truth_s"] = {p: round(float(np.sum(fam == p)) * dt, 3) for p in TERRAIN_PORTIONS
                      if np.any(fam == p)}
    res["grace_strides"] = grace_strides
    return res


def segment_outcomes(truth: Any, t_s: Any, cycles: Any, buckled: Any, fallen: Any,
                     predicted: Any = None, grace_strides: float = 1.0,
                     merge_s: float = 0.2) -> list[dict[str, Any]]:
    """Per stretch of constant truth (what the user is doing), in order: ``portion``,
    ``t_start_s`` / ``t_end_s``, ``buckles`` (runs of ``buckled`` frames, those less than
    ``merge_s`` apart counted as one),
    ``fell`` (a ``fallen`` frame on it), ``ended`` (the stretch ended before the run did),
    ``completed`` (ended with no buckle or fall on it and no fall before it; None: the run
    ended on it before either) and, with
    ``predicted`` (the PRM's family per frame), ``agreement`` on its frames from
    ``grace_strides`` after its start (None when none are left).

    Parameters
    ----------
    truth, predicted : array-like of str
        Per frame: the truth's family and the PRM's.
    t_s, cycles : array-like of float
        Per frame: time (s) and the human's gait cycles so far.
    buckled, fallen : array-like of bool
        Per frame: the knee buckles there; the body is below the fall height.
    """
    tr = np.asarray(truth, dtype=object)
    t = np.asarray(t_s, dtype=float)
    cy = np.asarray(cycles, dtype=float)
    bk = np.asarray(buckled, dtype=bool)
    fl = np.asarray(fallen, dtype=bool)
    n = tr.size
    if not (t.shape == cy.shape == bk.shape == fl.shape == tr.shape) or tr.ndim != 1:
        raise ValueError("truth, t_s, cycles, buckled and fallen need one value per frame each")
    if n == 0:
        return []
    pr = None if predicted is None else np.asarray(predicted, dtype=object)
    starts = [0, *(np.flatnonzero(tr[1:] != tr[:-1]) + 1).tolist()]
    ends = [*starts[1:], n]
    out: list[dict[str, Any]] = []
    fell_before = False
    for a, b in zip(starts, ends, strict=True):
        first, after = true_runs(bk[a:b])
        onsets, offsets = t[a:b][first], t[a:b][after - 1]
        # a buckle ends when the knee has held for merge_s (its frames flicker)
        buckles = int(onsets.size - np.sum(onsets[1:] - offsets[:-1] < merge_s))
        fell = bool(fl[a:b].any())
        ended = b < n
        ok = not fell and not fell_before and not buckles
        row: dict[str, Any] = {
            "portion": str(tr[a]), "t_start_s": round(float(t[a]), 3),
            "t_end_s": round(float(t[b - 1]), 3), "buckles": buckles, "fell": fell,
            "ended": ended, "completed": ok if ended or not ok else None}
        if pr is not None:
            keep = cy[a:b] >= cy[a] + grace_strides
            row["agreement"] = (round(float(np.mean(pr[a:b][keep] == tr[a:b][keep])), 4)
                                if keep.any() else None)
        out.append(row)
        fell_before = fell_before or fell
    return out
