"""Optional compiled fast path for the batch pre-processor's filters (numba, when installed).

The kernel is :meth:`kneectl.sensing.preprocess.Preprocessor.step`'s filter chain per sensor -
the raw filter (Equation 4, :func:`~kneectl.sensing.filters.eq4_step`), then three rounds of
{backward difference, derivative filter} - written once more for numba: the same expressions in
the same order (numba compiles without fast-math, so the bits are the streaming step's;
``tests/test_prm.py`` compares the two faces on real recordings, ``tests/test_filters.py`` this
kernel with the SciPy path). One pass over the frames per sensor with the chain's states in
locals, the binary formatting's codes formed in the same pass, then one for the sums of STA_BIN,
instead of four ``lfilter`` passes, three differences and the comparisons over whole arrays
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
    """The compiled kernel, or None when numba is not installed.

    ``x`` (n, 4) normalized pressures in; ``f``, ``d1``, ``d2``, ``d3`` (n, 4) the filtered
    pressures and their derivatives, ``codes`` (n, 4) the binary formatting's event codes
    (block 110: the FR/FRFST/FRSEC/FRTRD bits by ``zv``, STA_BIN by the sums of the first and
    second derivatives against ``zs1`` and ``zs2``, as
    :func:`~kneectl.sensing.preprocess.preprocess_batch` forms them) and ``sta`` (n,) out.
    """

    @jit
    def kernel(x: np.ndarray, b1: float, b2: float, a1: float, a2: float, db1: float,
               db2: float, da1: float, da2: float, fs: float, zv: np.ndarray, zs1: float,
               zs2: float, bits: np.ndarray, f: np.ndarray, d1: np.ndarray, d2: np.ndarray,
               d3: np.ndarray, codes: np.ndarray, sta: np.ndarray) -> None:  # pragma: no cover
        n, m = x.shape
        z0, z1, z2, z3 = zv[0], zv[1], zv[2], zv[3]
        c0, c1, c2, c3 = bits[0], bits[1], bits[2], bits[3]
        # one sensor at a time, its eleven states in locals (registers): about 3x faster than
        # the sensors interleaved over a state array; each sensor's operations are unchanged
        for j in range(m):
            s0 = x[0, j]  # the raw filter in steady state at the first frame
            s1 = x[0, j] * b2 - x[0, j] * a2
            s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = s10 = 0.0
            for k in range(n):
                v = x[k, j]
                y = s0 + 0.0 * v
                s0 = s1 + v * b1 - y * a1
                s1 = v * b2 - y * a2
                u = 0.0 * fs if k == 0 else (y - s2) * fs
                s2 = y
                y1 = s3 + 0.0 * u
                s3 = s4 + u * db1 - y1 * da1
                s4 = u * db2 - y1 * da2
                u = 0.0 * fs if k == 0 else (y1 - s5) * fs
                s5 = y1
                y2 = s6 + 0.0 * u
                s6 = s7 + u * db1 - y2 * da1
                s7 = u * db2 - y2 * da2
                u = 0.0 * fs if k == 0 else (y2 - s8) * fs
                s8 = y2
                y3 = s9 + 0.0 * u
                s9 = s10 + u * db1 - y3 * da1
                s10 = u * db2 - y3 * da2
                f[k, j] = y
                d1[k, j] = y1
                d2[k, j] = y2
                d3[k, j] = y3
                c = 0
                if y >= z0:
                    c += c0
                if y1 >= z1:
                    c += c1
                if y2 >= z2:
                    c += c2
                if y3 >= z3:
                    c += c3
                codes[k, j] = c
        for k in range(n):
            # the sums of _sums, in its order of operations
            still = True
            for r in range(2):
                q = d1 if r == 0 else d2
                lim = zs1 if r == 0 else zs2
                x0 = q[k, 0]
                x1 = q[k, 1]
                x2 = q[k, 2]
                x3 = q[k, 3]
                if (abs((x0 + x1) / 2.0) > lim or abs((x2 + x3) / 2.0) > lim
                        or abs((x0 + x2) / 2.0) > lim or abs((x1 + x3) / 2.0) > lim
                        or abs((x0 + x1 + x2 + x3) / 4.0) > lim):
                    still = False
            sta[k] = still
            if still:
                for j in range(m):
                    codes[k, j] += bits[4]

    return kernel
