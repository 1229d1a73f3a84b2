from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np
import pytest
from scipy import signal

from kneectl.sensing.filters import (
    SecondOrderFilter,
    eq4_filter,
    filter_batch,
    forward_shift,
    second_order_coefficients,
    steady_state,
)


@pytest.mark.parametrize(("fc", "zeta", "fs"), [(2.0, 0.68, 100.0), (3.0, 0.70, 100.0),
                                                (2.0, 0.68, 300.0), (3.0, 0.7, 1000.0),
                                                (10.0, 0.3, 250.0)])
def test_equation4_is_zoh_of_equation3(fc: float, zeta: float, fs: float) -> None:
    wn = 2 * np.pi * fc
    num, den, _ = signal.cont2discrete(([wn**2], [1, 2 * zeta * wn, wn**2]), 1 / fs,
                                       method="zoh")
    co = second_order_coefficients(fc, zeta, fs)
    np.testing.assert_allclose(np.ravel(num), co.b, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(den, co.a, rtol=1e-12)


def test_unit_dc_gain_and_step_response() -> None:
    co = second_order_coefficients(2.0, 0.68, 100.0)
    b, a = co
    assert sum(b) / sum(a) == pytest.approx(1.0, rel=1e-12)
    y = filter_batch(co, np.ones(300))
    assert y[0] == 0.0  # the z^-1 of Equation 4: one frame of pure delay
    assert y[-1] == pytest.approx(1.0, abs=1e-9)
    assert y.max() < 1.1  # zeta = 0.68: small overshoot


def test_streaming_equals_batch_bitwise() -> None:
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(size=2000))
    co = second_order_coefficients(3.0, 0.7, 300.0)
    f = SecondOrderFilter(co)
    f.reset(float(x[0]))
    stream = np.array([f.step(v) for v in x.tolist()])
    assert np.array_equal(stream, filter_batch(co, x, x0=float(x[0])))
    zi = np.array(steady_state(co, float(x[0])))
    y, zf = eq4_filter(co, x, zi)
    assert np.array_equal(y, stream)
    # the kernel's state chains: two blocks give the bits of one, and the final state agrees
    # with scipy's
    y1, z1 = eq4_filter(co, x[:777], zi)
    y2, z2 = eq4_filter(co, x[777:], z1)
    assert np.array_equal(np.concatenate((y1, y2)), stream) and np.array_equal(z2, zf)
    _, zf_scipy = signal.lfilter(co.b, co.a, x, zi=zi)
    assert np.array_equal(zf, zf_scipy)
    # rows filtered together (the kernel on arrays) give the bits of each row alone
    xx = np.stack((x, 2.0 * x[::-1]))
    yy, _ = eq4_filter(co, xx)
    assert np.array_equal(yy, signal.lfilter(co.b, co.a, xx, axis=-1))


def test_parameter_validation() -> None:
    with pytest.raises(ValueError):
        second_order_coefficients(2.0, 1.2, 100.0)
    with pytest.raises(ValueError):
        second_order_coefficients(60.0, 0.7, 100.0)


def test_forward_shift() -> None:
    y = np.arange(10.0)
    assert forward_shift(y, 3).tolist() == [3, 4, 5, 6, 7, 8, 9, 9, 9, 9]
    assert forward_shift(y, 0).tolist() == y.tolist()


def _bundled_normalized(n_frames: int) -> tuple[Any, float,
                                               list[tuple[float, float, float, float]]]:
    """The pre-processor's configuration, the bundled walk's rate (Hz) and its first
    ``n_frames`` frames normalized as the run calibrates them."""
    from kneectl.recognition.config import load_prm_config
    from kneectl.runtime.compose import Insoles, calibration_of
    from kneectl.sensing.calibration import normalize_pressures

    ins = Insoles(None)
    cal = calibration_of(ins)
    xs = [normalize_pressures(*map(float, r), cal.zero, cal.weight, ins.available)
          for r in np.asarray(ins.raw)[:n_frames]]
    return load_prm_config().preprocess, float(ins.rate_hz), xs


