"""Curves per % gait cycle, the normative band, the default window on walking and loop.png's
fault labels (issue 23 item 3)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from kneectl._config import package_data_path
from kneectl.cli._guard import run_app
from kneectl.cli.app import app
from kneectl.errors import ConfigError
from kneectl.recognition.portion import Portion
from kneectl.reports.gait import clip_window, walking_start
from kneectl.reports.gait_cycle import (
    N_POINTS,
    PERCENT,
    cut_cycles,
    keep_strides,
    mean_sd,
    normalise_stride,
    stride_bounds,
    toe_off_percent,
)
from kneectl.reports.normative_band import (
    MAX_FILE_BYTES,
    NORMATIVE_BAND,
    build_band,
    load_band,
)


def test_normalise_stride_recovers_a_known_cycle() -> None:
    # strides of 1.0, 1.2 and 0.9 s at 1 kHz, each carrying one period of a known shape
    strikes = np.array([0.5, 1.5, 2.7, 3.6])
    t = np.arange(0.0, 4.0, 0.001)
    phase = np.interp(t, strikes, np.arange(strikes.size), left=0.0, right=3.0) % 1.0
    y = 30.0 * np.sin(np.pi * phase) ** 2
    want = 30.0 * np.sin(np.pi * PERCENT / 100.0) ** 2
    for t0, t1 in stride_bounds(strikes, float(t[0]), float(t[-1])):
        got = normalise_stride(t, y, float(t0), float(t1))
        assert got.shape == (N_POINTS,)
        np.testing.assert_allclose(got[:-1], want[:-1], atol=2e-3)
    with pytest.raises(ValueError):
        normalise_stride(t, y, 1.0, 1.0)


def test_mean_sd_over_strides_of_known_amplitudes() -> None:
    amps = np.array([10.0, 20.0, 30.0, 40.0])
    strikes = np.arange(amps.size + 1) * 1.1
    t = np.arange(0.0, strikes[-1] + 1e-9, 0.01)
    k = np.clip(np.searchsorted(strikes, t, side="right") - 1, 0, amps.size - 1)
    frac = (t - strikes[k]) / 1.1
    y = amps[k] * np.sin(2 * np.pi * frac)
    cs = cut_cycles("right", t, {"knee": y}, {"knee": "deg"}, strikes)
    assert cs.n_strides == 4 and cs.n_kept == 4
    m, sd = cs.mean_sd("knee")
    shape = np.sin(2 * np.pi * PERCENT / 100.0)
    np.testing.assert_allclose(m[:-1], 25.0 * shape[:-1], atol=0.05)
    np.testing.assert_allclose(sd[:-1], np.std(amps, ddof=1) * np.abs(shape[:-1]), atol=0.05)
    assert np.isnan(mean_sd(np.zeros((1, N_POINTS)))[1]).all()  # one stride: no SD


def test_stride_rule_drops_short_long_off_median_and_safe_strides() -> None:
    bounds = np.array([[0.0, 1.0], [1.0, 2.0], [2.0, 2.3], [2.3, 5.3], [5.3, 6.8], [6.8, 7.8],
                       [7.8, 8.8]])
    t = np.arange(0.0, 9.0, 0.01)
    safe = (t > 7.0) & (t < 7.1)
    keep, dropped = keep_strides(bounds, t, safe)
    assert keep.tolist() == [True, True, False, False, False, False, True]
    assert dropped == {"too short or too long": 2, "off the median": 1, "safe state": 1}
    # a NaN sample drops the stride for every curve
    y = np.ones_like(t)
    y[50] = np.nan
    cs = cut_cycles("left", t, {"a": y, "b": np.zeros_like(t)}, {"a": "", "b": ""},
                    np.array([0.0, 1.0, 2.0]))
    assert cs.n_kept == 1 and cs.dropped["non-finite samples"] == 1
    assert cs.cycles["a"].shape == cs.cycles["b"].shape == (1, N_POINTS)
    np.testing.assert_allclose(toe_off_percent(np.array([[0.0, 1.0], [1.0, 2.0]]),
                                               np.array([0.6, 2.5])), [60.0, np.nan])


def test_default_window_starts_on_walking() -> None:
    t = np.arange(0.0, 20.0, 0.01)
    portion = np.full(t.size, int(Portion.STA))
    portion[(t >= 3.0) & (t < 3.5)] = int(Portion.BTW)  # a blip: shorter than 2 s
    portion[t >= 7.0] = int(Portion.CTW)
    assert walking_start(t, portion) == pytest.approx(7.0)
    assert clip_window(None, t, portion=portion) == ((7.0, 15.0), "")
    assert clip_window(None, t) == ((0.0, 8.0), "")  # no portions: the recording's start
    assert walking_start(t, np.zeros(t.size, dtype=int)) is None


def test_run_report_window_and_gait_cycle(tmp_path: Path) -> None:
    out = tmp_path / "run"
    band = tmp_path / "my_band.csv"
    band.write_text("percent,mean,sd\n0,5,2\n50,10,3\n100,5,2\n")
    assert run_app(app, ["run", "--fast", "--duration", "14", "--normative", str(band),
                         "--out", str(out)]) == 0
    doc = (out / "report.html").read_text()
    # the bundled walk stands still until the PRM's first walking portion (7.13 s; the
    # report samples the log per pressure sample, 100 Hz)
    assert "Knee set point, angle and torque, 7.14-13.99 s" in doc
    assert "Gait cycle: knee angle, torque and moment per % gait cycle" in doc
    assert "my_band.csv" in doc
    assert "left (sound) side per % gait cycle" in doc  # said, not drawn
    assert (out / "gait_cycle.png").read_bytes().startswith(b"\x89PNG")


def test_packaged_band_is_licensed_and_validated(tmp_path: Path) -> None:
    band = load_band()
    assert band.variable == "knee flexion" and band.units == "deg"
    assert len(band.percent) == len(band.mean) == len(band.sd) == 101
    assert band.n_strides == sum(s.n_strides for s in band.sources) == 15
    assert band.n_subjects == 6
    assert {s.licence.split(" ")[0] for s in band.sources} == {"CC", "MIT"}
    assert not any(w in json.dumps(band.model_dump()).lower() for w in ("bovi", "schwartz"))
    peak = int(np.argmax(band.mean))
    assert 65 <= peak <= 78 and 50 < band.mean[peak] < 70  # swing flexion peak
    data = json.loads(package_data_path(NORMATIVE_BAND).read_text())
    data["sd"][3] = -1.0
    bad = tmp_path / "band.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"band\.json: field '<root>'.*sd must be >= 0"):
        load_band(bad)
    data["sd"] = data["sd"][:50]
    bad.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="sd has 50 values"):
        load_band(bad)


def test_packaged_band_rebuilds_from_the_data(shared_data: Path) -> None:
    band = build_band(shared_data, created_by="python -m kneectl.reports.normative_band")
    assert band == load_band()


@pytest.mark.parametrize(("text", "needle"), [
    ("percent,mean\n0,1\n100,2\n", "field 'sd': no such column"),
    ("percent,mean,sd\n0,1,1\n100,x,1\n", "field 'mean': line 3: not a number"),
    ("percent,mean,sd\n0,1,1\n90,2,1\n", "percent must increase from 0 to 100"),
    ("percent,mean,sd\n0,1,1e6\n100,2,1\n", "sd must be at most 90 deg"),
    ("percent,mean,sd\n0,1,1\n100,2000,1\n", "mean must be within -30 to 180 deg"),
])
def test_bad_normative_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        text: str, needle: str) -> None:
    bad = tmp_path / "band.csv"
    bad.write_text(text)
    for cmd in ("run", "recognize"):
        assert run_app(app, [cmd, "--normative", str(bad), "--out", str(tmp_path / cmd)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and str(bad) in err and needle in err, err
        assert not (tmp_path / cmd).exists()  # refused before any work


def test_a_huge_normative_file_is_refused_before_it_is_read(tmp_path: Path) -> None:
    big = tmp_path / "band.csv"
    with big.open("wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: no time spent writing it
    with pytest.raises(ConfigError, match="a normative band file is at most"):
        load_band(big)
    # a device or a pipe has no size and may never end (red team: /dev/zero read without
    # bound, a FIFO hung the command)
    zero = tmp_path / "z.csv"
    zero.symlink_to("/dev/zero")
    with pytest.raises(ConfigError, match="not a regular file"):
        load_band(zero)
    fifo = tmp_path / "f.csv"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        load_band(fifo)


def test_fault_labels_never_overlap() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kneectl.apps.run import fault_labels, place_labels

    assert place_labels([0.0, 10.0, 200.0, 20.0], [50.0, 50.0, 50.0, 50.0], n_rows=2) == [
        0, 1, 0, -1]
    fig, ax = plt.subplots(figsize=(12, 3))
    ax.set_xlim(0, 40)
    faults = [(12.0, "implausible_event"), (12.1, "sensor_nonfinite"), (12.3,
              "actuator_disagreement"), (12.35, "sensor_stuck"), (12.4, "frame_stale"),
              (30.0, "sensor_spike")]
    fig.tight_layout()
    texts = fault_labels(ax, faults)
    r = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(r) for t in texts]
    assert len(texts) == 6  # 4 rows near 12 s, the one near 30 s, and the note of one more
    assert "1 more hazard start(s) not labelled" in texts[-1].get_text()
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not a.overlaps(b)
    plt.close(fig)


def test_recognize_c3d_has_left_and_right_knee_cycles(tmp_path: Path, shared_data: Path) -> None:
    f = shared_data / "c3d-org-gait-samples" / "gait-pig.c3d"
    out = tmp_path / "pig"
    assert run_app(app, ["recognize", str(f), "--out", str(out)]) == 0
    doc = (out / "report.html").read_text()
    assert "Gait cycle: knee angle per % gait cycle" in doc and "Plug-in-Gait" in doc
    # the left knee angle has a gap (NaN) in one stride: dropped, and said
    assert "left side: 1 of 2 strides kept (dropped: 1 non-finite samples)" in doc
    assert "right side: 1 of 1 strides kept" in doc
    assert (out / "gait_cycle.png").is_file()
    # an input without knee angles says so, and leaves no figure of an earlier input behind
    assert run_app(app, ["recognize", "--out", str(out)]) == 0
    assert not (out / "gait_cycle.png").exists()
    assert "the input has no knee angle" in (out / "report.html").read_text()
