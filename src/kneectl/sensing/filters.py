"""The PRM's 2nd-order low-pass filter, exactly as the patent's Equations 3-4.

Equation 3 (Laplace form)::

    H(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2)

Equation 4 (recursive form, sampling period T_e)::

    y(k) = b2 x(k-1) + b3 x(k-2) - a2 y(k-1) - a3 y(k-2)
    a2 = -2 alpha beta          a3 = alpha^2
    b2 = 1 - alpha (beta + zeta wn delta / wd)
    b3 = alpha^2 + alpha (zeta wn delta / wd - beta)
    alpha = exp(-zeta wn T_e)   beta = cos(wd T_e)   delta = sin(wd T_e)

This is the zero-order-hold (step-invariant) discretisation of Equation 3; ``tests`` check it
against ``scipy.signal.cont2discrete(..., method="zoh")``. The OCR'd patent writes the frequency
inside cos/sin as "omega_r" and defines omega_r through wn = omega_r / sqrt(1 - 2 zeta^2) (the
resonance frequency). The ZOH identity only holds with the *damped* frequency
wd = wn sqrt(1 - zeta^2), which is what is used here (see ``docs/patent-reading.md``).

Table 8 gives a "cut-off frequency" F_c (Hz) and a damping factor; we take wn = 2 pi F_c. For
the damping factors of Table 8 (0.68-0.70) the -3 dB frequency of Equation 3 is within 4 % of wn.

Forward shifting (Table 8: 7 frames for raw signals, 3 for derivatives) compensates the filter's
lag. Offline it means reading the filtered signal N frames ahead (``y_aligned[k] = y[k + N]``);
online no future sample exists, so the run-time PRM applies no shift and its states lag by the
filter delay. :func:`forward_shift` provides the offline alignment for plots and analysis; the
streaming and batch recognizers both run unshifted, so they agree exactly.
"""

from __future__ import annotations

import math
from typing import NamedTuple, TypeVar

import numpy as np
from pydantic import Field

from kneectl._config import StrictModel
from kneectl.errors import ConfigError
from kneectl.sensing.recording import FloatArray

# a float (one filter) or an array (filters stepped together): the kernel is elementwise
_V = TypeVar("_V", float, FloatArray)


class FilterParams(StrictModel):
    """One row of the patent's Table 8."""

    cutoff_hz: float = Field(gt=0.0)
    damping: float = Field(gt=0.0, lt=1.0)
    forward_shift_frames: int = Field(default=0, ge=0, le=100)


class FilterCoefficients(NamedTuple):
    """Equation 4 coefficients, scipy ``(b, a)`` convention: b = (0, b2, b3), a = (1, a2, a3)."""

    b: tuple[float, float, float]
    a: tuple[float, float, float]


def filter_coefficients(params: FilterParams, sampling_rate_hz: float,
                        field: str) -> FilterCoefficients:
    """:func:`second_order_coefficients` of a configured filter; a cut-off the recording's
    rate cannot carry is a configuration error naming ``field`` (e.g.
    ``preprocess.raw_filter.cutoff_hz``)."""
    try:
        return second_order_coefficients(params.cutoff_hz, params.damping, sampling_rate_hz)
    except ValueError as e:
        raise ConfigError(f"PRM configuration (prm.toml or --config): field '{field}': {e} "
                          f"at this recording's {sampling_rate_hz:g} Hz") from None


def second_order_coefficients(cutoff_hz: float, damping: float,
                              sampling_rate_hz: float) -> FilterCoefficients:
    """Equation 4 coefficients for Equation 3 with wn = 2 pi ``cutoff_hz`` and 0 < zeta < 1."""
    if not 0.0 < damping < 1.0:
        raise ValueError(f"damping factor must be in (0, 1), got {damping}")
    if not 0.0 < cutoff_hz < sampling_rate_hz / 2:
        raise ValueError(f"cut-off {cutoff_hz} Hz must be in (0, Nyquist={sampling_rate_hz / 2})")
    te = 1.0 / sampling_rate_hz
    wn = 2.0 * math.pi * cutoff_hz
    wd = wn * math.sqrt(1.0 - damping * damping)
    alpha = math.exp(-damping * wn * te)
    beta = math.cos(wd * te)
    delta = math.sin(wd * te)
    ratio = damping * wn * delta / wd
    a2 = -2.0 * alpha * beta
    a3 = alpha * alpha
    b2 = 1.0 - alpha * (beta + ratio)
    b3 = alpha * alpha + alpha * (ratio - beta)
    return FilterCoefficients((0.0, b2, b3), (1.0, a2, a3))


def eq4_step(x: _V, z0: _V, z1: _V, b1: float, b2: float, a1: float,
             a2: float) -> tuple[_V, _V, _V]:
    """One sample of Equation 4: the kernel every face of the filter runs.

    Transposed direct form II with the explicit state ``(z0, z1)``: returns ``(y, z0', z1')``.
    ``x``, ``z0`` and ``z1`` are floats (one filter, the streaming step) or arrays of one shape
    (many independent filters stepped together, e.g. every row of a batch at one time step); the
    operations are elementwise, so both give the same bits. The order of the operations is the
    one of ``scipy.signal.lfilter`` (``y = b0 x + z0`` with ``b0 = 0``), which makes
    :func:`filter_batch`'s compiled fast path bit-identical to it.
    """
    y = z0 + 0.0 * x
    return y, z1 + x * b1 - y * a1, x * b2 - y * a2


