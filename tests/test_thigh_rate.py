"""The thigh rate the TG's swing rule may use: the gyro while plausible (sensing/thigh.py)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from kneectl.runtime.safety import load_safety_config
from kneectl.sensing.thigh import ThighGyroConfig, ThighRateMonitor

DT = 0.01  # s between pressure samples


def _walk(mon: ThighRateMonitor, n: int, gyro: object, angle: object, t0: float = 0.0,
          ) -> list[float]:
    """n samples of a thigh swinging as sin(2 pi t) rad/s; ``gyro``/``angle``: callables of
    (t, true rate, true angle)."""
    out = []
    for k in range(n):
        t = t0 + k * DT
        rate = math.sin(2 * math.pi * t)
        ang = (1 - math.cos(2 * math.pi * t)) / (2 * math.pi)
        out.append(mon.step(t, gyro(t, rate, ang), angle(t, rate, ang)))  # type: ignore[operator]
    return out


def test_a_plausible_gyro_is_used_as_it_reads() -> None:
    mon = ThighRateMonitor()
    out = _walk(mon, 300, lambda t, r, a: r, lambda t, r, a: a)
    assert mon.plausible and mon.reason == ""
    assert out[-1] == pytest.approx(math.sin(2 * math.pi * 299 * DT))
    assert mon.counts == [300, 0, 0]


def test_without_a_gyro_the_angle_stands_in_and_without_either_none() -> None:
    mon = ThighRateMonitor()
    out = _walk(mon, 100, lambda t, r, a: math.nan, lambda t, r, a: a)
    assert math.isnan(out[0])  # no previous angle yet
    # the angle's rate over the interval: the mean rate, close to the midpoint's
    t = 50 * DT
    assert out[50] == pytest.approx(math.sin(2 * math.pi * (t - DT / 2)), abs=2e-3)
    assert not mon.plausible and "nan" in mon.reason
    assert mon.counts[1] == 99
    mon.reset()
    out = _walk(mon, 20, lambda t, r, a: math.nan, lambda t, r, a: math.nan)
    assert all(math.isnan(v) for v in out) and mon.counts == [0, 0, 20]


@pytest.mark.parametrize("bad", [math.inf, -math.inf, 1e3])
def test_out_of_range_readings_are_not_used(bad: float) -> None:
    mon = ThighRateMonitor()
    out = _walk(mon, 10, lambda t, r, a: bad, lambda t, r, a: math.nan)
    assert all(math.isnan(v) for v in out) and not mon.plausible


def test_a_reversed_gyro_is_caught_by_the_angle_which_stands_in() -> None:
    c = ThighGyroConfig()
    mon = ThighRateMonitor(c)
    out = _walk(mon, 200, lambda t, r, a: -r, lambda t, r, a: a)
    # agreeing while the thigh is slow, then disagreeing: not used after disagreement_s; the
    # angle's rate (the true one, within the interval's mean) from there on
    assert not mon.plausible and "against the thigh angle" in mon.reason
    switch = next(k for k in range(1, 200) if mon.counts[1] and out[k] * math.sin(
        2 * math.pi * k * DT) > 0 and k > 25)
    assert switch < 0.5 / DT
    for k in range(60, 200):
        assert out[k] == pytest.approx(math.sin(2 * math.pi * (k * DT - DT / 2)), abs=2e-3)


def test_a_biased_gyro_is_caught_and_recovers_once_it_agrees_again() -> None:
    c = ThighGyroConfig()
    mon = ThighRateMonitor(c)
    _walk(mon, 100, lambda t, r, a: r + 0.8, lambda t, r, a: a)
    assert not mon.plausible and mon.counts[1] > 50  # the angle's rate stood in
    ok = []
    for k in range(300):
        _walk(mon, 1, lambda t, r, a: r, lambda t, r, a: a, t0=1.0 + k * DT)
        ok.append(mon.plausible)
    # (one more sample: the first good one's interval mean still holds a biased reading)
    assert ok.index(True) * DT == pytest.approx(c.recovery_s, abs=3 * DT)
    assert all(ok[ok.index(True):])


def test_a_stuck_gyro_is_not_used() -> None:
    c = ThighGyroConfig()
    mon = ThighRateMonitor(c)
    out = _walk(mon, 100, lambda t, r, a: 0.0, lambda t, r, a: math.nan)
    n_ok = sum(1 for v in out if v == 0.0)
    assert n_ok == pytest.approx(c.stuck_s / DT, abs=2)
    assert not mon.plausible and "stuck" in mon.reason
    assert all(math.isnan(v) for v in out[n_ok + 1:])  # no angle: no rate


def test_the_packaged_config_has_the_section() -> None:
    assert load_safety_config().thigh_gyro == ThighGyroConfig()


def test_a_reversed_gyro_on_the_walking_leg_is_logged_and_not_used(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A gyro reversed against its IMU's angle: the controller stops using it within a
    stride, says so in faults.jsonl (channel gyro_thigh) and in the summary's
    thigh_rate_source, and the thigh angle's rate stands in."""
    from kneectl.devices.sim import SimulatedLeg
    from kneectl.evaluation.closed_loop import run_closed_loop

    _, clean = run_closed_loop(None, None, None, max_duration_s=20.0)
    assert clean["thigh_rate_source"]["gyro"] > 0.99
    assert not any(f["channel"] == "gyro_thigh" for f in clean["faults"])
    read = SimulatedLeg.read

    def reversed_gyro(self: SimulatedLeg):  # type: ignore[no-untyped-def]
        f = read(self)
        return f._replace(gyro_thigh_rad_s=-f.gyro_thigh_rad_s)

    monkeypatch.setattr(SimulatedLeg, "read", reversed_gyro)
    _, s = run_closed_loop(None, None, None, max_duration_s=20.0)
    ev = [f for f in s["faults"] if "gyro_thigh" in f["channel"]]
    assert ev and "against the thigh angle" in ev[0]["detail"]
    # the thigh angle's rate stands in: the swings flex as with a good gyro
    assert s["thigh_rate_source"]["thigh_angle"] > 0.5
    assert not s["buckled"]
    assert s["knee_swing_peak_flexion_median_deg"] > 40.0


