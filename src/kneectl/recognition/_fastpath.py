"""Optional compiled fast path for the batch contact detector (numba, when installed).

The kernel is the streaming :class:`~kneectl.recognition.gait_events.ContactDetector` loop
written once more for numba: the same comparisons and the same floating-point operations in the
same order (numba compiles without fast-math, so results are bit-identical; tests compare it
with the streaming form on real recordings). It exists because it is measurably needed: the
batch PRM runs four detectors per frame at about 2 M frames/s; this kernel runs at ~140 M
samples/s, the streaming step in a Python loop at 2-4 M samples/s (``bench/bench_prm.py``).
It is used only by the batch face; without numba
:func:`~kneectl.recognition.gait_events.detect_contacts` runs the streaming step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from kneectl._compiled import lazy_kernel


@lazy_kernel
def contact_kernel(jit: Callable[[Any], Any]) -> Callable[..., Any]:
    """The compiled kernel, or None when numba is not installed."""

    @jit
    def kernel(s: np.ndarray, eq6: bool, rise: float, fall: float, min_range: float,
               min_swing: int, min_contact: int, lag: int, slope: float, thr6: float,
               zero6: float, contact_level: float, initial_range: float, rate: float,
               rate_window: int, relax: int, rates: np.ndarray,
               rises: np.ndarray, falls: np.ndarray) -> tuple[int, int]:  # pragma: no cover
        n = s.shape[0]
        nr = 0
        nf = 0
        if n == 0:
            return nr, nf
        in_contact = s[0] >= contact_level
        run_min = s[0]
        run_max = s[0]
        prev = s[0]
        ref_low = 0.0
        ref_high = initial_range
        rng = initial_range
        frames = 0
        thr_slope = slope * rng
        thr_rate = thr_slope
        peak = 0.0
        n_rates = 0
        rate_pos = 0
        n_hist = rates.shape[0]
        for k in range(1, n):
            v = s[k]
            frames += 1
            s_lag = s[k - lag] if k - lag >= 0 else s[0]
            event = 0
            if eq6:
                if not in_contact:
                    if frames >= min_swing and v - prev > thr6:
                        event = 1
                elif frames >= min_contact and v < zero6:
                    event = -1
            elif not in_contact:
                if v < run_min:
                    run_min = v
                thr = thr_rate if frames < relax else thr_slope
                if frames >= min_swing and v >= run_min + rise * rng and v - s_lag >= thr:
                    event = 1
            else:
                if v > run_max:
                    run_max = v
                if frames < rate_window and v - s_lag > peak:
                    peak = v - s_lag
                r2 = run_max - ref_low
                if r2 < min_range:
                    r2 = min_range
                r = rng if rng < r2 else r2
                if frames >= min_contact and v <= run_max - fall * r:
                    event = -1
            prev = v
            if event == 1:
                ref_low = run_min
                rng = ref_high - ref_low
                if rng < min_range:
                    rng = min_range
                in_contact = True
                frames = 0
                run_max = v
                peak = v - s_lag
                rises[nr] = k
                nr += 1
            elif event == -1:
                ref_high = run_max
                rng = ref_high - ref_low
                if rng < min_range:
                    rng = min_range
                in_contact = False
                frames = 0
                run_min = v
                if not eq6:
                    rates[rate_pos] = peak
                    rate_pos = (rate_pos + 1) % n_hist
                    if n_rates < n_hist:
                        n_rates += 1
                    m = rates[0]
                    for i in range(1, n_rates):
                        if rates[i] < m:
                            m = rates[i]
                    loading = m
                else:
                    loading = 0.0
                thr_slope = slope * rng
                r3 = rate * loading
                thr_rate = r3 if r3 > thr_slope else thr_slope
                falls[nf] = k
                nf += 1
        return nr, nf

    return kernel


@lazy_kernel
def portion_kernel(jit: Callable[[Any], Any]) -> Callable[..., Any]:
    """The portion state machine (:meth:`~kneectl.recognition.portion.PortionStateMachine.
    step`) over an array of event masks, compiled; None when numba is not installed.

    The rules of each source portion ``p`` are rows ``first[p]:first[p + 1]`` of ``pos``,
    ``neg``, ``min_frames`` and ``target``, in the order :meth:`step` tries them. Integer
    logic only, so equal to the step by construction; ``tests/test_prm.py`` checks it.
    """

    @jit
    def kernel(masks: np.ndarray, first: np.ndarray, pos: np.ndarray, neg: np.ndarray,
               min_frames: np.ndarray, target: np.ndarray, initial: int,
               out: np.ndarray) -> None:  # pragma: no cover
        portion = initial
        frames = 0
        for k in range(masks.shape[0]):
            m = masks[k]
            frames += 1
            for i in range(first[portion], first[portion + 1]):
                if m & pos[i] == pos[i] and m & neg[i] == 0 and frames >= min_frames[i]:
                    portion = target[i]
                    frames = 0
                    break
            out[k] = portion

    return kernel


@lazy_kernel
def hold_kernel(jit: Callable[[Any], Any]) -> Callable[..., Any]:
    """``out[k] = values[i]`` for the last ``frames[i] <= k`` (of equal frames the last), ``out``
    left as it is before the first (the caller's fill): the batch PRM's values decided at an
    event and held until the next (``recognition/prm/batch.py`` ``_held``, whose NumPy form is
    the reference). Copies only, so equal by construction."""

    @jit
    def kernel(frames: np.ndarray, values: np.ndarray,
               out: np.ndarray) -> None:  # pragma: no cover
        n = out.shape[0]
        m = frames.shape[0]
        i = 0
        while i < m and frames[i] < n:
            while i + 1 < m and frames[i + 1] == frames[i]:
                i += 1
            end = frames[i + 1] if i + 1 < m and frames[i + 1] < n else n
            v = values[i]
            for k in range(frames[i], end):
                out[k] = v
            i += 1

    return kernel
