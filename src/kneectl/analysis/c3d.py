"""Reading C3D gait trials: Plug-in-Gait knee outputs and foot strikes (EVENT group or force
plates), with ezc3d (an analysis extra, imported lazily)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.errors import InputError


@dataclass(frozen=True)
class C3DTrial:
    path: Path
    side: str
    t: np.ndarray                  # s, frame / point rate (the clock of the EVENT times)
    rate_hz: float
    knee_angle_deg: np.ndarray | None
    knee_moment_nm_per_kg: np.ndarray | None
    strikes: dict[str, np.ndarray]  # "left"/"right" -> strike times (s)
    strike_source: str = "EVENT group"
    # "left"/"right" -> (k, 2) force-plate contacts (onset, end) in s; empty without plates
    plate_contacts: dict[str, np.ndarray] = field(default_factory=dict)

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


def _plate_contacts(c: Any, labels: list[str], pts: np.ndarray, rate: float,
                    first: int) -> dict[str, list[tuple[float, float]]]:
    """Force-plate contacts per foot, (onset, end) in s: |Fz| > 20 N after >= 0.1 s unloaded,
    the foot being the one whose ankle marker is nearest the contact's centre of pressure."""
    out: dict[str, list[tuple[float, float]]] = {"left": [], "right": []}
    arate = float(c["parameters"]["ANALOG"]["RATE"]["value"][0])

    def ankle(prefix: str) -> int | None:
        for name in ("ANK", "HEE"):
            for i, lab in enumerate(labels):
                if lab.split(":")[-1] == prefix + name:
                    return i
        return None

    ia = {"right": ankle("R"), "left": ankle("L")}
    for plate in c["data"].get("platform", []):
        fz = np.abs(np.asarray(plate["force"])[2])
        cop = np.asarray(plate["center_of_pressure"])
        on = fz > 20.0
        gap = int(0.1 * arate)
        for k in np.flatnonzero(on[1:] & ~on[:-1]) + 1:
            if k >= gap and on[k - gap:k].any():
                continue
            end = k + int(np.argmax(~on[k:])) if (~on[k:]).any() else on.size - 1
            mid = (k + end) // 2
            frame = min(max(int(round(mid / arate * rate)) - first, 0), pts.shape[2] - 1)
            dist = {s: (np.hypot(*(pts[:2, i, frame] - cop[:2, mid])) if i is not None
                        else np.inf) for s, i in ia.items()}
            if np.isfinite(min(dist.values())):
                out[min(dist, key=lambda s: dist[s])].append((k / arate, end / arate))
    return out


def read_c3d_trial(path: str | Path, side: str = "right", events: str = "auto") -> C3DTrial:
    """A C3D trial's knee angle/moment (Plug-in-Gait outputs, if any) and foot strikes.

    ``events``: ``"event"`` the EVENT group, ``"plates"`` force-plate contacts, ``"auto"`` the
    EVENT group when it has strikes of ``side``, else the plates.
    """
    try:
        import ezc3d
    except ImportError:  # pragma: no cover
        raise InputError(f"{path}: reading C3D needs 'ezc3d'") from None
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        c = ezc3d.c3d(str(p), extract_forceplat_data=True)
    except Exception as exc:
        raise InputError(f"{p}: cannot read C3D ({str(exc).splitlines()[0]})") from None
    par = c["parameters"]
    rate = float(par["POINT"]["RATE"]["value"][0])
    first = int(c["header"]["points"]["first_frame"])
    pts = c["data"]["points"]
    n = pts.shape[2]
    t = (first + np.arange(n)) / rate
    labels = [str(s) for s in par["POINT"]["LABELS"]["value"]]
    prefix = "R" if side == "right" else "L"

    def find(name: str) -> int | None:
        for i, lab in enumerate(labels):
            if lab.split(":")[-1] == f"{prefix}{name}":
                return i
        return None

    ia, im = find("KneeAngles"), find("KneeMoment")
    angle = pts[0, ia, :].astype(float) if ia is not None else None
    moment = pts[0, im, :].astype(float) / 1000.0 if im is not None else None  # N·mm/kg
    strikes: dict[str, list[float]] = {"left": [], "right": []}
    source = "EVENT group"
    if "EVENT" in par and events != "plates":
        ev = par["EVENT"]
        times = np.asarray(ev["TIMES"]["value"], float)
        times = times[1] if times.ndim == 2 else times
        for ctx, lab, tm in zip(ev["CONTEXTS"]["value"], ev["LABELS"]["value"], times,
                                strict=False):
            if str(lab).strip().lower() == "foot strike":
                strikes[str(ctx).strip().lower()].append(float(tm))
    contacts = _plate_contacts(c, labels, pts, rate, first)
    if not strikes[side] and events != "event":
        strikes = {k: [on for on, _ in v] for k, v in contacts.items()}
        source = "force-plate contacts"
    if not strikes[side]:
        raise InputError(f"{p}: no '{side}' foot strikes (EVENT group or force plates)")
    return C3DTrial(p, side, t, rate, angle, moment,
                    {k: np.sort(np.asarray(v)) for k, v in strikes.items()}, source,
                    {k: np.asarray(sorted(v), dtype=float).reshape(-1, 2)
                     for k, v in contacts.items()})
