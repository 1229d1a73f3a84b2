"""C3D files from any gait-lab vendor, read with ezc3d (extra ``kneectl[io]``, imported lazily).

One reader, :func:`read_c3d`, turns a C3D file into a :class:`C3DData` on two clocks that both
honour the file's first frame:

* point frames: ``t = (first_frame + i) / point_rate`` (s; ezc3d's first frame counts from 0,
  Vicon Nexus and the EVENT group use the same clock);
* analog samples: ``t = first_frame / point_rate + j / analog_rate`` (the analog/point rate
  ratio is an integer in the C3D standard; it is checked).

Foot of a force-plate contact
-----------------------------
A contact is ``|F_vertical| > 20 N`` after at least 0.1 s below. It belongs to the foot whose
markers are nearest the centre of pressure in the horizontal plane (median over the contact's
frames of the nearest of that foot's markers). Foot markers are found by name, whatever the
vendor: a label's subject prefix (``A22:``) is dropped, case and separators (``._- ``) are
ignored, the side is a leading or trailing ``R``/``L``/``Right``/``Left``, and the rest must be one
of :data:`FOOT_MARKER_ALIASES` (Plug-in-Gait ``RHEE``/``RANK``/``RTOE``, ``R.Heel``/``R.Ankle``
(Cortex), ``RCAL``/``RLMA``/``RMT5`` (IOR, CAST), ``R_HEEL`` ...). Where a file has no such
marker for a foot (or they are missing in the contact's frames), the geometric fallback decides:
the side of the walking direction on which the centre of pressure lies, relative to the centroid
of all markers (walking direction: the centroid's horizontal displacement over the trial; right
foot = right of it, with the vertical axis being the one carrying the plate's largest force).

Events
------
EVENT group (``TIMES`` row 0 minutes, row 1 seconds). The side comes from ``CONTEXTS``
(``Right``/``Left``/``R``/``L``), or from the label when the context is empty or ``General``;
the kind from the label, in the conventions of the major vendors (:data:`STRIKE_ALIASES`,
:data:`OFF_ALIASES`): Vicon ``Foot Strike``/``Foot Off`` with contexts, Motion Analysis
``RHS``/``LHS``/``RTO``/``LTO``, Visual3D ``RON``/``ROFF``, ``Heel Strike``/``Toe Off``,
``Initial Contact``, ``Right Foot Strike`` ...

Plates as the PRM's sensors (layout ``c3d_plates``)
--------------------------------------------------
Each foot's vertical force over its contacts, split heel/MP by the centre of pressure's progress
from its position at the first to its position at the last sample with at least
:data:`COP_RELIABLE_FRACTION` of the contact's peak force (the COP of a small force is noise;
before that sample the load is the heel's, after it the forefoot's). A plate sees nothing off
it and a trial holds one contact per foot, so the calibration's weight value is the subject's
weight (:func:`body_weight_n`: the file's mass x g, else estimated from the contacts) and the
contact detector starts on a one-body-weight loading range (``layouts.toml``); with the
recording's mean total as weight and the insoles' initial range, the mid-stance dip of every
contact was a toe-off.

Events outside the trial (a trimmed export keeping the session's events) are dropped with a
warning; a foot with strikes but no foot-offs is not turned into contacts (it would be one long
contact).

Pelvis turning rate
-------------------
Where the trial has pelvis markers (ASIS/PSIS pairs, a sacrum marker or a pelvis segment, any
naming), the channel ``gyro_yaw_pelvis`` (rad/s, positive counter-clockwise seen from above) is
their heading's rate, as a pelvis IMU would give it (:mod:`kneectl.sensing.pelvis`).

Thigh angle
-----------
Where the trial has Plug-in-Gait's femur segments, ``L_thigh_angle``/``R_thigh_angle`` (rad)
are each thigh's sagittal angle from vertical (:func:`thigh_angle_channels`), as a thigh IMU's
pitch would give it; ``kneectl recognize`` feeds the prosthetic side's
to the PRM as ``thigh_angle`` (the stairs-up rules).

Body mass
---------
``PROCESSING:Bodymass`` (Vicon), else ``SUBJECTS:WEIGHT``/``SUBJECT:WEIGHT``/``PROCESSING:MASS``
(kg), kept only within :data:`~kneectl.sensing.recording.BODY_MASS_RANGE_KG` (20-300 kg, the
range every command accepts; outside it, a warning).

A truncated file (fewer frames than its header declares) is refused: ezc3d reads what is there
without a word.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kneectl.errors import InputError
from kneectl.sensing.pelvis import (
    PELVIS_MARKERS,
    YAW_WINDOW_S,
    pelvis_heading_rad,
    yaw_rate_rad_s,
)
from kneectl.sensing.recording import BODY_MASS_RANGE_KG, FloatArray, Recording, hold_nonfinite

FOOT_MARKER_ALIASES: dict[str, tuple[str, ...]] = {
    "heel": ("hee", "heel", "hel", "cal", "ca", "calc", "calcaneus", "pcal", "hle", "heelp",
             "mhee", "lhee"),
    "ankle": ("ank", "ankle", "mal", "lma", "mma", "lm", "mm", "lmal", "mmal", "malleolus",
              "latmal", "medmal", "ajc", "tio"),
    "toe": ("toe", "mt1", "mt2", "mt5", "mh1", "mh2", "mh5", "fm1", "fm2", "fm5", "vmh", "fmh",
            "smh", "met1", "met2", "met5", "p1m", "p5m", "d5m", "hlx", "hallux", "too", "foo",
            "ttoe"),
}
"""Foot-marker names (after side, case and separators are removed) per landmark."""

STRIKE_ALIASES = ("footstrike", "heelstrike", "strike", "hs", "ic", "initialcontact", "fs",
                  "on", "footcontact", "contact", "heelcontact", "hc", "touchdown", "td",
                  "footon")
OFF_ALIASES = ("footoff", "toeoff", "off", "to", "fo", "liftoff", "lo", "footlift", "toeo")
FOOTSWITCH_ALIASES = ("fs", "footswitch", "footsw", "fsw", "switch", "heelswitch", "swt")

SIDES = ("left", "right")
CONTACT_THRESHOLD_N = 20.0
MIN_UNLOADED_S = 0.1
MIN_TRIAL_S = 1.0
COP_RELIABLE_FRACTION = 0.2
"""Share of a contact's peak force above which its centre of pressure is used."""