def test_preprocessor_filters_are_the_eq4_kernel_bitwise() -> None:
    """``Preprocessor.step`` writes the kernel ``eq4_step`` out (no call per filter); on real
    pressures (the bundled sample, normalized) its outputs are those of the chain of
    ``eq4_step`` calls, bit for bit (a signed zero and a steep step inserted)."""
    from kneectl.sensing.filters import eq4_step
    from kneectl.sensing.preprocess import Preprocessor

    cfg, fs, xs = _bundled_normalized(3000)
    xs.insert(5, (-0.0, 0.0, -0.0, 0.0))
    xs.insert(9, (5.0, -3.0, 7.0, 0.0))
    pre = Preprocessor(cfg, fs, xs[0])
    rc = second_order_coefficients(cfg.raw_filter.cutoff_hz, cfg.raw_filter.damping, fs)
    dc = second_order_coefficients(cfg.derivative_filter.cutoff_hz,
                                   cfg.derivative_filter.damping, fs)
    ref = [list(s) for s in pre._state]
    for k, x in enumerate(xs):
        feat = pre.step(x)
        for j in range(4):
            s = ref[j]
            y, s[0], s[1] = eq4_step(x[j], s[0], s[1], rc.b[1], rc.b[2], rc.a[1], rc.a[2])
            ys = [y]
            for lvl in range(3):
                u = 0.0 * fs if k == 0 else (ys[-1] - s[2 + 3 * lvl]) * fs
                s[2 + 3 * lvl] = ys[-1]
                yn, s[3 + 3 * lvl], s[4 + 3 * lvl] = eq4_step(u, s[3 + 3 * lvl], s[4 + 3 * lvl],
                                                              dc.b[1], dc.b[2], dc.a[1], dc.a[2])
                ys.append(yn)
            got = (feat.f[j], feat.d1[j], feat.d2[j], feat.d3[j])
            assert np.array(got).tobytes() == np.array(ys).tobytes(), (k, j)
        assert pre._state == ref


def test_compiled_filter_chain_is_the_streaming_step_bitwise() -> None:
    """The batch pre-processor's compiled filter chain (numba) gives the bits of the SciPy /
    NumPy path and of ``Preprocessor.step`` on real pressures (the bundled sample,
    normalized, with a signed zero, a steep step and a NaN-free run of zeros inserted)."""
    pytest.importorskip("numba", reason="numba (the compiled kernels) is not installed")
    from kneectl.sensing._fastpath import chain_kernel
    from kneectl.sensing.preprocess import Preprocessor, preprocess_batch

    assert chain_kernel() is not None
    cfg, fs, xs = _bundled_normalized(4000)
    xs[5:5] = [(-0.0, 0.0, -0.0, 0.0)]
    xs[9:9] = [(5.0, -3.0, 7.0, 0.0)] + [(0.0, 0.0, 0.0, 0.0)] * 20
    x = np.asarray(xs, dtype=np.float64)
    fast = preprocess_batch(cfg, fs, x, compiled=True)
    slow = preprocess_batch(cfg, fs, x, compiled=False)
    for name in fast._fields:
        assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
    pre = Preprocessor(cfg, fs, xs[0])
    for k, row in enumerate(xs):
        feat = pre.step(row)
        got = np.array([feat.f, feat.d1, feat.d2, feat.d3])
        want = np.array([fast.f[k], fast.d1[k], fast.d2[k], fast.d3[k]])
        assert got.tobytes() == want.tobytes(), k
    one = preprocess_batch(cfg, fs, x[:1], compiled=True)  # a single frame
    assert one.f.tobytes() == preprocess_batch(cfg, fs, x[:1], compiled=False).f.tobytes()


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_filter_paths_agree_after_a_non_finite_first_frame() -> None:
    """Red-team: the lfilter path's first difference was NaN after a non-finite first frame,
    the compiled path's and the streaming step's 0."""
    from kneectl.recognition.config import load_prm_config
    from kneectl.sensing.preprocess import Preprocessor, preprocess_batch

    cfg = load_prm_config().preprocess
    x = np.full((50, 4), 0.3)
    x[0] = (np.inf, np.nan, -np.inf, 0.3)
    slow = preprocess_batch(cfg, 100.0, x, compiled=False)
    assert slow.d1[0].tolist() == [0.0, 0.0, 0.0, 0.0]
    pre = Preprocessor(cfg, 100.0, tuple(x[0]))
    feat = pre.step(tuple(x[0]))
    assert np.array(feat.d1).tobytes() == slow.d1[0].tobytes()
    if importlib.util.find_spec("numba") is not None:
        fast = preprocess_batch(cfg, 100.0, x, compiled=True)
        for name in fast._fields:
            assert np.asarray(getattr(fast, name)).tobytes() == \
                np.asarray(getattr(slow, name)).tobytes(), name