def test_run_says_when_the_swing_rule_had_no_thigh_rate(tmp_path: Path) -> None:
    """`kneectl run --device replay` (no thigh IMU) says on stderr that the swing did not wait
    for the thigh; the default simulated walking leg (a thigh gyro) does not."""
    import subprocess
    import sys

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "kneectl.cli.app", "run", *args,
                               "--duration", "12"], capture_output=True, text=True,
                              timeout=300)

    r = run("--device", "replay", "--out", str(tmp_path / "replay"))
    assert r.returncode == 0, r.stderr
    assert "no thigh rate for 100 % of the samples" in r.stderr
    r = run("--out", str(tmp_path / "sim"))
    assert r.returncode == 0, r.stderr
    assert "no thigh rate" not in r.stderr


def test_an_absurd_thigh_angle_is_no_reference_for_the_next_rate() -> None:
    mon = ThighRateMonitor()
    for t, a in ((0.0, 0.0), (0.01, math.inf), (0.02, 0.001)):
        out = mon.step(t, math.nan, a)
    assert math.isnan(out)  # not (0.001 - inf) / dt
    assert mon.step(0.03, math.nan, 0.002) == pytest.approx(0.1)


def test_a_report_run_stopped_by_a_signal_is_not_taken_for_a_whole_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C during `make validate`: the session stops the current run cleanly; the report's
    loop must stop too rather than tabulate a truncated run."""
    from kneectl.evaluation import closed_loop as cl

    monkeypatch.setattr(cl, "run_closed_loop",
                        lambda *a, **k: (None, {"stop_reason": "SIGINT"}))
    with pytest.raises(KeyboardInterrupt, match="stopped by SIGINT"):
        cl._record(Path("GaCo01_01.txt"), 70.0, "right", True)
