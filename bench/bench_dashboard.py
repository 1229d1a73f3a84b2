"""The dashboard's cost to the loop (``make bench-dashboard``): docs/bench_dashboard.json,
docs/dashboard.md and the screenshot docs/dashboard.png.

Three real-time runs of the built-in walk at 1 kHz, ``DURATION_S`` each, in this order,
``REPEATS`` times: without the dashboard; with ``--dashboard`` and a WebSocket client reading
every message (the page's traffic without a browser); with ``--dashboard`` and the page open in
Debian's headless chromium (on the same machine: its rendering competes with the loop for the
cores, as a lab's laptop running both would). For each: the control step's compute p50/p99
(us, the loop's own histogram: ``summary.json`` ``compute_us_p50/p99``), the lateness p99 and
the deadline misses, and the messages the client got per second. The figures are the median
over the repeats. The last chromium run's page is the screenshot (at ``SCREENSHOT_AT_S``).

The machine is shared (2 cores): the load average before each run is recorded.
"""

from __future__ import annotations

import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from kneectl.reports._docfile import cpu_model

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "dashboard.md"
DOC_JSON = ROOT / "docs" / "bench_dashboard.json"
SHOT = ROOT / "docs" / "dashboard.png"
DURATION_S = 20.0
REPEATS = 2
INJECT = "out_of_range@14"  # a fault to see on the page (the same in every run)
SCREENSHOT_AT_S = 16.0
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]
MODES = ("without", "websocket", "chromium")


def _run(mode: str, out: Path, shot: Path | None) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "kneectl.cli.app", "run", "--realtime", "--duration",
           f"{DURATION_S:g}", "--inject", INJECT, "--no-status", "--out", str(out)]
    if mode != "without":
        cmd += ["--dashboard", "--dashboard-address", "127.0.0.1:0"]
    load = os.getloadavg()[0]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got = {"messages": 0}
    t_client = [0.0, 0.0]
    try:
        if mode != "without":
            assert proc.stdout is not None
            m = re.search(r"dashboard at (http://\S+)", proc.stdout.readline())
            if not m:
                raise RuntimeError("no dashboard address printed")
            url = m.group(1)
            if mode == "websocket":
                _websocket_client(url, got, t_client)
            else:
                _chromium_client(url, got, t_client, shot)
    finally:
        proc.wait(timeout=DURATION_S + 120)
    if proc.returncode != 0:
        raise RuntimeError(f"{mode}: kneectl run exited {proc.returncode}: "
                           f"{proc.stderr.read() if proc.stderr else ''}")
    s = json.loads((out / "summary.json").read_text())
    span = t_client[1] - t_client[0]
    return {"compute_us_p50": s["compute_us_p50"], "compute_us_p99": s["compute_us_p99"],
            "late_us_p99": s["late_us_p99"], "deadline_misses": s["deadline_misses"],
            "hazard_codes": s["hazard_codes"], "load_average_1min": round(load, 2),
            "messages_per_s": round(got["messages"] / span, 1) if span > 0 else None}


def _websocket_client(url: str, got: dict[str, int], t: list[float]) -> None:
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://") + "ws"
    with connect(ws_url) as ws:
        while True:
            try:
                msg = json.loads(ws.recv(timeout=DURATION_S + 30))
            except (ConnectionClosed, TimeoutError):
                break
            if msg.get("type") == "frames":
                if not got["messages"]:
                    t[0] = time.perf_counter()
                got["messages"] += 1
                t[1] = time.perf_counter()
            if msg.get("type") == "end":
                break


def _chromium_client(url: str, got: dict[str, int], t: list[float], shot: Path | None) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = b.new_page(viewport={"width": 1280, "height": 860})
        page.goto(url)
        page.wait_for_function("window.kneectlDashboard.frames > 0", timeout=30000)
        t[0] = time.perf_counter()
        f0 = page.evaluate("window.kneectlDashboard.frames")
        if shot is not None:
            page.wait_for_function(f"window.kneectlDashboard.state.t_s > {SCREENSHOT_AT_S}",
                                   timeout=60000)
            page.screenshot(path=str(shot))
        page.wait_for_function("window.kneectlDashboard.end !== null", timeout=60000)
        t[1] = time.perf_counter()
        got["messages"] = page.evaluate("window.kneectlDashboard.frames") - f0
        b.close()