@dataclass(frozen=True)
class Contact:
    """One force-plate contact: analog sample range, times on the file's clock, foot."""

    plate: int
    i0: int
    i1: int
    on_s: float
    off_s: float
    side: str | None
    how: str  # "markers RHEE,RANK" / "geometric" / "unassigned: ..."


@dataclass
class C3DData:
    """A C3D trial on its point and analog clocks (see the module docstring).

    Attributes
    ----------
    points : ndarray, shape (3, n_markers, n_frames)
        Marker positions (m), NaN where missing.
    plates : list of (force (3, n_an) N, cop (3, n_an) m)
        ezc3d's force-platform data in the lab frame.
    events : list of (t_s, side, kind, label)
        EVENT-group events understood (kind "strike" or "off").
    """

    path: Path
    point_rate_hz: float
    analog_rate_hz: float
    first_frame: int
    labels: list[str]
    points: FloatArray
    t: FloatArray
    t_analog: FloatArray
    analogs: dict[str, FloatArray]
    analog_units: dict[str, str]
    plates: list[tuple[FloatArray, FloatArray]]
    events: list[tuple[float, str, str, str]]
    ignored_events: list[str]
    body_mass_kg: float | None
    body_mass_source: str | None
    raw: Any = field(repr=False, default=None)
    note: str = ""
    warnings: list[str] = field(default_factory=list)

    def point_series(self, name: str, component: int = 0) -> FloatArray | None:
        """One component of a point (model output such as ``RKneeAngles``) in the file's own
        unit, found by name whatever the subject prefix, case and separators; None if absent."""
        want = _norm(name)
        for i, lab in enumerate(self.labels):
            if _norm(lab) == want:
                return np.asarray(self.raw["data"]["points"][component, i, :], dtype=np.float64)
        return None

    def param(self, group: str, name: str) -> Any | None:
        """A parameter's value (group and name case-insensitive), None if absent."""
        return _param(self.raw["parameters"], group.upper(), name.upper())

    @property
    def n_frames(self) -> int:
        return int(self.t.size)

    def event_times(self, side: str, kind: str) -> FloatArray:
        return np.sort(np.asarray([t for t, s, k, _ in self.events if s == side and k == kind],
                                  dtype=np.float64))

    def frame_of(self, t_s: float) -> int:
        """The point frame (index) nearest ``t_s`` on the file's clock, clipped."""
        k = int(round((t_s - float(self.t[0])) * self.point_rate_hz))
        return min(max(k, 0), self.n_frames - 1)


def _norm(text: str) -> str:
    return re.sub(r"[\s._\-]+", "", str(text).split(":")[-1]).lower()


def split_side(label: str) -> tuple[str | None, str]:
    """(side, rest) of a marker or channel label: ``R.Ankle`` -> ("right", "ankle")."""
    n = _norm(label)
    for word, side in (("right", "right"), ("left", "left")):
        if n.startswith(word) and len(n) > len(word):
            return side, n[len(word):]
        if n.endswith(word) and len(n) > len(word):
            return side, n[: -len(word)]
    if len(n) > 1 and n[0] in "rl":
        return ("right" if n[0] == "r" else "left"), n[1:]
    # a trailing side letter only after a separator ("Heel_R", "FS L"): "SACR" is no side
    if len(n) > 1 and re.search(r"[\s._\-][RrLl]$", str(label).split(":")[-1]):
        return ("right" if n[-1] == "r" else "left"), n[:-1]
    return None, n


