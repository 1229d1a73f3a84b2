"""Optional compiled fast path for the batch pre-processor's filters (numba, when installed).

The kernel is :meth:`kneectl.sensing.preprocess.Preprocessor.step`'s filter chain per sensor -
the raw filter (Equation 4, :func:`~kneectl.sensing.filters.eq4_step`), then three rounds of
{backward difference, derivative filter} - written once more for numba: the same expressions in
the same order (numba compiles without fast-math, so the bits are the streaming step's;
``tests/test_prm.py`` compares the two faces on real recordings, ``tests/test_filters.py`` this
kernel with the SciPy path). One pass over the frames with the four sensors' chains
interleaved, instead of four ``lfilter`` passes and three differences over whole arrays
(``bench/bench_prm.py`` prints both). Without numba
:func:`~kneectl.sensing.preprocess.preprocess_batch` filters with ``lfilter`` (or the kernel's
loop in NumPy).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from kneectl._compiled import lazy_kernel


@lazy_kernel
def chain_kernel(jit: Callable[[Any], Any]) -> Callable[..., Any]:
    """The compiled kernel, or None when numba is not installed."""

    @jit
    def kernel(x: np.ndarray, b1: float, b2: float, a1: float, a2: float, db1: float,
               db2: float, da1: float, da2: float, fs: float, f: np.ndarray, d1: np.ndarray,
               d2: np.ndarray, d3: np.ndarray) -> None:  # pragma: no cover
        m, n = x.shape
        s = np.zeros((11, m))
        for j in range(m):  # the raw filters in steady state at the first frame
            s[0, j] = x[j, 0]
            s[1, j] = x[j, 0] * b2 - x[j, 0] * a2
        for k in range(n):
            for j in range(m):
                v = x[j, k]
                y = s[0, j] + 0.0 * v
                s[0, j] = s[1, j] + v * b1 - y * a1
                s[1, j] = v * b2 - y * a2
                u = 0.0 * fs if k == 0 else (y - s[2, j]) * fs
                s[2, j] = y
                y1 = s[3, j] + 0.0 * u
                s[3, j] = s[4, j] + u * db1 - y1 * da1
                s[4, j] = u * db2 - y1 * da2
                u = 0.0 * fs if k == 0 else (y1 - s[5, j]) * fs
                s[5, j] = y1
                y2 = s[6, j] + 0.0 * u
                s[6, j] = s[7, j] + u * db1 - y2 * da1
                s[7, j] = u * db2 - y2 * da2
                u = 0.0 * fs if k == 0 else (y2 - s[8, j]) * fs
                s[8, j] = y2
                y3 = s[9, j] + 0.0 * u
                s[9, j] = s[10, j] + u * db1 - y3 * da1
                s[10, j] = u * db2 - y3 * da2
                f[j, k] = y
                d1[j, k] = y1
                d2[j, k] = y2
                d3[j, k] = y3

    return kernel
