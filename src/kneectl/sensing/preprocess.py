"""Pre-processing of the four localized pressures (patent FIG. 15, blocks 104-118).

Per frame: normalized pressures (block 106) -> 2nd-order filter (block 112, Table 8 "raw")
-> three rounds of {first difference (block 110) -> filter (block 112, Table 8 "derivative")}
giving the filtered 1st, 2nd and 3rd derivatives -> binary formatting (block 114, Tables 3, 5)
-> complementary signals sum_a..sum_e (Table 4) and STA_BIN (Table 5).

Derivatives are backward differences scaled to per-second units: ``d[k] = (y[k] - y[k-1]) fs``,
with ``d[0] = 0``. Because differencing and filtering are linear, the derivatives of sum_y are the
same linear combinations of the sensors' filtered derivatives (Table 4), so STA_BIN needs no
extra filters.

STA_BIN reading (Table 5 is garbled in the OCR): STA_BIN = 1 when, for every complementary signal
y in a..e, |d sum_y/dt| <= ZV_SUMfst and |d^2 sum_y/dt^2| <= ZV_SUMsec; 0 otherwise.

Binary event codes per sensor (bit i set = event true)::

    bit 0 FR_BIN     f_rx >= ZV_FR
    bit 1 FRfst_BIN  df/dt >= ZV_FRfst
    bit 2 FRsec_BIN  d2f/dt2 >= ZV_FRsec
    bit 3 FRtrd_BIN  d3f/dt3 >= ZV_FRtrd
    bit 4 STA_BIN    (shared by the four sensors)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from kneectl._config import StrictModel
from kneectl.sensing._fastpath import chain_kernel
from kneectl.sensing.filters import (
    FilterCoefficients,
    FilterParams,
    filter_batch,
    filter_coefficients,
    initial_state,
)
from kneectl.sensing.recording import FloatArray

FR_BIN, FRFST_BIN, FRSEC_BIN, FRTRD_BIN, STA_BIN = 1, 2, 4, 8, 16

# Table 4: sum_a..sum_e as weights on (f_r1, f_r2, f_r3, f_r4).
SUM_WEIGHTS = (
    (0.5, 0.5, 0.0, 0.0),      # sum_a left foot
    (0.0, 0.0, 0.5, 0.5),      # sum_b right foot
    (0.5, 0.0, 0.5, 0.0),      # sum_c both calcaneus
    (0.0, 0.5, 0.0, 0.5),      # sum_d both MP
    (0.25, 0.25, 0.25, 0.25),  # sum_e both feet
)


class Thresholds(StrictModel):
    """Table 3 thresholds, in normalized units (fraction of the standing total) per s^n."""

    zv_fr: float
    zv_fr_fst: float
    zv_fr_sec: float
    zv_fr_trd: float
    zv_sum_fst: float
    zv_sum_sec: float


class PreprocessConfig(StrictModel):
    """Filter parameters (Table 8) and thresholds (Table 3)."""

    raw_filter: FilterParams
    derivative_filter: FilterParams
    thresholds: Thresholds


class Features(NamedTuple):
    """Pre-processed signals of one frame (normalized units: fraction of standing total)."""

    f: Sequence[float]
    d1: Sequence[float]
    d2: Sequence[float]
    d3: Sequence[float]
    codes: Sequence[int]
    sta_bin: bool


class BatchFeatures(NamedTuple):
    """:class:`Features` over a whole recording; arrays of shape (n, 4) or (n,)."""

    f: FloatArray
    d1: FloatArray
    d2: FloatArray
    d3: FloatArray
    codes: np.ndarray
    sta_bin: np.ndarray


# ``Features(...)`` without the NamedTuple's Python-level ``__new__`` (one frame less per step)
_new_tuple = tuple.__new__


def _sums(x0: float, x1: float, x2: float, x3: float) -> tuple[float, ...]:
    # Written out (not a loop over SUM_WEIGHTS) so streaming and batch use identical arithmetic.
    return ((x0 + x1) / 2.0, (x2 + x3) / 2.0, (x0 + x2) / 2.0, (x1 + x3) / 2.0,
            (x0 + x1 + x2 + x3) / 4.0)


class Preprocessor:
    """Streaming pre-processor: one frame of normalized pressures in, :class:`Features` out.

    The 16 filters (4 raw + 3 x 4 derivative) are the kernel
    :func:`~kneectl.sensing.filters.eq4_step` on flat state lists (the same kernel as the batch
    form's, so the same bits), written out in :meth:`step` (the per-frame control path; a test
    ties the two, bit for bit).

    Parameters
    ----------
    config : PreprocessConfig
    sampling_rate_hz : float
    initial : tuple of 4 float, optional
        First normalized frame, to start the raw filters in steady state (no start-up transient).
    """

    def __init__(self, config: PreprocessConfig, sampling_rate_hz: float,
                 initial: tuple[float, float, float, float] | None = None) -> None:
        self.config = config
        self.fs = float(sampling_rate_hz)
        rc = filter_coefficients(config.raw_filter, self.fs, "preprocess.raw_filter.cutoff_hz")
        dc = filter_coefficients(config.derivative_filter, self.fs,
                                 "preprocess.derivative_filter.cutoff_hz")
        self._rc = (rc.b[1], rc.b[2], rc.a[1], rc.a[2])
        self._dc = (dc.b[1], dc.b[2], dc.a[1], dc.a[2])
        th = config.thresholds
        self._zv = (th.zv_fr, th.zv_fr_fst, th.zv_fr_sec, th.zv_fr_trd)
        self._zv_sum = (th.zv_sum_fst, th.zv_sum_sec)
        self.reset(initial)

    def reset(self, initial: tuple[float, float, float, float] | None = None) -> None:
        b1, b2, a1, a2 = self._rc
        # per sensor, one flat state list: the raw filter's (z0, z1) (steady state at the first
        # frame when given), then per derivative level the differentiator's previous input and
        # the derivative filter's (z0, z1)
        self._state = [[0.0] * 11 for _ in range(4)]
        if initial is not None:
            for j in range(4):
                self._state[j][0], self._state[j][1] = initial_state(b2, a2, initial[j])
        self._first = True

    def step(self, x: tuple[float, float, float, float]) -> Features:
        fs = self.fs
        b1, b2, a1, a2 = self._rc
        db1, db2, da1, da2 = self._dc
        zf, z1, z2, z3 = self._zv
        first = self._first
        self._first = False
        f = [0.0, 0.0, 0.0, 0.0]
        d1 = [0.0, 0.0, 0.0, 0.0]
        d2 = [0.0, 0.0, 0.0, 0.0]
        d3 = [0.0, 0.0, 0.0, 0.0]
        codes = [0, 0, 0, 0]
        # sensor by sensor: raw filter, then three rounds of {backward difference, filter}
        # (the first frame's differences are 0). The filters are the kernel eq4_step written
        # out, expression for expression (``y = z0 + 0.0 * x; z0' = z1 + x * b1 - y * a1;
        # z1' = x * b2 - y * a2``): 16 calls less per frame on the control path, the same bits
        # (tests/test_filters.py ties it to eq4_step, tests/test_prm.py to the batch face)
        for j in range(4):
            s = self._state[j]
            v = x[j]
            y = s[0] + 0.0 * v
            s[0] = s[1] + v * b1 - y * a1
            s[1] = v * b2 - y * a2
            u = 0.0 * fs if first else (y - s[2]) * fs
            s[2] = y
            y1 = s[3] + 0.0 * u
            s[3] = s[4] + u * db1 - y1 * da1
            s[4] = u * db2 - y1 * da2
            u = 0.0 * fs if first else (y1 - s[5]) * fs
            s[5] = y1
            y2 = s[6] + 0.0 * u
            s[6] = s[7] + u * db1 - y2 * da1
            s[7] = u * db2 - y2 * da2
            u = 0.0 * fs if first else (y2 - s[8]) * fs
            s[8] = y2
            y3 = s[9] + 0.0 * u
            s[9] = s[10] + u * db1 - y3 * da1
            s[10] = u * db2 - y3 * da2
            f[j] = y
            d1[j] = y1
            d2[j] = y2
            d3[j] = y3
            c = 0
            if y >= zf:
                c = FR_BIN
            if y1 >= z1:
                c |= FRFST_BIN
            if y2 >= z2:
                c |= FRSEC_BIN
            if y3 >= z3:
                c |= FRTRD_BIN
            codes[j] = c
        zs1, zs2 = self._zv_sum
        sta = True
        for v in _sums(d1[0], d1[1], d1[2], d1[3]):
            if abs(v) > zs1:
                sta = False
                break
        if sta:
            for v in _sums(d2[0], d2[1], d2[2], d2[3]):
                if abs(v) > zs2:
                    sta = False
                    break
        if sta:
            codes[0] |= STA_BIN
            codes[1] |= STA_BIN
            codes[2] |= STA_BIN
            codes[3] |= STA_BIN
        return _new_tuple(Features, (f, d1, d2, d3, codes, sta))


def _diff(y: FloatArray, fs: float) -> FloatArray:
    """The backward difference times ``fs`` along the last axis, the first one 0 (the
    streaming step's, also after a non-finite sample)."""
    out = np.empty_like(y, dtype=np.float64)
    out[..., 1:] = (y[..., 1:] - y[..., :-1]) * fs
    out[..., :1] = 0.0 * fs
    return out


def filter_chain(rc: FilterCoefficients, dc: FilterCoefficients, fs: float, xt: FloatArray,
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:class:`Preprocessor`'s filters over rows of samples ``xt`` (m, n), in NumPy/SciPy: the
    raw filter ``rc`` (each row in steady state at its first sample), then three rounds of
    {backward difference times ``fs``, derivative filter ``dc``}: ``(f, d1, d2, d3)``, each
    (m, n). The compiled kernel (:mod:`kneectl.sensing._fastpath`) gives the same bits."""
    f = filter_batch(rc, xt, x0=xt[:, 0])  # each row starts in steady state at its first frame
    d1 = filter_batch(dc, _diff(f, fs))
    d2 = filter_batch(dc, _diff(d1, fs))
    d3 = filter_batch(dc, _diff(d2, fs))
    return f, d1, d2, d3


def preprocess_batch(config: PreprocessConfig, sampling_rate_hz: float,
                     x: FloatArray, compiled: bool = True) -> BatchFeatures:
    """The same algorithm as :class:`Preprocessor` over an (n, 4) array of normalized pressures.

    The raw filters start in steady state at the first frame, as the streaming form does.
    ``compiled``: the filters and the binary formatting by the compiled kernel when numba is
    installed (:func:`~kneectl.sensing._fastpath.chain_kernel`, one pass over the frames),
    else :func:`filter_chain` and array comparisons; the same bits either way.
    """
    fs = float(sampling_rate_hz)
    rc = filter_coefficients(config.raw_filter, fs, "preprocess.raw_filter.cutoff_hz")
    dc = filter_coefficients(config.derivative_filter, fs,
                             "preprocess.derivative_filter.cutoff_hz")
    th = config.thresholds
    if x.ndim != 2 or x.shape[1] != 4:  # the compiled kernel writes four columns
        raise ValueError(f"preprocess_batch: need an (n, 4) array, got shape {x.shape}")
    n = x.shape[0]
    if n == 0:  # no samples: no features (and no first sample to start from)
        e = np.empty((0, 4))
        return BatchFeatures(e, e.copy(), e.copy(), e.copy(), np.empty((0, 4), dtype=np.int64),
                             np.empty(0, dtype=bool))
    kernel = chain_kernel() if compiled else None
    if kernel is not None:
        xc = np.ascontiguousarray(x, dtype=np.float64)
        f, d1, d2, d3 = (np.empty((n, 4)) for _ in range(4))
        codes = np.empty((n, 4), dtype=np.int64)
        sta = np.empty(n, dtype=bool)
        kernel(xc, rc.b[1], rc.b[2], rc.a[1], rc.a[2], dc.b[1], dc.b[2], dc.a[1], dc.a[2], fs,
               np.array([th.zv_fr, th.zv_fr_fst, th.zv_fr_sec, th.zv_fr_trd]),
               float(th.zv_sum_fst), float(th.zv_sum_sec),
               np.array([FR_BIN, FRFST_BIN, FRSEC_BIN, FRTRD_BIN, STA_BIN], dtype=np.int64),
               f, d1, d2, d3, codes, sta)
        return BatchFeatures(f, d1, d2, d3, codes, sta)
    xt = np.ascontiguousarray(x.T, dtype=np.float64)
    ft, d1t, d2t, d3t = filter_chain(rc, dc, fs, xt)
    s1 = _sums(d1t[0], d1t[1], d1t[2], d1t[3])
    s2 = _sums(d2t[0], d2t[1], d2t[2], d2t[3])
    sta = np.ones(n, dtype=bool)
    for v in s1:
        sta &= ~(np.abs(v) > th.zv_sum_fst)
    for v in s2:
        sta &= ~(np.abs(v) > th.zv_sum_sec)
    codes = ((ft >= th.zv_fr) * FR_BIN + (d1t >= th.zv_fr_fst) * FRFST_BIN
             + (d2t >= th.zv_fr_sec) * FRSEC_BIN + (d3t >= th.zv_fr_trd) * FRTRD_BIN
             + sta[None, :] * STA_BIN).astype(np.int64)
    return BatchFeatures(ft.T.copy(), d1t.T.copy(), d2t.T.copy(), d3t.T.copy(), codes.T.copy(),
                         sta)
