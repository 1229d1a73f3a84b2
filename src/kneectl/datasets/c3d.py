"""C3D gait trials for the Trajectory Generator: Plug-in-Gait knee outputs and foot strikes
(EVENT group or force plates), on top of :mod:`kneectl.sensing.c3d` (any vendor's naming,
``first_frame`` and analog/point rate ratio honoured, body mass from the file)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kneectl.errors import InputError
from kneectl.sensing.c3d import C3DData, plate_contacts, read_c3d


@dataclass(frozen=True)
class C3DTrial:
    path: Path
    side: str
    t: np.ndarray                  # s, (first_frame + i) / point rate: the EVENT times' clock
    rate_hz: float
    knee_angle_deg: np.ndarray | None
    knee_moment_nm_per_kg: np.ndarray | None
    strikes: dict[str, np.ndarray]  # "left"/"right" -> strike times (s)
    strike_source: str = "EVENT group"
    # "left"/"right" -> (k, 2) force-plate contacts (onset, end) in s; empty without plates
    plate_contacts: dict[str, np.ndarray] = field(default_factory=dict)
    body_mass_kg: float | None = None
    body_mass_source: str | None = None  # e.g. "PROCESSING:Bodymass"
    data: C3DData | None = field(default=None, repr=False, compare=False)

    def moment_reference_valid(self, tolerance_s: float = 0.05) -> np.ndarray:
        """Frames (bool) where the file's knee moment is a valid reference for ``side``.

        Plug-in-Gait computes joint moments in every frame, but without the ground reaction
        where the foot is not on a force plate, so a stance off the plates has a near-zero,
        wrong moment. Valid: the frames of the cycles ``[strike_k, strike_k+1)`` whose strike
        starts a plate contact of that foot (within ``tolerance_s``).
        """
        ok = np.zeros(self.t.size, dtype=bool)
        st = self.strikes.get(self.side, np.empty(0))
        on = self.plate_contacts.get(self.side, np.empty((0, 2)))
        for t0, t1 in zip(st[:-1], st[1:], strict=True):
            if on.size and np.min(np.abs(on[:, 0] - t0)) <= tolerance_s:
                ok |= (self.t >= t0) & (self.t < t1)
        return ok


_MOMENT_TO_NM = {"nmm": 1e-3, "n.mm": 1e-3, "nm": 1.0, "n.m": 1.0}


def read_c3d_trial(path: str | Path, side: str = "right", events: str = "auto") -> C3DTrial:
    """A C3D trial's knee angle/moment (Plug-in-Gait outputs, if any) and foot strikes.

    ``events``: ``"event"`` the EVENT group, ``"plates"`` force-plate contacts, ``"auto"`` the
    EVENT group when it has strikes of ``side``, else the plates. Plate contacts are on the
    file's clock (first frame included) and assigned to a foot by the centre of pressure's
    distance to that foot's markers (any naming) or geometrically
    (:func:`kneectl.sensing.c3d.plate_contacts`).
    """
    p = Path(path)
    d = read_c3d(p)
    prefix = "R" if side == "right" else "L"
    angle = d.point_series(f"{prefix}KneeAngles")
    moment = d.point_series(f"{prefix}KneeMoment")
    if moment is not None:
        unit = str((d.param("POINT", "MOMENT_UNITS") or ["Nmm"])[0]).strip().lower()
        moment = moment * _MOMENT_TO_NM.get(unit, 1e-3)  # Plug-in-Gait: N·mm/kg
    strikes: dict[str, list[float]] = {"left": [], "right": []}
    source = "EVENT group"
    if events != "plates":
        for s in strikes:
            strikes[s] = [float(v) for v in d.event_times(s, "strike")]
    contacts: dict[str, list[tuple[float, float]]] = {"left": [], "right": []}
    for c in plate_contacts(d):
        if c.side is not None:
            contacts[c.side].append((c.on_s, c.off_s))
    if not strikes[side] and events != "event":
        strikes = {k: [on for on, _ in v] for k, v in contacts.items()}
        source = "force-plate contacts"
    if not strikes[side]:
        ign = f"; EVENT labels not understood: {', '.join(sorted(set(d.ignored_events)))}" \
            if d.ignored_events else ""
        raise InputError(f"{p}: no '{side}' foot strikes (EVENT group or force plates){ign}")
    return C3DTrial(p, side, d.t, d.point_rate_hz, angle, moment,
                    {k: np.sort(np.asarray(v, dtype=float)) for k, v in strikes.items()}, source,
                    {k: np.asarray(sorted(v), dtype=float).reshape(-1, 2)
                     for k, v in contacts.items()},
                    d.body_mass_kg, d.body_mass_source, d)


@dataclass(frozen=True)
class TrialEvents:
    """A C3D trial's gait events on its point frames, as the TG takes them without plantar
    pressures: the heel strikes and toe-offs of one foot and the cadence from both feet's
    strikes (steps/min; NaN before the second strike of either foot)."""

    heel_strike: np.ndarray   # bool (n,), the foot's strikes
    toe_off: np.ndarray       # bool (n,), the foot's toe-offs
    cadence_steps_per_min: np.ndarray
    toe_off_times_s: dict[str, np.ndarray]  # per foot, on the file's clock


def trial_events(tr: C3DTrial, side: str) -> TrialEvents:
    """The TG's event inputs for ``side`` of ``tr``: strikes from the trial's source (EVENT
    group or plates; a plate contact under way at the first frame is no strike), toe-offs from
    the EVENT group's foot-offs or the plate contacts' ends,
    cadence by :class:`kneectl.recognition.gait_events.CadenceEstimator` over both feet's
    strikes in time order."""
    from kneectl.recognition.gait_events import CadenceEstimator

    n = tr.t.size
    t0 = float(tr.t[0])

    def frames(times: np.ndarray) -> list[int]:
        return [k for k in (int(round((tm - t0) * tr.rate_hz)) for tm in times) if 0 <= k < n]

    if tr.strike_source == "EVENT group" and tr.data is not None:
        offs = {f: tr.data.event_times(f, "off") for f in ("left", "right")}
    else:
        offs = {f: np.asarray(tr.plate_contacts.get(f, np.empty((0, 2)))[:, 1])
                for f in ("left", "right")}
    def strike_frames(foot: str) -> list[int]:
        ks = frames(tr.strikes.get(foot, np.empty(0)))
        if tr.strike_source != "EVENT group":
            # a plate contact under way when the recording begins is a foot already standing
            # there, not a strike
            ks = [k for k in ks if k > 0]
        return ks

    hs = np.zeros(n, dtype=bool)
    hs[strike_frames(side)] = True
    to = np.zeros(n, dtype=bool)
    to[frames(offs[side])] = True
    est = CadenceEstimator(tr.rate_hz)
    ev = sorted([(k, 0) for k in strike_frames("left")]
                + [(k, 1) for k in strike_frames("right")])
    cad = np.full(n, np.nan)
    for k, foot in ev:
        cad[k:] = est.heel_strike(k, foot)
    return TrialEvents(hs, to, cad, offs)
