"""The pelvis's turning rate from markers (``gyro_yaw_pelvis``, rad/s, + = counter-clockwise seen
from above): a known rotation gives its rate, whatever the lab's axes, the marker names or the
gaps (issue 20, item 2)."""

from __future__ import annotations

import numpy as np
import pytest

from kneectl.sensing.c3d import pelvis_markers
from kneectl.sensing.pelvis import MAX_GAP_S, yaw_rate_rad_s
from kneectl.sensing.pelvis import pelvis_heading_rad as _heading
from tests.conftest import FIXTURES

FS = 100.0


def pelvis_heading_rad(points: np.ndarray, labels: list[str]) -> tuple[np.ndarray, str] | None:
    return _heading(points, labels, pelvis_markers(labels))


def _pelvis(omega_rad_s: float, n: int = 400, h0: float = 0.3, sway_deg: float = 0.0,
            ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """LASI, RASI, SACR of a pelvis walking at 1.2 m/s along its heading, which turns at
    ``omega_rad_s`` (rad/s, counter-clockwise seen from above, z up), plus a within-stride
    rotation of +-``sway_deg`` at 1 Hz; (t, points (3, 3, n) m, labels)."""
    t = np.arange(n) / FS
    h = h0 + omega_rad_s * t + np.radians(sway_deg) * np.sin(2 * np.pi * 1.0 * t)
    fwd = np.stack((np.cos(h), np.sin(h), np.zeros(n)))
    left = np.stack((-np.sin(h), np.cos(h), np.zeros(n)))
    centre = np.stack((np.cumsum(1.2 * np.cos(h)) / FS, np.cumsum(1.2 * np.sin(h)) / FS,
                       np.full(n, 0.9)))
    lasi = centre + 0.12 * left + 0.05 * fwd
    rasi = centre - 0.12 * left + 0.05 * fwd
    sacr = centre - 0.10 * fwd + np.array([[0.0], [0.0], [0.02]])
    return t, np.stack((lasi, rasi, sacr), axis=1), ["LASI", "RASI", "SACR"]


def _rate(points: np.ndarray, labels: list[str], t: np.ndarray, **kw: object) -> np.ndarray:
    got = pelvis_heading_rad(points, labels)
    assert got is not None
    return yaw_rate_rad_s(got[0], t, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("omega", [0.8, -1.3, 0.0])
def test_a_constant_rotation_gives_its_rate_and_sign(omega: float) -> None:
    t, pts, labels = _pelvis(omega)
    rate = _rate(pts, labels, t)
    # counter-clockwise seen from above is positive, through +-pi (1.3 rad/s x 4 s > 5 rad)
    np.testing.assert_allclose(rate, omega, atol=1e-9)


def test_the_heading_is_counter_clockwise_from_the_first_axis() -> None:
    t, pts, labels = _pelvis(0.0, h0=0.3)
    got = pelvis_heading_rad(pts, labels)
    assert got is not None
    np.testing.assert_allclose(got[0], 0.3, atol=1e-12)
    assert "LASI->RASI" in got[1] and "+z vertical" in got[1]


def test_a_y_up_lab_and_other_names_give_the_same_rate() -> None:
    t, pts, _ = _pelvis(0.9)
    # (x, y, z) -> (y, z, x): a cyclic permutation, right-handed, with the vertical now y
    yup = pts[[1, 2, 0]]
    for labels in (["A22:L.ASIS", "A22:R.ASIS", "A22:Sacrum"], ["ASIS_L", "ASIS_R", "S1"],
                   ["LeftASIS", "RightASIS", "V.Sacral"]):
        got = pelvis_heading_rad(yup, labels)
        assert got is not None and "+y vertical" in got[1]
        np.testing.assert_allclose(yaw_rate_rad_s(got[0], t), 0.9, atol=1e-9)


def test_psis_only_sacrum_and_segment_sources() -> None:
    t, pts, _ = _pelvis(-0.7)
    lasi, rasi, sacr = pts[:, 0], pts[:, 1], pts[:, 2]
    back = sacr  # a PSIS pair behind, 5 cm either side of the sacrum
    lat = (rasi - lasi) / np.linalg.norm(rasi - lasi, axis=0)
    psis = np.stack((back - 0.05 * lat, back + 0.05 * lat), axis=1)
    got = pelvis_heading_rad(psis, ["LPSI", "RPSI"])
    assert got is not None and "LPSI->RPSI" in got[1]
    np.testing.assert_allclose(yaw_rate_rad_s(got[0], t), -0.7, atol=1e-9)
    seg = np.stack((sacr, sacr + (lasi + rasi) / 2 - sacr), axis=1)
    got = pelvis_heading_rad(seg, ["PELO", "PELA"])
    assert got is not None and "(segment)" in got[1]
    np.testing.assert_allclose(yaw_rate_rad_s(got[0], t), -0.7, atol=1e-9)
    # an ASIS with gaps, the PSIS pair complete: the most complete source wins
    both = np.concatenate((pts[:, :2], psis), axis=1)
    both[:, 0, 50:300] = np.nan
    got = pelvis_heading_rad(both, ["LASI", "RASI", "LPSI", "RPSI"])
    assert got is not None and "LPSI->RPSI" in got[1]
    np.testing.assert_allclose(yaw_rate_rad_s(got[0], t), -0.7, atol=1e-9)
    assert pelvis_heading_rad(pts[:, 2:], ["SACR"]) is None  # one marker has no heading
    assert pelvis_heading_rad(pts, ["LHEE", "RHEE", "C7"]) is None


def test_gaps_are_bridged_or_left_at_zero() -> None:
    t, pts, labels = _pelvis(0.6)
    got = pelvis_heading_rad(pts, labels)
    assert got is not None
    h = got[0].copy()
    short = int(MAX_GAP_S * FS) - 5
    h[100:100 + short] = np.nan          # bridged: the rate is unchanged
    h[250:300] = np.nan                  # 0.5 s: a gap the rule does not bridge
    h[:10] = np.nan                      # the markers appear late
    rate = yaw_rate_rad_s(h, t)
    np.testing.assert_allclose(rate[10:250], 0.6, atol=1e-9)
    np.testing.assert_allclose(rate[300:], 0.6, atol=1e-9)
    assert np.all(rate[250:300] == 0.0) and np.all(rate[:10] == 0.0)
    assert np.all(yaw_rate_rad_s(np.full(50, np.nan), t[:50]) == 0.0)


def test_the_window_removes_the_pelvis_rotation_within_a_stride() -> None:
    """+-6 deg at 1 Hz (a child's transverse pelvic rotation) is 0.66 rad/s at its peak,
    above the 0.5 rad/s rule; a one-stride window cancels it (straight walking reads ~0)."""
    t, pts, labels = _pelvis(0.0, sway_deg=6.0)
    got = pelvis_heading_rad(pts, labels)
    assert got is not None
    raw = np.gradient(np.unwrap(got[0]), t)
    assert np.abs(raw).max() > 0.6
    rate = yaw_rate_rad_s(got[0], t)
    assert np.abs(rate[50:-50]).max() < 1e-9


def test_the_windows_are_a_moving_average_of_the_backward_difference() -> None:
    """Checked against scipy: the causal window is lfilter(ones(w) / w) of the backward
    difference / dt; the centred one is the same, half a window earlier."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(3)
    t = np.arange(500) / FS
    h = np.cumsum(rng.normal(0.0, 0.02, t.size)) + 0.5 * np.sin(2 * np.pi * 0.3 * t)
    w = 100
    ref = lfilter(np.ones(w) / w, [1.0], np.diff(h, prepend=h[0]) * FS)
    causal = yaw_rate_rad_s(h, t, window_s=1.0, centred=False)
    np.testing.assert_allclose(causal[w:], ref[w:], atol=1e-9)
    centred = yaw_rate_rad_s(h, t, window_s=1.0)
    np.testing.assert_allclose(centred[w // 2:-w // 2], causal[w:], atol=1e-12)


def test_the_fixture_turn_reads_as_a_right_turn() -> None:
    """A real 90 deg turn (biomechZoo Turn_HC002D25, pelvis markers only; MIT): clockwise seen
    from above, so negative, faster than the 0.5 rad/s rule for most of it."""
    a = np.genfromtxt(FIXTURES / "biomechzoo" / "Turn_HC002D25_pelvis.csv", delimiter=",",
                      names=True)
    pts = np.stack([np.stack([a[f"{m}_{c}"] for c in "xyz"]) for m in ("LASI", "RASI", "SACR")],
                   axis=1) / 1000.0
    got = pelvis_heading_rad(pts, ["LASI", "RASI", "SACR"])
    assert got is not None and "+z vertical" in got[1]
    h = np.unwrap(got[0])
    assert np.degrees(h[-1] - h[0]) == pytest.approx(-101.7, abs=0.1)
    rate = yaw_rate_rad_s(got[0], a["t"])
    assert rate.min() < -1.0 and rate.max() < 0.5
    assert int((np.abs(rate) > 0.5).sum()) == 169
