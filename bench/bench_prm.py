"""PRM benchmarks (``make bench``): streaming cost per frame and batch throughput.

Run on a gaitpdb recording (../shared/data when present, else the bundled 40 s sample).
Figures: streaming p50/p99 in microseconds per frame (target p50 <= 10 us) and batch frames/s
(issue 22: target >= 5 M frames/s), on this machine.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from kneectl.recognition._fastpath import contact_kernel
from kneectl.recognition.config import load_prm_config
from kneectl.recognition.gait_events import detect_contacts
from kneectl.recognition.prm import PhaseRecognizer, recognize_batch
from kneectl.resources import sample_path
from kneectl.sensing._fastpath import chain_kernel
from kneectl.sensing.calibration import calibrate
from kneectl.sensing.filters import eq4_filter, filter_batch, second_order_coefficients
from kneectl.sensing.layouts import LocalizedPressures, resolve_layout
from kneectl.sensing.preprocess import preprocess_batch
from kneectl.sensing.sources import read_recording

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def main() -> int:
    path = SHARED / "physionet-gaitpdb" / "GaCo01_01.txt"
    if not path.exists():
        path = sample_path()
    cfg = load_prm_config()
    rec = read_recording(path)
    _, lay = resolve_layout(rec)
    lp = LocalizedPressures(rec, lay)
    cal = calibrate(lp.raw, lp.available, rec.sampling_rate_hz, cfg=cfg.calibration)
    rows = [tuple(r) for r in lp.raw.tolist()]
    print(f"PRM benchmark on {path.name}: {rec.n_frames} frames at {rec.sampling_rate_hz:g} Hz")

    # streaming: time every step with perf_counter_ns, three passes, keep all samples
    samples: list[int] = []
    for _ in range(3):
        pr = PhaseRecognizer(cfg, cal, rec.sampling_rate_hz, lp.available, frozenset())
        clock = time.perf_counter_ns
        for row in rows:
            t0 = clock()
            pr.step(row)
            samples.append(clock() - t0)
    us = np.asarray(samples) / 1000.0
    print(f"  streaming step: p50 {np.percentile(us, 50):.2f} us, p99 {np.percentile(us, 99):.2f}"
          f" us, max {us.max():.1f} us per frame (target p50 <= 10 us)")

    recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)  # warm-up, imports
    # wall and thread CPU time of each pass (the CPU time is not advanced while the machine
    # runs something else: a loaded machine's preemptions are not the PRM's cost)
    times = []
    cpu = []
    for _ in range(25):
        t0 = time.perf_counter()
        c0 = time.thread_time()
        recognize_batch(cfg, cal, rec.sampling_rate_hz, lp.raw, lp.available)
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
    best = min(times)
    med = statistics.median(times)
    print(f"  batch: {rec.n_frames / med / 1e6:.2f} M frames/s median "
          f"({rec.n_frames / best / 1e6:.2f} best; {1e3 * med:.1f} ms per recording; "
          "target >= 5 M frames/s); by thread CPU time "
          f"{rec.n_frames / statistics.median(cpu) / 1e6:.2f} M frames/s median")

    # why the batch face keeps two fast paths: each against the kernel it is tied to
    x = cal.normalize(lp.raw)
    gp = cfg.gait_events
    fs = rec.sampling_rate_hz
    for label, fast in (("numba fast path", True), ("streaming step in a loop", False)):
        if fast and contact_kernel() is None:
            print("  contact detector: numba not installed")
            continue
        t = _best(lambda fast=fast: detect_contacts(gp, fs, x[:, 0], fast=fast))
        print(f"  contact detector, {label}: {rec.n_frames / t / 1e6:.2f} M samples/s")
    co = second_order_coefficients(2.0, 0.68, fs)
    xt = np.ascontiguousarray(x.T)
    t = _best(lambda: filter_batch(co, xt))
    print(f"  Eq. 4 filter, scipy lfilter fast path: {xt.size / t / 1e6:.1f} M samples/s")
    t = _best(lambda: eq4_filter(co, xt), repeat=1)
    print(f"  Eq. 4 filter, kernel eq4_filter (4 rows together): {xt.size / t / 1e6:.2f} "
          "M samples/s")
    # the pre-processor's 16 filters and 12 differences per frame: one compiled pass, or
    # four lfilter passes and three differences over the arrays
    xn = np.nan_to_num(x)
    for label, compiled in (("compiled chain (numba)", True), ("lfilter per round", False)):
        if compiled and chain_kernel() is None:
            print("  pre-processor filters: numba not installed")
            continue
        t = _best(lambda c=compiled: preprocess_batch(cfg.preprocess, fs, xn, compiled=c),
                  repeat=7)
        print(f"  pre-processor (16 filters a frame), {label}: "
              f"{rec.n_frames / t / 1e6:.2f} M frames/s")
    return 0


def _best(fn: Callable[[], object], repeat: int = 3) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


if __name__ == "__main__":
    sys.exit(main())