def measure() -> dict[str, Any]:
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(REPEATS):
            for mode in MODES:
                last = r == REPEATS - 1 and mode == "chromium"
                runs[mode].append(_run(mode, Path(tmp) / f"{mode}{r}", SHOT if last else None))
                print(mode, runs[mode][-1], flush=True)
    med = {m: {k: statistics.median(x[k] for x in rs)
               for k in ("compute_us_p50", "compute_us_p99", "late_us_p99", "deadline_misses")}
           for m, rs in runs.items()}
    for m in ("websocket", "chromium"):
        med[m]["messages_per_s"] = statistics.median(x["messages_per_s"] or 0 for x in runs[m])
    return {"date": time.strftime("%Y-%m-%d"), "duration_s": DURATION_S, "repeats": REPEATS,
            "inject": INJECT, "machine": {"cpu": cpu_model(), "cores": os.cpu_count(),
                                          "python": platform.python_version()},
            "median": med, "runs": runs}


def render(b: dict[str, Any]) -> str:
    """The figures block of docs/dashboard.md (tests/test_dashboard.py keeps it in sync with
    docs/bench_dashboard.json)."""
    m = b["machine"]
    med = b["median"]
    label = {"without": "without the dashboard",
             "websocket": "--dashboard, a WebSocket client reading every message",
             "chromium": "--dashboard, the page open in headless chromium (same machine)"}
    lines = [
        "<!-- bench:begin (generated by bench/bench_dashboard.py from "
        "docs/bench_dashboard.json; do not edit) -->",
        f"Measured on {m['cpu']}, {m['cores']} cores, Python {m['python']}, on {b['date']}: "
        f"real-time runs of {b['duration_s']:g} s at 1 kHz of the built-in walk with "
        f"`--inject {b['inject']}`, each figure the median over {b['repeats']} runs "
        "(load averages before each run in docs/bench_dashboard.json).",
        "",
        "| run | step compute p50 (us) | step compute p99 (us) | lateness p99 (us) | "
        "deadline misses | messages/s at the client |",
        "|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        x = med[mode]
        rate = "-" if mode == "without" else f"{x['messages_per_s']:.1f}"
        lines.append(f"| {label[mode]} | {x['compute_us_p50']:.1f} | {x['compute_us_p99']:.1f} "
                     f"| {x['late_us_p99']:.1f} | {x['deadline_misses']:g} | {rate} |")
    w, s, c = med["without"], med["websocket"], med["chromium"]
    dp99 = s["compute_us_p99"] - w["compute_us_p99"]
    lines += [
        "",
        f"Reading it: with the server feeding a client, the step's compute p99 moved by "
        f"{dp99:+.1f} us ({dp99 / w['compute_us_p99'] * 100:+.0f} %) and the lateness p99 from "
        f"{w['late_us_p99']:.0f} to {s['late_us_p99']:.0f} us: "
        + ("within this shared machine's run-to-run noise (10 %)"
           if abs(dp99) <= 0.1 * w["compute_us_p99"] else
           "the run with the dashboard was the faster one: no cost shows above the "
           "machine's noise" if dp99 < 0 else "a cost above the machine's noise (10 %)")
        + f". A browser drawing the page on the same {m['cores']}-core machine takes cores "
        f"from the loop: lateness p99 {c['late_us_p99']:.0f} us and {c['deadline_misses']:.0f} "
        "deadline misses in the run. On a small board, open the page on another computer "
        "(`--dashboard-address 0.0.0.0:8765`, or `kneectl dashboard --lsl` there).",
    ]
    lines.append("<!-- bench:end -->")
    return "\n".join(lines)


def write_doc(b: dict[str, Any]) -> None:
    text = DOC.read_text()
    block = render(b)
    a = text.index("<!-- bench:begin")
    e = text.index("<!-- bench:end -->") + len("<!-- bench:end -->")
    DOC.write_text(text[:a] + block + text[e:])


def main() -> None:
    b = measure()
    DOC_JSON.write_text(json.dumps(b, indent=1) + "\n")
    write_doc(b)
    print(render(b))
    print(f"wrote {DOC_JSON}, {DOC}, {SHOT}")


if __name__ == "__main__":
    if "--render" in sys.argv:  # the doc again from the JSON, no measuring
        write_doc(json.loads(DOC_JSON.read_text()))
    else:
        main()