def foot_markers(labels: list[str]) -> dict[str, dict[str, list[int]]]:
    """Indices of each foot's markers per landmark (heel, ankle, toe), by alias."""
    out: dict[str, dict[str, list[int]]] = {s: {k: [] for k in FOOT_MARKER_ALIASES}
                                            for s in SIDES}
    for i, lab in enumerate(labels):
        n = _norm(lab)
        candidates = []
        if len(n) > 1 and n[0] in "rl":
            candidates.append(("right" if n[0] == "r" else "left", n[1:]))
        for word in ("right", "left"):
            if n.startswith(word):
                candidates.append((word, n[len(word):]))
        # a trailing side letter only after a separator ("Heel_R"): "Heel" is no left heel
        if len(n) > 1 and re.search(r"[\s._\-][RrLl]$", str(lab).split(":")[-1]):
            candidates.append(("right" if n[-1] == "r" else "left", n[:-1]))
        for word in ("right", "left"):
            if n.endswith(word) and len(n) > len(word):
                candidates.append((word, n[: -len(word)]))
        for side, rest in candidates:
            kind = next((k for k, al in FOOT_MARKER_ALIASES.items() if rest in al), None)
            if kind is not None:
                out[side][kind].append(i)
                break
    return out


def parse_event(context: str, label: str) -> tuple[str | None, str | None]:
    """(side, kind) of one EVENT entry in any vendor's convention; kind "strike"/"off"."""
    ctx = _norm(context)
    side: str | None = {"right": "right", "r": "right", "left": "left", "l": "left"}.get(ctx)
    lab = _norm(label)
    rest = lab
    for word in ("right", "left"):
        if lab.startswith(word) or lab.endswith(word):
            side = side or word
            rest = lab[len(word):] if lab.startswith(word) else lab[: -len(word)]
            break
    else:
        if rest not in STRIKE_ALIASES + OFF_ALIASES and len(lab) > 1:
            s2, r2 = split_side(label)
            if r2 in STRIKE_ALIASES + OFF_ALIASES:
                side = side or s2
                rest = r2
    kind = "strike" if rest in STRIKE_ALIASES else "off" if rest in OFF_ALIASES else None
    return side, kind


def _declared_frames(path: Path) -> tuple[int, int] | None:
    """(first, last) point frame (1-based) from the file's own header; None if unreadable."""
    try:
        with path.open("rb") as fh:
            head = fh.read(512)
            if len(head) < 10:
                return None
            fh.seek((head[0] - 1) * 512 + 3)
            proc = fh.read(1)
    except OSError:
        return None
    endian = ">" if proc and proc[0] == 86 else "<"
    first, last = struct.unpack(endian + "HH", head[6:10])
    return int(first), int(last)


def _param(par: dict[str, Any], group: str, name: str) -> Any | None:
    for g, content in par.items():
        if str(g).upper() == group and isinstance(content, dict):
            for k, v in content.items():
                if str(k).upper() == name and isinstance(v, dict):
                    return v.get("value")
    return None


def _labels(par: dict[str, Any], group: str) -> list[str]:
    """LABELS, then LABELS2, LABELS3 ... (files with more than 255 points or channels)."""
    out = [str(v).strip() for v in (_param(par, group, "LABELS") or [])]
    k = 2
    while (more := _param(par, group, f"LABELS{k}")) is not None:
        out += [str(v).strip() for v in more]
        k += 1
    return out


def _body_mass(par: dict[str, Any]) -> tuple[float | None, str | None]:
    for group, name in (("PROCESSING", "BODYMASS"), ("PROCESSING", "MASS"),
                        ("SUBJECTS", "WEIGHT"), ("SUBJECT", "WEIGHT"), ("SUBJECTS", "MASS"),
                        ("SUBJECT", "MASS")):
        v = _param(par, group, name)
        try:
            m = float(np.asarray(v, dtype=float).ravel()[0])
        except (TypeError, ValueError, IndexError):
            continue
        label = f"{group}:{name.capitalize() if group == 'PROCESSING' else name}"
        if BODY_MASS_RANGE_KG[0] <= m <= BODY_MASS_RANGE_KG[1]:
            return round(m, 2), label
        if m != 0.0 and np.isfinite(m):  # 0 or NaN: "not entered"
            return None, f"{label} = {m:g} kg is outside {BODY_MASS_RANGE_KG[0]:g}-" \
                         f"{BODY_MASS_RANGE_KG[1]:g} kg: not used"
    return None, None


