"""The pelvis's turning rate from gait-lab markers: the frame channel ``gyro_yaw_pelvis`` (rad/s).

A gait lab has no pelvis gyroscope, but it has the pelvis's markers; their heading, differentiated
over time, is what a pelvis IMU's yaw axis reports, so an IMU-less C3D trial and a pelvis IMU feed
the same rule (the PRM's ``TURNING`` event, ``turn_rate_rad_s`` in ``prm.toml``).

Heading
-------
:func:`pelvis_heading_rad` picks *one* source for the whole trial (a switch of source mid-trial
would be a step in the heading, i.e. a spike in the rate): the first of these with the most frames
where its markers are all present,

1. the ASIS pair (``LASI``/``RASI``, ``L.ASIS``, ``RIAS``, ``ASIS_R`` ...): forward is the
   horizontal perpendicular of left -> right ASIS;
2. the PSIS pair (``LPSI``/``RPSI``, ``L.PSIS``, ``RIPS`` ...): the same;
3. the ASIS midpoint and a rear marker (``SACR``/``Sacrum``/``S1``/``V.Sacral``, else the PSIS
   midpoint): forward is rear -> ASIS midpoint;
4. a pelvis segment's origin and anterior point (Plug-in-Gait ``PELO``/``PELA``).

Markers are found by name whatever the vendor (:func:`kneectl.sensing.c3d.pelvis_markers`, by the
aliases of :data:`PELVIS_MARKERS`): a subject prefix (``A22:``) is dropped, case and separators are
ignored, the side is a leading or trailing ``L``/``R``/``Left``/``Right``.

The vertical is the median normal of the pelvis (left -> right ASIS x rear -> ASIS midpoint, a
right-handed lab frame as the C3D standard has it) when both ASIS and a rear marker are there, so a
y-up lab works as a z-up one; otherwise +z is assumed (and said in the source text).

Sign convention: **positive = counter-clockwise seen from above** (a rotation about the upward
vertical: a left turn). The biomechZoo turning trials turn clockwise (right turns): negative.

Rate
----
:func:`yaw_rate_rad_s`: the heading unwrapped, its gaps bridged, and differentiated over time in
seconds by a window mean (below).
"""

from __future__ import annotations

import numpy as np

from kneectl.sensing.recording import FloatArray

YAW_WINDOW_S = 1.0
"""Width (s) of the window the turning rate is averaged over: about one stride. Within a stride the
pelvis rotates back and forth (transverse pelvic rotation, once per stride: in the biomechZoo
children the unsmoothed marker rate reaches 1.2-2.0 rad/s on *straight* walks); a window of one
stride cancels that oscillation and keeps the change of heading."""
MAX_GAP_S = 0.25
"""Gaps (non-finite heading) up to this long are bridged by linear interpolation of the unwrapped
heading; longer ones split the trial into segments."""

ASIS_ALIASES = ("asi", "asis", "ias", "sias", "antsupiliac")
PSIS_ALIASES = ("psi", "psis", "ips", "sips", "postsupiliac")
SACRUM_ALIASES = ("sacr", "sacrum", "sac", "sacral", "vsacral", "s1")
SEGMENT_ORIGIN = ("pelo",)
SEGMENT_ANTERIOR = ("pela",)

# the horizontal plane's two lab axes, in the order that makes (a, b, up) right-handed
_PLANE = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


