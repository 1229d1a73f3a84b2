"""docs/runtime.md's figures are what bench/bench_runtime.py made of docs/bench_runtime.json."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def test_runtime_doc_block_is_generated_from_the_benchmark_json(
        bench_module: Callable[[str], ModuleType]) -> None:
    mod = bench_module("bench_runtime")
    b = json.loads((ROOT / "docs" / "bench_runtime.json").read_text())
    text = (ROOT / "docs" / "runtime.md").read_text()
    assert mod.render(b) in text
    for key in ("controller_step_us_p50", "controller_step_us_p99", "osl_fsm_update_us_p50",
                "hour_500hz_fast_s", "hour_500hz_rss_growth_mb", "realtime_1khz_late_p99_us"):
        assert key in b
    assert b["machine"]["cpu"] and b["machine"]["cores"]


def test_machine_floor_benchmarks_measure_what_they_say(
        bench_module: Callable[[str], ModuleType]) -> None:
    """The stall probe finds the stalls it is shown (a sleep is a stall of at least its length)
    and the constant workload costs about the mean cost it was calibrated to."""
    import threading
    import time

    mod = bench_module("bench_runtime")
    # another thread holding the GIL for 2 ms every 20 ms stalls the probing loop
    stop = threading.Event()
    bursts: list[float] = []  # when the hog's bursts began (s, perf_counter)

    def hog() -> None:
        while not stop.is_set():
            t0 = time.perf_counter()
            bursts.append(t0)
            while time.perf_counter() - t0 < 0.002:
                pass
            time.sleep(0.018)

    th = threading.Thread(target=hog, daemon=True)
    th.start()
    try:
        t_start = time.perf_counter()
        st = mod.machine_stalls(0.3)
        t_end = time.perf_counter()
    finally:
        stop.set()
        th.join()
    # on a loaded machine the hog itself runs less often than every 20 ms: the probe must see
    # the bursts that happened (two may merge into one stall), not a rate the hog never made
    shown = sum(1 for b in bursts if t_start <= b <= t_end - 0.002)
    assert shown >= 3
    assert st["machine_stalls_per_s"] * (t_end - t_start) >= 0.5 * shown
    assert st["machine_stall_us_p99"] >= st["machine_stall_us_p50"] > mod.STALL_US
    assert 0.0 < st["machine_stolen_share"] < 1.0
    cw = mod.constant_work(20.0, n=300)
    assert 10.0 <= cw["constant_work_us_p50"] <= 60.0
    assert cw["constant_work_us_p99"] >= cw["constant_work_us_p50"]


def test_memory_doc_block_is_generated_from_the_memory_json(
        bench_module: Callable[[str], ModuleType]) -> None:
    """docs/runtime.md's peak-memory block is what bench/bench_memory.py's render makes of
    docs/bench_memory.json (``make bench-memory`` writes both), and it meets the target."""
    mod = bench_module("bench_memory")
    b = json.loads((ROOT / "docs" / "bench_memory.json").read_text())
    text = (ROOT / "docs" / "runtime.md").read_text()
    assert text.count(mod.BEGIN) == 1 and text.count(mod.END) == 1
    assert mod.render(b) in text
    runs = b["runs"]
    assert [r["duration_s"] for r in runs] == list(mod.DURATIONS_S)
    assert runs[-1]["duration_s"] == 3600.0 and runs[-1]["rate_hz"] == 1000.0
    assert runs[-1]["peak_rss_mb"] < b["target_mb"] == 400.0


def test_hot_path_counts_the_lines_of_the_functions_called(
        bench_module: Callable[[str], ModuleType], tmp_path: Path) -> None:
    """bench/hot_path.py counts a called function's code lines once (a nested function inside
    its parent's span), not its docstring, comments or blank lines, nor a function not called,
    nor code outside the package folder."""
    mod = bench_module("hot_path")
    src = tmp_path / "pkg" / "m.py"
    src.parent.mkdir()
    src.write_text(
        '"""Module docstring."""\n'          # 1
        "\n"                                 # 2
        "def outer(x):\n"                    # 3
        '    """Docstring,\n'                # 4
        '    two lines."""\n'                # 5
        "    # a comment\n"                  # 6
        "\n"                                 # 7
        "    def inner(y):\n"                # 8
        "        return y + 1\n"             # 9
        "    if x > 0:\n"                    # 10
        "        return inner(x)\n"          # 11
        "    return 0\n"                     # 12
        "\n"                                 # 13
        "def never():\n"                     # 14
        "    return 1\n")                    # 15
    ns: dict[str, object] = {}
    exec(compile(src.read_text(), str(src), "exec"), ns)

    def calls() -> None:
        ns["outer"](-1)  # type: ignore[operator]
        ns["outer"](2)  # type: ignore[operator]

    codes, ran = mod.watch(calls)
    r = mod.count(codes, ran, tmp_path / "pkg")
    assert r["functions_on_hot_path"] == 2
    # outer: lines 3, 8, 9, 10, 11, 12 (inner's 8-9 inside it, counted once)
    assert r["lines_on_hot_path"] == 6
    # run: 8 (def inner), 9, 10, 11, 12 - the def line of outer is not a line event
    assert r["lines_run_on_hot_path"] == 5
    assert r["hot_path_by_module"] == {"m.py": 6}
    assert mod.count(codes, ran, tmp_path / "elsewhere")["lines_on_hot_path"] == 0