def read_c3d(path: str | Path) -> C3DData:
    """Read a C3D trial; one-line :class:`InputError` on a missing, unreadable or truncated
    file (see the module docstring)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        import ezc3d
    except ImportError:  # pragma: no cover - depends on installed extras
        raise InputError(f"{p}: reading C3D needs the 'ezc3d' package "
                         "(pip install 'kneectl[io]')") from None
    plate_note = ""
    try:
        c = ezc3d.c3d(str(p), extract_forceplat_data=True)
    except Exception as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        try:  # a FORCE_PLATFORM group ezc3d cannot interpret: the rest is still usable
            c = ezc3d.c3d(str(p), extract_forceplat_data=False)
            plate_note = f"force plates not read ({msg})"
        except Exception:
            raise InputError(f"{p}: cannot read C3D ({msg})") from None
    par = c["parameters"]
    rate = float(np.asarray(par["POINT"]["RATE"]["value"]).ravel()[0])
    if not rate > 0:
        raise InputError(f"{p}: POINT:RATE is {rate}, not a frame rate")
    first = int(c["header"]["points"]["first_frame"])
    pts = np.asarray(c["data"]["points"][:3], dtype=np.float64)
    n = pts.shape[2]
    declared = _declared_frames(p)
    if declared is not None and declared[1] < 65535 and declared[1] >= declared[0]:
        want = declared[1] - declared[0] + 1
        if n < want:
            raise InputError(f"{p}: truncated C3D: the header declares {want} frames, the file "
                             f"holds {n} ({want - n} lost)")
    if n < 1:
        raise InputError(f"{p}: C3D file has no frames")
    unit = str((_param(par, "POINT", "UNITS") or ["mm"])[0]).strip().lower()
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(unit, 1e-3)
    labels = _labels(par, "POINT")[: pts.shape[1]]
    labels += [f"point{i}" for i in range(len(labels), pts.shape[1])]
    t = (first + np.arange(n, dtype=np.float64)) / rate
    an = np.asarray(c["data"]["analogs"], dtype=np.float64)
    an = an[0] if an.ndim == 3 else an
    arate = float(np.asarray(_param(par, "ANALOG", "RATE") or [0.0]).ravel()[0]) \
        if an.size else 0.0
    analogs: dict[str, FloatArray] = {}
    units: dict[str, str] = {}
    if an.size and arate > 0:
        ratio = arate / rate
        if abs(ratio - round(ratio)) > 1e-6:
            raise InputError(f"{p}: analog rate {arate:g} Hz is not a whole multiple of the "
                             f"point rate {rate:g} Hz")
        alabels = _labels(par, "ANALOG")
        aunits = [str(s) for s in (_param(par, "ANALOG", "UNITS") or [])]
        for j in range(an.shape[0]):
            name = alabels[j] if j < len(alabels) else f"analog{j}"
            analogs.setdefault(name, an[j])
            units.setdefault(name, aunits[j].strip() if j < len(aunits) else "")
    n_an = an.shape[1] if an.size else 0
    t_an = first / rate + np.arange(n_an, dtype=np.float64) / arate if arate > 0 else \
        np.empty(0)
    plates = []
    for pl in c["data"].get("platform", []) or []:
        f = np.asarray(pl["force"], dtype=np.float64)
        cop = np.asarray(pl["center_of_pressure"], dtype=np.float64)
        cunit = str(pl.get("unit_position", "mm")).strip().lower()
        cop = cop * {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(cunit, 1e-3)
        if f.shape[-1] == n_an:
            plates.append((f, cop))
    events: list[tuple[float, str, str, str]] = []
    ignored: list[str] = []
    times = _param(par, "EVENT", "TIMES")
    if times is not None:
        tm = np.asarray(times, dtype=np.float64)
        tm = tm[0] * 60.0 + tm[1] if tm.ndim == 2 and tm.shape[0] == 2 else tm.ravel()
        ctxs = [str(s) for s in (_param(par, "EVENT", "CONTEXTS") or [])]
        labs = [str(s) for s in (_param(par, "EVENT", "LABELS") or [])]
        for i, ti in enumerate(tm):
            lab = labs[i] if i < len(labs) else ""
            side, kind = parse_event(ctxs[i] if i < len(ctxs) else "", lab)
            if side is None or kind is None:
                ignored.append(f"{(ctxs[i] + ' ') if i < len(ctxs) else ''}{lab}".strip())
            else:
                events.append((float(ti), side, kind, lab))
    mass, source = _body_mass(par)
    mass_warning = source if mass is None and source is not None else None
    source = source if mass is not None else None
    # events outside the trial (a trimmed export keeps the whole session's events) are dropped
    # with a word, never moved onto the first or last frame
    half = 0.5 / rate
    inside = [e for e in events if t[0] - half <= e[0] <= t[-1] + half]
    warns = [mass_warning] if mass_warning else []
    if len(inside) < len(events):
        out_ev = [e for e in events if e not in inside]
        warns.append(f"{len(out_ev)} EVENT(s) outside the trial ({t[0]:.3f}-{t[-1]:.3f} s) "
                     "dropped: " + ", ".join(f"{s_} {lab or k} at {ti:.3f} s"
                                             for ti, s_, k, lab in sorted(out_ev)[:4])
                     + (" ..." if len(out_ev) > 4 else ""))
    return C3DData(p, rate, arate, first, labels, pts * scale, t, t_an, analogs, units, plates,
                   sorted(inside), ignored, mass, source, c, plate_note, warns)


def _vertical_axis(force: FloatArray, on: np.ndarray) -> int:
    return int(np.argmax(np.median(np.abs(force[:, on]), axis=1)))


def plate_contacts(d: C3DData, threshold_n: float = CONTACT_THRESHOLD_N,
                   min_unloaded_s: float = MIN_UNLOADED_S) -> list[Contact]:
    """Every force-plate contact with its foot (see the module docstring)."""
    out: list[Contact] = []
    if not d.plates:
        return out
    markers = foot_markers(d.labels)
    gap = max(int(round(min_unloaded_s * d.analog_rate_hz)), 1)
    ratio = int(round(d.analog_rate_hz / d.point_rate_hz))
    finite = np.asarray(np.isfinite(d.points).all(axis=0))  # (n_markers, n_frames)
    for ip, (force, cop) in enumerate(d.plates):
        on_any = np.abs(force).max(axis=0) > threshold_n
        if not on_any.any():
            continue
        up = _vertical_axis(force, on_any)
        horiz = [a for a in range(3) if a != up]
        on = np.abs(force[up]) > threshold_n
        starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
        if on[0]:
            starts = np.concatenate(([0], starts))
        for k in starts:
            if k > 0 and k >= gap and on[k - gap:k].any():
                continue
            if 0 < k < gap and on[:k].any():
                continue
            rest = ~on[k:]
            end = k + int(np.argmax(rest)) if rest.any() else on.size - 1
            frames = np.unique(np.clip(np.arange(k, end + 1) // ratio, 0, d.n_frames - 1))
            idx = frames * ratio
            cxy = cop[horiz][:, np.clip(idx, 0, cop.shape[1] - 1)]
            ok_cop = np.isfinite(cxy).all(axis=0)
            side, how = _assign(d, markers, finite, frames[ok_cop], cxy[:, ok_cop], horiz)
            out.append(Contact(ip, int(k), int(end), float(d.t_analog[k]),
                               float(d.t_analog[end]), side, how))
    return out


def _assign(d: C3DData, markers: dict[str, dict[str, list[int]]], finite: np.ndarray,
            frames: np.ndarray, cxy: FloatArray, horiz: list[int]) -> tuple[str | None, str]:
    if frames.size == 0:
        return None, "unassigned: no centre of pressure"
    dist: dict[str, float] = {}
    used: dict[str, list[str]] = {}
    for side in SIDES:
        idx = [i for k in ("heel", "ankle", "toe") for i in markers[side][k]]
        if not idx:
            continue
        per_frame = []
        for j, fr in enumerate(frames):
            good = [i for i in idx if finite[i, fr]]
            if good:
                xy = d.points[horiz][:, good, fr]
                per_frame.append(float(np.min(np.hypot(xy[0] - cxy[0, j], xy[1] - cxy[1, j]))))
        if per_frame:
            dist[side] = float(np.median(per_frame))
            used[side] = [d.labels[i] for i in idx]
    if len(dist) == 2:
        side = min(dist, key=lambda s: dist[s])
        return side, "markers " + ",".join(used[side][:3])
    if len(dist) == 1:
        (side, dd), = dist.items()
        if dd < 0.15:  # 15 cm: the foot of those markers stands on the plate
            return side, "markers " + ",".join(used[side][:3])
    return _geometric(d, finite, frames, cxy, horiz)


def _geometric(d: C3DData, finite: np.ndarray, frames: np.ndarray, cxy: FloatArray,
               horiz: list[int]) -> tuple[str | None, str]:
    """Side of the walking direction on which the centre of pressure lies."""
    if d.points.shape[1] == 0:
        return None, "unassigned: no markers"
    xy = d.points[horiz]
    with np.errstate(invalid="ignore"):
        cen = np.nanmean(np.where(finite[None], xy, np.nan), axis=1)  # (2, n_frames)
    ok = np.isfinite(cen).all(axis=0)
    if ok.sum() < 2:
        return None, "unassigned: too few markers"
    kk = np.flatnonzero(ok)
    fwd = cen[:, kk[-1]] - cen[:, kk[0]]
    if float(np.hypot(*fwd)) < 0.2:
        return None, "unassigned: the subject does not walk (centroid moves < 0.2 m)"
    fwd = fwd / np.hypot(*fwd)
    sides = []
    for j, fr in enumerate(frames):
        if ok[fr]:
            off = cxy[:, j] - cen[:, fr]
            sides.append(fwd[0] * off[1] - fwd[1] * off[0])
    if not sides:
        return None, "unassigned: no markers in the contact's frames"
    cross = float(np.median(sides))
    # right-handed lab: (x, y, z) with z up and (y, z, x) with x up are cyclic, (x, z) with y up
    # is not; right of the walking direction, the vertical cross product is negative
    handed = -1.0 if horiz == [0, 2] else 1.0
    return ("right" if cross * handed < 0 else "left"), "geometric"


def footswitch_channels(d: C3DData) -> dict[str, str]:
    """Analog channels named as a foot's footswitch (``LFS``, ``R Foot Switch`` ...)."""
    out: dict[str, str] = {}
    for name in d.analogs:
        side, rest = split_side(name)
        if side is not None and rest in FOOTSWITCH_ALIASES and side not in out:
            out[side] = name
    return out


