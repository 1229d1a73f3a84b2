"""The post-processing of a run reads its log a row group at a time (issue 21 item 9): the
same per-sample view, summary and report series as reading the whole log, and a peak memory
that does not follow the run's length."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import kneectl.runtime.log as log
from kneectl.evaluation.closed_loop import (
    result_from_log,
    result_from_table,
    run_closed_loop,
    tracking_summary,
)
from kneectl.runtime.log import read_log

FIELDS = ("t", "portion", "desired_deg", "knee_deg", "torque_nm", "safe_state", "step_us",
          "tg_deg", "thigh_deg", "grf_vertical_n", "engaged", "safe_mode")


@pytest.fixture
def small_groups(monkeypatch: pytest.MonkeyPatch) -> int:
    """Row groups (and read chunks) of 777 periods: pressure samples cut by a chunk's end."""
    monkeypatch.setattr(log, "ROW_GROUP_ROWS", 777)
    return 777


def test_streamed_result_and_summary_equal_the_whole_log_ones(tmp_path: Path,
                                                              small_groups: int) -> None:
    mass = 83.0
    _, summary = run_closed_loop(None, mass, 12.0, out=tmp_path, duration_s=30.0)
    meta = pq.ParquetFile(tmp_path / "loop.parquet").metadata  # groups of >= 777 rows
    sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    assert sum(sizes) == summary["frames"] and min(sizes[:-1]) >= small_groups
    args = (summary["faults"], summary["stop_reason"], summary["stop_detail"], 100.0)
    whole = result_from_table(read_log(tmp_path), *args)
    streamed = result_from_log(tmp_path, *args, body_weight_n=mass * 9.81)
    for f in FIELDS:
        a, b = getattr(whole, f), getattr(streamed, f)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), f
    # the figures of summary.json, the old whole-array way and the streamed way: identical
    assert tracking_summary(streamed, mass) == tracking_summary(whole, mass)
    ref = tracking_summary(whole, mass)
    assert {k: summary[k] for k in ref} == ref
    assert ref["knee_max_flexion_under_load_deg"] is not None


def test_report_series_streamed_equal_the_whole_log(tmp_path: Path, small_groups: int) -> None:
    from kneectl.apps.run_report import _OVERVIEW, LOG_COLUMNS, _edges, _scan
    from kneectl.reports.gait import seconds_per_portion, walking_start

    run_closed_loop(None, None, None, out=tmp_path, duration_s=20.0)
    tab = pq.read_table(tmp_path / "loop.parquet", columns=list(LOG_COLUMNS))
    c = {n: tab.column(n).to_numpy(zero_copy_only=False) for n in LOG_COLUMNS}
    t = c["t"] - c["t"][0] + 3.5
    sc = _scan(tmp_path, 10, 3.5)
    for n in _OVERVIEW:
        want = t[::10] if n == "t" else c[n][::10]
        np.testing.assert_array_equal(sc.overview[n], want, err_msg=n)
        assert sc.overview[n].dtype == want.dtype
    for col in ("contact", "contact_other"):
        rises, falls = _edges(t, c[col])
        assert np.array_equal(sc.edges[col][0], rises) and np.array_equal(sc.edges[col][1], falls)
    assert sc.portion_s == seconds_per_portion(t[::10], c["portion_code"][::10])
    assert sc.walking_start_s == walking_start(t[::10], c["portion_code"][::10])
    assert (sc.t_first_s, sc.t_last_s) == (t[0], t[::10][-1])