def yaw_rate_rad_s(heading_rad: FloatArray, t_s: FloatArray, window_s: float = YAW_WINDOW_S,
                   max_gap_s: float = MAX_GAP_S, centred: bool = True) -> FloatArray:
    """The turning rate (rad/s) of a heading angle (rad) sampled at times ``t_s`` (s).

    1. The heading is unwrapped over its finite samples (so +pi -> -pi is no jump; a gap must not
       hide more than half a turn).
    2. Gaps of at most ``max_gap_s`` are bridged by linear interpolation of the unwrapped heading
       in time. The finite stretches left are *segments*; frames outside every segment (a longer
       gap, before the first or after the last finite sample) get **0 rad/s** (not turning: the
       rule stays off where the markers are missing).
    3. Filter: the rate at frame i is the heading's change over the window of ``window_s`` s
       around it divided by the window's duration, ``(h[b] - h[a]) / (t[b] - t[a])`` - the mean
       of the derivative over the window, i.e. a moving average of width ``window_s`` of the
       backward difference. ``centred=True`` (an offline trial): ``a``, ``b`` = i -/+ half the
       window, zero phase; ``centred=False`` (a causal source: the same filter a real-time pelvis
       IMU's integrated rate would pass through, half a window late): ``a`` = i - the window,
       ``b`` = i. Both are clipped to the frame's segment (the window shrinks at its ends); a
       window of a single frame gives 0.

    Units: ``heading_rad`` rad, ``t_s`` s, ``window_s`` and ``max_gap_s`` s; returns rad/s, with
    the heading's sign (positive = the heading angle increasing).
    """
    h = np.asarray(heading_rad, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    n = h.size
    out = np.zeros(n)
    ok = np.isfinite(h)
    if ok.sum() < 2:
        return out
    idx = np.flatnonzero(ok)
    hu = np.full(n, np.nan)
    hu[idx] = np.unwrap(h[idx])
    # bridge the short gaps
    step = np.diff(t[idx])
    short = np.flatnonzero((np.diff(idx) > 1) & (step <= max_gap_s + 1e-9))
    for j in short:
        i0, i1 = idx[j], idx[j + 1]
        hu[i0 + 1:i1] = np.interp(t[i0 + 1:i1], (t[i0], t[i1]), (hu[i0], hu[i1]))
    good = np.isfinite(hu)
    # each frame's segment: [first, last] frame of its run of finite headings
    k = np.arange(n)
    start = np.where(good & ~np.concatenate(([False], good[:-1])), k, -1)
    start = np.maximum.accumulate(start)
    end = np.where(good & ~np.concatenate((good[1:], [False])), k, n)
    end = np.minimum.accumulate(end[::-1])[::-1]
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    w = max(int(round(window_s / dt)), 1)
    if centred:
        a, b = k - w // 2, k + (w - w // 2)
    else:
        a, b = k - w, k
    a = np.clip(np.maximum(a, start), 0, n - 1)
    b = np.clip(np.minimum(b, end), 0, n - 1)
    use = good & (b > a)
    out[use] = (hu[b[use]] - hu[a[use]]) / (t[b[use]] - t[a[use]])
    return out


PELVIS_MARKERS = {"lasi": (ASIS_ALIASES, "left"), "rasi": (ASIS_ALIASES, "right"),
                  "lpsi": (PSIS_ALIASES, "left"), "rpsi": (PSIS_ALIASES, "right"),
                  "sacrum": (SACRUM_ALIASES, None), "pelo": (SEGMENT_ORIGIN, None),
                  "pela": (SEGMENT_ANTERIOR, None)}
"""The pelvis's markers by role: (aliases, side); the C3D reader resolves the names
(:func:`kneectl.sensing.c3d.pelvis_markers`)."""


def pelvis_heading_rad(points: FloatArray, labels: list[str], markers: dict[str, int],
                       ) -> tuple[FloatArray, str] | None:
    """The pelvis's heading (rad, counter-clockwise from the lab's first horizontal axis, seen
    from above) per frame from marker positions ``points`` (3, n_markers, n_frames; NaN where
    missing) named ``labels``, with ``markers`` the index of each role of
    :data:`PELVIS_MARKERS` the trial has; and a text naming the markers and the vertical used.
    ``None`` without pelvis markers (see the module docstring for the choice of source)."""
    la, ra = markers.get("lasi"), markers.get("rasi")
    lp, rp = markers.get("lpsi"), markers.get("rpsi")
    sac, po, pa = markers.get("sacrum"), markers.get("pelo"), markers.get("pela")

    def pos(i: int) -> FloatArray:
        return np.asarray(points[:, i, :], dtype=np.float64)

    asis: FloatArray | None = None
    mid: FloatArray | None = None
    if la is not None and ra is not None:
        asis = pos(ra) - pos(la)
        mid = (pos(la) + pos(ra)) / 2.0
    rear: FloatArray | None = None
    rear_name = ""
    if sac is not None:
        rear, rear_name = pos(sac), labels[sac]
    elif lp is not None and rp is not None:
        rear, rear_name = (pos(lp) + pos(rp)) / 2.0, f"{labels[lp]}/{labels[rp]} midpoint"
    # the vertical: the pelvis's median normal (right x forward) where it can be formed
    up, up_sign, up_text = 2, 1.0, "+z assumed vertical"
    if asis is not None and rear is not None and mid is not None:
        nrm = np.cross(asis, mid - rear, axis=0)
        med = np.nanmedian(nrm, axis=1) if np.isfinite(nrm).all(axis=0).any() else None
        if med is not None and np.isfinite(med).all() and np.abs(med).max() > 0:
            up = int(np.argmax(np.abs(med)))
            up_sign = 1.0 if med[up] > 0 else -1.0
            up_text = f"{'+' if up_sign > 0 else '-'}{'xyz'[up]} vertical (pelvis normal)"
    ia, ib = _PLANE[up]
    cands: list[tuple[FloatArray, str]] = []  # (forward (2, n), text), in priority order
    for left, right in ((la, ra), (lp, rp)):
        if left is not None and right is not None:
            lat = pos(right) - pos(left)
            # forward = up x right: in the (a, b) plane (-right_b, right_a)
            cands.append((np.stack((-lat[ib], lat[ia])) * up_sign,
                          f"{labels[left]}->{labels[right]} (lateral)"))
    if mid is not None and rear is not None:
        f = mid - rear
        cands.append((np.stack((f[ia], f[ib])), f"{rear_name}->ASIS midpoint"))
    if po is not None and pa is not None:
        f = pos(pa) - pos(po)
        cands.append((np.stack((f[ia], f[ib])), f"{labels[po]}->{labels[pa]} (segment)"))
    if not cands:
        return None
    counts = [int(np.isfinite(f).all(axis=0).sum()) for f, _ in cands]
    best = int(np.argmax(counts))  # the first of the most complete
    if counts[best] < 2:
        return None
    f, text = cands[best]
    heading = np.arctan2(f[1], f[0])
    if up_sign < 0:  # seen from above with the vertical downwards: the other sense
        heading = -heading
    return heading, f"{text}; {up_text}"