def switches(x: FloatArray) -> bool:
    """Whether a footswitch signal switches between two levels (not a flat or noisy line)."""
    lo, hi = np.percentile(x, [5, 95])
    if not hi > lo:
        return False
    high = x > (lo + hi) / 2
    frac = float(high.mean())
    if not 0.1 <= frac <= 0.9:
        return False
    spread = float(np.std(x[high]) + np.std(x[~high])) / 2
    return bool((hi - lo) > 8.0 * spread)


def frame_means(d: C3DData, x: FloatArray) -> FloatArray:
    """An analog-rate series averaged over each point frame."""
    ratio = int(round(d.analog_rate_hz / d.point_rate_hz))
    n = min(d.n_frames, x.size // ratio)
    out = np.full(d.n_frames, np.nan)
    out[:n] = x[: n * ratio].reshape(n, ratio).mean(axis=1)
    if n < d.n_frames and n > 0:
        out[n:] = out[n - 1]
    return out


C3D_LAYOUTS = ("c3d_footswitch", "c3d_events", "c3d_plates")


def _event_contact(d: C3DData, side: str) -> FloatArray | None:
    """1 between a foot's strike and its next foot-off (EVENT group), 0 otherwise; before the
    first and after the last event, the state the event implies. ``None`` unless the foot has
    both strikes and foot-offs (strikes alone would make one long contact)."""
    ev = [(t, k) for t, s, k, _ in d.events if s == side]
    if not (any(k == "strike" for _, k in ev) and any(k == "off" for _, k in ev)):
        return None
    x = np.zeros(d.n_frames)
    state = 0.0 if ev[0][1] == "strike" else 1.0
    k0 = 0
    for t, kind in ev:
        k = d.frame_of(t)
        x[k0:k] = state
        state = 1.0 if kind == "strike" else 0.0
        k0 = k
    x[k0:] = state
    return x


def pelvis_markers(labels: list[str]) -> dict[str, int]:
    """The index of each pelvis marker role of :data:`~kneectl.sensing.pelvis.PELVIS_MARKERS`
    found in ``labels`` (the first match, any vendor's naming: see :func:`split_side`)."""
    out: dict[str, int] = {}
    for role, (aliases, side) in PELVIS_MARKERS.items():
        for i, lab in enumerate(labels):
            s, rest = split_side(lab) if side is not None else (None, _norm(lab))
            if s == side and rest in aliases:
                out[role] = i
                break
    return out


def pelvis_yaw_channel(d: C3DData) -> tuple[FloatArray, str] | None:
    """``gyro_yaw_pelvis`` (rad/s, + = counter-clockwise seen from above) from the trial's pelvis
    markers (:mod:`kneectl.sensing.pelvis`: heading from the ASIS/PSIS pairs, sacrum or pelvis
    segment; rate by :func:`~kneectl.sensing.pelvis.yaw_rate_rad_s`, a centred one-stride
    window) and a note for the meta; ``None`` without pelvis markers."""
    got = pelvis_heading_rad(d.points, d.labels, pelvis_markers(d.labels))
    if got is None:
        return None
    heading, how = got
    rate = yaw_rate_rad_s(heading, d.t)
    missing = int((~np.isfinite(heading)).sum())
    note = (f"from {how}; centred {YAW_WINDOW_S:g} s window mean of the heading rate"
            + (f"; {missing} frame(s) without the markers" if missing else ""))
    return rate, note


def _point(d: C3DData, name: str) -> FloatArray | None:
    """A point's (3, n) coordinates, found by name as :meth:`C3DData.point_series`."""
    cols = [d.point_series(name, c) for c in range(3)]
    if any(c is None for c in cols):
        return None
    return np.vstack(cols)  # type: ignore[arg-type]


def femur_pitch_rad(origin: FloatArray, proximal: FloatArray, anterior: FloatArray,
                    up_axis: int | None = None, up_sign: float = 1.0) -> FloatArray:
    """The femur's sagittal angle from vertical (rad, + = flexed: the knee ahead of the hip)
    per frame, from its segment's origin at the knee, a point on its long axis toward the hip
    and one on its anterior axis (each (3, n), any unit): ``atan2(-u.f, u.z)`` with ``u`` the
    long axis (knee to hip), ``f`` the anterior axis's horizontal direction and ``z`` the
    vertical: laboratory axis ``up_axis`` with ``up_sign`` (from the pelvis, see
    :func:`thigh_angle_channels`), else the axis the long axis is mostly along (its sign: the
    hip above the knee; wrong for a thigh flexed beyond 45 deg most of the time, as seated).
    Independent of the heading and of the side."""
    u = proximal - origin
    u = u / np.linalg.norm(u, axis=0)
    fa = anterior - origin
    if up_axis is None:
        up = int(np.nanargmax(np.nanmean(np.abs(u), axis=1))) if np.isfinite(u).any() else 2
        sign = 1.0 if np.nanmean(u[up]) > 0 else -1.0
    else:
        up, sign = up_axis, up_sign
    horiz = [i for i in range(3) if i != up]
    f = fa[horiz] / np.linalg.norm(fa[horiz], axis=0)
    return np.asarray(np.arctan2(-(u[horiz[0]] * f[0] + u[horiz[1]] * f[1]), sign * u[up]),
                      dtype=np.float64)


def thigh_angle_channels(d: C3DData) -> tuple[dict[str, FloatArray], str] | None:
    """``L_thigh_angle``/``R_thigh_angle`` (rad, the thigh's sagittal angle from vertical,
    + = flexed forward: what a thigh IMU's pitch gives) from the Plug-in-Gait femur segment
    (``{L,R}FEO`` its origin at the knee, ``FEP`` on its long axis toward the hip, ``FEA`` on
    its anterior axis), and a note; ``None`` when the trial has none.

    The angle is :func:`femur_pitch_rad`'s: it does not depend on the walking direction (the
    model's hip and pelvis angles do: after a 90 deg turn the pelvis's tilt and obliquity are
    mixed, and hip flexion less pelvic tilt read 40-52 deg at level strikes of the biomechZoo
    turns). A frame the model left out (NaN) takes the last computed one (the first at the
    start)."""
    out: dict[str, FloatArray] = {}
    held = 0
    # the laboratory's vertical from the pelvis segment's proximal axis (PELP - PELO: the pelvis
    # stays within some 30 deg of upright walking, on stairs and seated), where it is
    up_axis: int | None = None
    up_sign = 1.0
    po, pp = _point(d, "PELO"), _point(d, "PELP")
    if po is not None and pp is not None and np.isfinite(pp - po).any():
        v = np.nanmean(pp - po, axis=1)
        up_axis = int(np.argmax(np.abs(v)))
        up_sign = 1.0 if v[up_axis] > 0 else -1.0
    for pre in ("L", "R"):
        o, p, a = (_point(d, f"{pre}{k}") for k in ("FEO", "FEP", "FEA"))
        if o is None or p is None or a is None:
            continue
        ang = femur_pitch_rad(o, p, a, up_axis, up_sign)
        bad = ~np.isfinite(ang)
        if bad.all():
            continue
        held += int(bad.sum())
        hold_nonfinite(ang)
        out[f"{pre}_thigh_angle"] = ang
    if not out:
        return None
    return out, ("Plug-in-Gait femur segment's long axis from vertical"
                 + (f"; {held} frame(s) held" if held else ""))


def c3d_channels(d: C3DData) -> tuple[dict[str, FloatArray], dict[str, str]]:
    """The channels of a C3D trial on its point clock and notes for the recording's meta.

    ``L_heel``/``L_mp``/``R_heel``/``R_mp``/``L_total``/``R_total`` (N): each foot's force-plate
    vertical force over its contacts, split between heel and MP by the centre of pressure's
    progress along that contact (heel share 1 at the contact's first centre of pressure, 0 at
    its last; the COP runs heel -> toe in walking); zero off the plates.
    ``L_contact``/``R_contact`` (0/1): from the EVENT group. ``L_footswitch``/``R_footswitch``
    (the channel's unit): footswitch analog channels, averaged over each frame.
    ``gyro_yaw_pelvis`` (rad/s): the pelvis's turning rate from its markers, where it has them
    (:func:`pelvis_yaw_channel`). ``L_thigh_angle``/``R_thigh_angle`` (rad): each thigh's
    angle from vertical, where the model's femur segments are in the file
    (:func:`thigh_angle_channels`; the PRM takes the prosthetic side's as ``thigh_angle``).
    """
    n = d.n_frames
    ch: dict[str, FloatArray] = {}
    meta: dict[str, str] = {"point_rate_hz": f"{d.point_rate_hz:g}",
                            "analog_rate_hz": f"{d.analog_rate_hz:g}",
                            "first_frame": str(d.first_frame)}
    if d.note:
        meta["note"] = d.note
    contacts = plate_contacts(d)
    heel = {s: np.zeros(n) for s in SIDES}
    mp = {s: np.zeros(n) for s in SIDES}
    ratio = int(round(d.analog_rate_hz / d.point_rate_hz)) if d.analog_rate_hz else 1
    for c in contacts:
        if c.side is None:
            continue
        force, cop = d.plates[c.plate]
        up = _vertical_axis(force, np.abs(force).max(axis=0) > CONTACT_THRESHOLD_N)
        fz = np.abs(force[up, c.i0:c.i1 + 1])
        horiz = [a for a in range(3) if a != up]
        xy = cop[horiz, c.i0:c.i1 + 1]
        share = np.full(fz.size, 0.5)
        # the centre of pressure is noise while the force is small (first and last frames of
        # a contact): its ends are taken where the force is a fair share of the contact's peak
        fin = np.isfinite(xy).all(axis=0) & np.isfinite(fz)
        ok = fin & (np.nan_to_num(fz) >= COP_RELIABLE_FRACTION * float(np.nanmax(fz)))
        if ok.sum() >= 2:
            i_a, i_b = np.flatnonzero(ok)[0], np.flatnonzero(ok)[-1]
            a, b = xy[:, i_a], xy[:, i_b]
            L = float(np.hypot(*(b - a)))
            if L > 0.02:
                prog = ((xy[0] - a[0]) * (b - a)[0] + (xy[1] - a[1]) * (b - a)[1]) / L**2
                share = np.where(ok, np.clip(prog, 0.0, 1.0), 0.5)
                share[:i_a] = 0.0  # loading: the heel
                share[i_b + 1:] = 1.0  # unloading: the forefoot
        fz = np.nan_to_num(fz)
        h_an = np.zeros(force.shape[1])
        m_an = np.zeros(force.shape[1])
        h_an[c.i0:c.i1 + 1] = fz * (1.0 - share)
        m_an[c.i0:c.i1 + 1] = fz * share
        heel[c.side] += np.nan_to_num(frame_means(d, h_an)) if ratio else 0.0
        mp[c.side] += np.nan_to_num(frame_means(d, m_an)) if ratio else 0.0
    for s, pre in (("left", "L"), ("right", "R")):
        ch[f"{pre}_heel"] = heel[s]
        ch[f"{pre}_mp"] = mp[s]
        ch[f"{pre}_total"] = heel[s] + mp[s]
    how = [c.how.split(" ")[0].rstrip(":") for c in contacts]
    meta["plate_contacts"] = (f"{sum(c.side == 'left' for c in contacts)} left, "
                              f"{sum(c.side == 'right' for c in contacts)} right, "
                              f"{sum(c.side is None for c in contacts)} unassigned "
                              f"({how.count('markers')} by markers, {how.count('geometric')} "
                              "geometric)")
    ev = {s: _event_contact(d, s) for s in SIDES}
    if ev["left"] is not None and ev["right"] is not None:
        ch["L_contact"], ch["R_contact"] = ev["left"], ev["right"]
    elif d.events:
        kinds = {s: sorted({k for _, s_, k, _ in d.events if s_ == s}) for s in SIDES}
        d.warnings.append("EVENT group not used as contacts (each foot needs strikes and "
                          "foot-offs; has: " + ", ".join(f"{s} {'/'.join(k) or 'none'}"
                                                         for s, k in kinds.items()) + ")")
    meta["events"] = (f"{len(d.events)} understood"
                      + (f", ignored: {', '.join(sorted(set(d.ignored_events)))}"
                         if d.ignored_events else ""))
    yaw = pelvis_yaw_channel(d)
    if yaw is not None:
        ch["gyro_yaw_pelvis"], meta["gyro_yaw_pelvis"] = yaw
    thighs = thigh_angle_channels(d)
    if thighs is not None:
        ch.update(thighs[0])
        meta["thigh_angle"] = thighs[1]
    fsw = footswitch_channels(d)
    good_fsw = False
    if set(fsw) == set(SIDES):
        ch["L_footswitch"] = frame_means(d, d.analogs[fsw["left"]])
        ch["R_footswitch"] = frame_means(d, d.analogs[fsw["right"]])
        good_fsw = switches(d.analogs[fsw["left"]]) and switches(d.analogs[fsw["right"]])
        meta["footswitch_channels"] = (f"{fsw['left']}, {fsw['right']}"
                                       + ("" if good_fsw else " (no switching seen)"))
    if good_fsw:
        meta["default_layout"] = "c3d_footswitch"
    elif "L_contact" in ch:
        meta["default_layout"] = "c3d_events"
    else:
        meta["default_layout"] = "c3d_plates"
    if d.warnings:
        meta["warnings"] = " | ".join(d.warnings)
    if d.body_mass_kg is not None:
        meta["body_mass_kg"] = f"{d.body_mass_kg:g}"
        meta["body_mass_source"] = str(d.body_mass_source)
    bw, bw_source = body_weight_n(d, contacts)
    if bw is not None:
        meta["body_weight_n"] = f"{bw:.6g}"
        meta["body_weight_source"] = str(bw_source)
    return ch, meta


G_M_S2 = 9.81
MEAN_CONTACT_FORCE_BW = 0.83
"""Mean vertical force of a whole walking contact, in body weights: over a stride of period T
the two feet's impulses add to ``m g T``, each foot's is ``m g T / 2 = F_mean x stance``, so
``F_mean / (m g) = T / (2 stance) = 1 / (2 x 0.6)`` at the usual 60 % stance. Measured on the
biomechzoo trials (whose files state the mass): 0.78-0.85."""


def body_weight_n(d: C3DData, contacts: list[Contact] | None = None
                  ) -> tuple[float | None, str | None]:
    """The subject's weight (N) for a plate trial's calibration (the plates' standing total).

    The file's body mass x g when it has one; else estimated from the plates: the median over
    the assigned, complete contacts (neither at the trial's start nor end) of their mean
    vertical force, divided by :data:`MEAN_CONTACT_FORCE_BW`. None without either.
    """
    if d.body_mass_kg is not None:
        return d.body_mass_kg * G_M_S2, f"{d.body_mass_source} x g"
    cs = plate_contacts(d) if contacts is None else contacts
    means = []
    for c in cs:
        force = d.plates[c.plate][0]
        if c.side is None or c.i0 == 0 or c.i1 >= force.shape[1] - 1:
            continue
        up = _vertical_axis(force, np.abs(force).max(axis=0) > CONTACT_THRESHOLD_N)
        fz = np.abs(force[up, c.i0:c.i1 + 1])
        if np.isfinite(fz).any():
            means.append(float(np.nanmean(fz)))
    if not means:
        return None, None
    return (float(np.median(means)) / MEAN_CONTACT_FORCE_BW,
            f"estimated from {len(means)} plate contact(s): mean force / "
            f"{MEAN_CONTACT_FORCE_BW}")


def read_c3d_recording(path: Path, nan_policy: str = "error") -> Recording:
    """A C3D trial as a :class:`Recording` on its point clock (channels: :func:`c3d_channels`;
    default layout in ``meta["default_layout"]``: footswitches that switch, else the EVENT
    group's contacts, else the force plates)."""
    d = read_c3d(path)
    ch, meta = c3d_channels(d)
    meta = {"record": Path(path).stem, "units": "N (plates)", **meta}
    rec = Recording(Path(path), d.t.copy(), d.point_rate_hz, ch, "c3d", meta)
    # gait-lab trials are short (a walkway: 1.5-3 s); one second holds a stride at 60 steps/min
    return rec.validate(min_duration_s=MIN_TRIAL_S, nan_policy=nan_policy)