def steady_state(coefficients: FilterCoefficients, x0: _V) -> tuple[_V, _V]:
    """State ``(z0, z1)`` of :func:`eq4_step` for a steady output ``x0`` (unit DC gain)."""
    _, b1, b2 = coefficients.b
    _, a1, a2 = coefficients.a
    return initial_state(b2, a2, x0)


def initial_state(b2: float, a2: float, x0: _V) -> tuple[_V, _V]:
    """Transposed-DF-II state for steady output ``x0`` (unit DC gain)."""
    return x0, x0 * b2 - x0 * a2


def eq4_filter(coefficients: FilterCoefficients, x: FloatArray,
               zi: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Equation 4 along the last axis of ``x`` from the state ``zi``: ``(y, zf)``.

    The ``scipy.signal.lfilter(b, a, x, zi=zi) -> (y, zf)`` of this filter, written as a loop of
    :func:`eq4_step` over time (vectorised over the leading axes). ``zi`` has shape
    ``x.shape[:-1] + (2,)`` (``None``: zero state); ``zf`` is the state after the last sample,
    so calls can be chained (block by block, or sample by sample) with the same result.
    """
    xs = np.ascontiguousarray(x, dtype=np.float64)
    _, b1, b2 = coefficients.b
    _, a1, a2 = coefficients.a
    if zi is None:
        z0 = np.zeros(xs.shape[:-1])
        z1 = np.zeros(xs.shape[:-1])
    else:
        zs = np.asarray(zi, dtype=np.float64)
        z0 = zs[..., 0].copy()
        z1 = zs[..., 1].copy()
    y = np.empty_like(xs)
    for k in range(xs.shape[-1]):
        y[..., k], z0, z1 = eq4_step(xs[..., k], z0, z1, b1, b2, a1, a2)
    return y, np.stack((z0, z1), axis=-1)


class SecondOrderFilter:
    """Streaming form of Equation 4: :func:`eq4_step` on a state held between calls.

    Parameters
    ----------
    coefficients : FilterCoefficients
    """

    __slots__ = ("_b1", "_b2", "_a1", "_a2", "_z0", "_z1", "_co")

    def __init__(self, coefficients: FilterCoefficients) -> None:
        self._co = coefficients
        _, self._b1, self._b2 = coefficients.b
        _, self._a1, self._a2 = coefficients.a
        self.reset()

    def reset(self, x0: float | None = None) -> None:
        """Clear the state; with ``x0`` start in steady state at that input."""
        self._z0, self._z1 = (0.0, 0.0) if x0 is None else steady_state(self._co, x0)

    def step(self, x: float) -> float:
        y, self._z0, self._z1 = eq4_step(x, self._z0, self._z1, self._b1, self._b2, self._a1,
                                         self._a2)
        return y


def filter_batch(coefficients: FilterCoefficients, x: FloatArray,
                 x0: float | FloatArray | None = None) -> FloatArray:
    """Equation 4 over a whole array (any leading shape, filtering the last axis).

    ``x0`` starts the rows in steady state at that value - one value for all rows or one per
    row (``None``: zero state).

    Notes
    -----
    A fast path: with SciPy installed this is ``scipy.signal.lfilter``, bit-identical to the
    kernel :func:`eq4_step` (same operations in the same order; ``tests/test_filters.py``
    checks it) and more than two orders of magnitude faster than the kernel's loop
    (:func:`eq4_filter`, which runs without SciPy): ~230 M against ~0.5 M samples/s in
    ``bench/bench_prm.py``. The batch PRM filters 16 signals per frame
    and is benchmarked at > 2 M frames/s (``bench/bench_prm.py``), which only a compiled loop
    reaches.
    """
    b, a = coefficients
    xs = np.ascontiguousarray(x, dtype=np.float64)
    zi = None
    if x0 is not None:
        v = np.broadcast_to(np.asarray(x0, dtype=np.float64), xs.shape[:-1])
        zi = np.stack(steady_state(coefficients, v), axis=-1)
    try:
        from scipy.signal import lfilter
    except ImportError:  # pragma: no cover - exercised in tests by forcing the fallback
        return eq4_filter(coefficients, xs, zi)[0]
    if zi is None:
        return np.asarray(lfilter(b, a, xs, axis=-1), dtype=np.float64)
    y, _ = lfilter(b, a, xs, axis=-1, zi=zi)
    return np.asarray(y, dtype=np.float64)


def forward_shift(y: FloatArray, frames: int) -> FloatArray:
    """Offline forward shifting: ``out[k] = y[k + frames]``, the last value held at the end."""
    if frames <= 0:
        return y.copy()
    out = np.empty_like(y)
    out[..., :-frames] = y[..., frames:]
    out[..., -frames:] = y[..., -1:]
    return out