@pytest.mark.parametrize("max_held", [1000, 3])
def test_streamed_gait_cycles_equal_the_whole_log_ones(tmp_path: Path, small_groups: int,
                                                       max_held: int,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """The strides cut a row group at a time: cut_cycles's over the whole log; beyond
    max_held strides the first ones' curves and mean/SD over all of them."""
    import kneectl.reports.gait_cycle as gc
    from kneectl.apps.run_report import LOG_COLUMNS, _edges, _scan, run_cycles

    monkeypatch.setattr(gc, "MAX_HELD_STRIDES", max_held)
    monkeypatch.setattr(gc.CycleAccumulator.__init__, "__defaults__", (None, max_held))
    run_closed_loop(None, 83.0, 12.0, out=tmp_path, duration_s=30.0)
    tab = pq.read_table(tmp_path / "loop.parquet", columns=list(LOG_COLUMNS))
    c = {n: tab.column(n).to_numpy(zero_copy_only=False) for n in LOG_COLUMNS}
    t = c["t"] - c["t"][0]
    rises, falls = _edges(t, c["contact"])
    d = {n: c[n][::10] for n in LOG_COLUMNS}
    curves = {"knee": d["knee_deg"], "set point": d["knee_desired_deg"],
              "torque": d["torque_nm"], "moment": d["knee_moment_nm"]}
    units = {"knee": "deg", "set point": "deg", "torque": "N·m", "moment": "N·m"}
    want = gc.cut_cycles("right", t[::10], curves, units, rises, falls,
                         np.asarray(d["safe"], dtype=bool))
    sc = _scan(tmp_path, 10, 0.0)
    (got,), _, win = run_cycles(tmp_path, 10, 0.0, {}, sc, (5.0, 9.0))
    assert want.n_kept > 10 and got.n_strides == want.n_strides
    assert got.dropped == want.dropped and got.dropped["safe state"] > 0
    np.testing.assert_array_equal(got.stride_s, want.stride_s)
    np.testing.assert_array_equal(got.toe_off_percent, want.toe_off_percent)
    for k in units:
        held = min(max_held, want.n_kept)
        np.testing.assert_array_equal(got.cycles[k], want.cycles[k][:held])
        m, sd = got.mean_sd(k)
        wm, wsd = want.mean_sd(k)
        if max_held >= want.n_kept:
            assert np.array_equal(m, wm) and np.array_equal(sd, wsd)
        np.testing.assert_allclose(m, wm, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(sd, wsd, rtol=1e-9, atol=1e-9)
    inside = (t[::10] >= 5.0) & (t[::10] <= 9.0)
    np.testing.assert_array_equal(win["knee_deg"], d["knee_deg"][inside])


def _peak_mb(duration_s: float, out: Path) -> float:
    code = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    import kneectl

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(kneectl.__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "kneectl.cli.app",
                        "run", "--fast", "--duration", f"{duration_s:g}", "--no-status",
                        "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    return int(p.stdout.strip().splitlines()[-1]) / 1024


def test_peak_memory_does_not_follow_the_run_length(tmp_path: Path) -> None:
    """A 15 min run at 1 kHz peaks within 40 MB of a 5 min one (the whole log read back had
    added about 0.9 MB a second: 1.2 GB after 20 min; the per-sample arrays of the whole run
    0.17 MB a second: 589 MB after an hour). Both runs are past the plots' fill: the thinned
    samples (``runtime.log.Thinned``, 40 000 pressure samples: 400 s) and the figures drawn
    from them grow until then, by design (measured here: 250 MB at 1 min, 309 at 5, 295 at
    10, 311 at 15)."""
    short = _peak_mb(300.0, tmp_path / "short")
    long = _peak_mb(900.0, tmp_path / "long")
    assert long - short < 40.0, (short, long)
    s = json.loads((tmp_path / "long" / "summary.json").read_text())
    assert s["frames"] == 900000


def test_streamed_figures_equal_the_whole_array_ones_whatever_the_chunks() -> None:
    """Swings, held-flexed runs and the flexing lookahead cut by chunk ends anywhere."""
    from kneectl.evaluation.closed_loop import (
        LoopResult,
        StreamedFigures,
        _array_figures,
    )

    rng = np.random.default_rng(7)
    n, rate, bw, lim = 5000, 100.0, 800.0, 60.0
    t = np.arange(n) / rate
    knee = 30 + 30 * np.sin(t * 5.0) + rng.normal(0, 0.5, n)
    grf = np.where(np.sin(t * 2.5) > 0, 900.0, 5.0) + rng.normal(0, 3, n)
    grf[100:130] = np.nan
    safe = rng.random(n) < 0.05
    res = LoopResult(t, np.zeros(n, dtype=np.int8), knee + rng.normal(0, 1, n), knee,
                     np.clip(rng.normal(0, 40, n), -lim, lim), safe, rng.random(n) * 50,
                     tg_deg=knee + 1.0, thigh_deg=knee, grf_vertical_n=grf,
                     engaged=t > 3.0, safe_mode=np.zeros(n, dtype=np.int8), rate_hz=rate)
    want = _array_figures(res, bw, lim)
    fields = ("t", "desired_deg", "knee_deg", "torque_nm", "safe_state", "step_us", "tg_deg",
              "grf_vertical_n", "engaged")
    for cuts in ([], [1, 2, 3], sorted(rng.choice(n, 40, replace=False).tolist()),
                 list(range(1, n, 7))):
        f = StreamedFigures(bw, rate, lim)
        for a, b in zip([0, *cuts], [*cuts, n], strict=True):
            f.add({k: getattr(res, k)[a:b] for k in fields})
        got = f.finish()
        assert got["swing_peaks_deg"].size > 10 and got["held_s"] > 0
        for k, v in want.items():
            if isinstance(v, np.ndarray):
                assert np.array_equal(got[k], v), k
            elif k in ("rms", "rms_tg", "rms_all"):  # sums in another order
                assert got[k] == pytest.approx(v, rel=1e-12), k
            else:
                assert got[k] == v, (k, cuts[:5])


def test_thinned_holds_at_most_its_capacity_and_the_last_row() -> None:
    from kneectl.runtime.log import Thinned

    x = np.arange(100_003)
    th = Thinned(1000)
    for a in range(0, x.size, 777):
        th.add({"x": x[a:a + 777]})
    got = th.arrays()["x"]
    assert th.every == 128 and got.size <= 1001
    assert np.array_equal(got[:-1], x[::128]) and got[-1] == x[-1]
    small = Thinned(1000)
    small.add({"x": x[:1000]})
    assert np.array_equal(small.arrays()["x"], x[:1000]) and small.every == 1
