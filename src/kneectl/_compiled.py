"""Optional numba kernels, compiled on first use: :func:`lazy_kernel`.

A kernel module writes its loop once more for numba beside the pure-Python reference (the
streaming step), with the same operations in the same order: numba compiles without fast-math,
so the bits are the reference's, which tests check on real recordings. Without numba the
getter returns None and the caller runs the reference (or NumPy/SciPy).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


def lazy_kernel(build: Callable[[Callable[[Any], Any]], Any]
                ) -> Callable[[], Callable[..., Any] | None]:
    """A getter for the kernel ``build(jit)`` makes (``jit``: ``numba.njit(cache=True,
    nogil=True)``), built at the first call; None when numba is not installed."""

    @functools.cache
    def get() -> Callable[..., Any] | None:
        try:
            from numba import njit
        except ImportError:
            return None
        return build(njit(cache=True, nogil=True))

    functools.update_wrapper(get, build)
    return get
