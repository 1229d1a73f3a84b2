"""The live dashboard: the log's live tail, the feed's messages, the server, the CLI, and the
page in a real headless browser (Debian's chromium driven by Playwright; skipped with the
reason where either is missing - ``.ci/run`` installs chromium).
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from kneectl.runtime.log import _NCOL, RunLog

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]


def _need_server() -> None:
    for mod in ("starlette", "uvicorn", "websockets"):
        pytest.importorskip(mod, reason=f"{mod} missing: pip install 'kneectl[dashboard]'")


# -- RunLog.tail ----------------------------------------------------------------------------
def _rows(log: RunLog, n: int, start: int) -> None:
    for i in range(start, start + n):
        v = np.zeros(_NCOL)
        v[0] = float(i)  # t: the row's index; the codes stay valid for the writer
        log.append(tuple(v), now=0.0)  # never flushed by time: only by a full block


def test_tail_returns_every_row_once_across_flushes(tmp_path: Path) -> None:
    log = RunLog(tmp_path, batch_rows=100, flush_s=1e9)
    seen: list[float] = []
    nxt, state, total = 0, None, 0
    for chunk in (30, 50, 70, 99, 1, 100, 45):  # fewer rows between reads than a block
        _rows(log, chunk, total)
        total += chunk
        first, rows, state = log.tail(nxt, state)
        assert first == nxt, "a gap although at most one flush happened between reads"
        nxt = first + rows.shape[0]
        seen += rows[:, 0].tolist()
    log.close()
    assert seen == [float(i) for i in range(total)]


def test_tail_reports_a_gap_when_blocks_were_flushed_unread(tmp_path: Path) -> None:
    log = RunLog(tmp_path, batch_rows=100, flush_s=1e9)
    first, rows, state = log.tail(0)
    assert rows.shape == (0, _NCOL)
    _rows(log, 20, 0)
    first, rows, state = log.tail(0, state)
    assert (first, rows.shape[0]) == (0, 20)
    _rows(log, 250, 20)  # three flushes: rows 100..199 were never in memory at a read
    first, rows, state = log.tail(20, state)
    log.close()
    assert first == 200 and rows[:, 0].tolist() == [float(i) for i in range(200, 270)]


def test_decimate_keeps_one_stride_across_calls() -> None:
    from kneectl.dashboard.feed import decimate

    x = np.arange(1000.0)[:, None]
    out, off = [], 0
    for a, b in ((0, 13), (13, 14), (14, 500), (500, 1000)):
        d, off = decimate(x[a:b], 1000.0, 100.0, off)
        out += d[:, 0].tolist()
    assert out == list(np.arange(0.0, 1000.0, 10.0))


def test_decimate_never_exceeds_the_plot_rate() -> None:
    from kneectl.dashboard.feed import decimate

    for rate in (250.0, 300.0, 500.0, 1000.0, 2000.0, 150.0):
        d, _ = decimate(np.zeros((int(rate), 1)), rate, 100.0)
        assert d.shape[0] <= 100, rate


# -- the feed on a real run -----------------------------------------------------------------
def test_feed_messages_are_the_logged_rows_decimated(tmp_path: Path) -> None:
    """Polled from the loop's thread (deterministic), the feed's traces are exactly every
    10th period of loop.parquet, and its state the last period's."""
    import pyarrow.parquet as pq

    from kneectl.dashboard.feed import LogFeed
    from kneectl.evaluation.closed_loop import run_closed_loop

    feed = LogFeed()
    msgs: list[dict[str, Any]] = []

    def status(*_a: Any) -> None:
        m = feed.poll()
        if m is not None:
            msgs.append(m)

    run_closed_loop(None, None, None, duration_s=6.0, out=tmp_path, status=status,
                    monitor=feed)
    m = feed.poll()  # the rows after the last status call
    if m is not None:
        msgs.append(m)
    tab = pq.read_table(tmp_path / "loop.parquet",
                        columns=["t", "knee_deg", "knee_desired_deg", "torque_nm"])
    t = tab.column("t").to_numpy()
    assert feed.rows_skipped == 0 and feed.rows_seen == t.size
    got_t = np.concatenate([m["t"] for m in msgs])
    np.testing.assert_allclose(got_t, np.round(t[::10], 3), atol=0)
    knee = np.concatenate([np.asarray(m["knee_deg"], dtype=float) for m in msgs])
    np.testing.assert_allclose(knee, np.round(tab.column("knee_deg").to_numpy()[::10], 2),
                               atol=0)
    assert feed.end is not None and feed.end["stop_reason"] == "duration"
    s = msgs[-1]["state"]
    assert s["portion"] in {"start-up", "STA", "BTW", "CTW", "ETW"}
    assert re.fullmatch(r"[0-9a-f]{10}", s["phase_hex"])
    assert s["calibrated"] is True and s["hazards_active"] == []
    loads = np.concatenate([np.asarray(m["load_prosthetic_bw"], dtype=float) for m in msgs])
    assert 0.3 < np.nanmax(loads) < 3.0  # body weights once calibrated (a person walking)


# -- the server -----------------------------------------------------------------------------
class _StubFeed:
    def __init__(self) -> None:
        self.hello: dict[str, Any] = {"type": "hello", "source": "stub", "running": True}
        self.end: dict[str, Any] | None = None
        self.n = 0

    def poll(self) -> dict[str, Any] | None:
        self.n += 1
        return {"type": "frames", "t": [self.n * 0.04], "state": {"n": self.n}}


def _get(url: str) -> tuple[int, bytes, str]:
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.status, r.read(), r.headers.get("content-type", "")


def test_server_serves_the_page_its_scripts_and_a_websocket() -> None:
    _need_server()
    from websockets.sync.client import connect

    from kneectl.dashboard.server import DashboardServer

    feed = _StubFeed()
    with DashboardServer(feed, "127.0.0.1", 0) as srv:
        status, body, ctype = _get(srv.url)
        assert status == 200 and b"uPlot.iife.min.js" in body and "text/html" in ctype
        for name in ("uPlot.iife.min.js", "uPlot.min.css", "dashboard.js", "dashboard.css"):
            assert _get(srv.url + "static/" + name)[0] == 200
        with connect(f"ws://127.0.0.1:{srv.port}/ws") as ws:
            assert json.loads(ws.recv(timeout=5))["type"] == "hello"
            ns = [json.loads(ws.recv(timeout=5))["state"]["n"] for _ in range(5)]
        assert ns == sorted(ns) and len(set(ns)) == 5
        feed.end = {"type": "end", "stop_reason": "duration"}
        time.sleep(0.2)
        state = json.loads(_get(srv.url + "api/state")[1])
        assert state["end"]["stop_reason"] == "duration" and state["latest"]["type"] == "frames"


def test_a_page_that_stops_reading_is_dropped_and_the_others_keep_going() -> None:
    """A stalled viewer (a dead Wi-Fi client) had frozen every page and the feed: now its
    queue fills, it is dropped, and the other pages go on getting messages."""
    _need_server()
    from websockets.sync.client import connect

    from kneectl.dashboard import server as srvmod

    class BigFeed(_StubFeed):
        def poll(self) -> dict[str, Any] | None:
            self.n += 1
            return {"type": "frames", "t": [self.n], "pad": "x" * 200_000,
                    "state": {"n": self.n}}

    with srvmod.DashboardServer(BigFeed(), "127.0.0.1", 0) as srv:
        url = f"ws://127.0.0.1:{srv.port}/ws"
        # a client that upgrades and then never reads a byte (the websockets client reads
        # in a thread of its own, so a raw socket)
        stalled = socket.socket()
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.connect(("127.0.0.1", srv.port))
        stalled.sendall(b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
                        b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                        b"Sec-WebSocket-Version: 13\r\n\r\n")
        with stalled, connect(url, max_size=None) as ok:
            deadline = time.monotonic() + 20
            got = 0
            while srv.dropped == 0 and time.monotonic() < deadline:
                ok.recv(timeout=5)
                got += 1
            assert srv.dropped == 1, "the stalled page was never dropped"
            n0 = json.loads(_get(srv.url + "api/state")[1])["latest"]["state"]["n"]
            for _ in range(10):
                ok.recv(timeout=5)
            n1 = json.loads(_get(srv.url + "api/state")[1])["latest"]["state"]["n"]
            assert n1 > n0 and got > srvmod.CLIENT_QUEUE / 2


def test_pages_beyond_the_cap_and_foreign_origins_are_refused() -> None:
    _need_server()
    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    from kneectl.dashboard import server as srvmod

    with srvmod.DashboardServer(_StubFeed(), "127.0.0.1", 0) as srv:
        url = f"ws://127.0.0.1:{srv.port}/ws"
        with pytest.raises((InvalidStatus, ConnectionClosed)), \
                connect(url, origin="http://evil.example") as ws:  # type: ignore[arg-type]
            ws.recv(timeout=5)
        pages = [connect(url) for _ in range(srvmod.MAX_CLIENTS)]
        try:
            for p in pages:
                p.recv(timeout=5)
            with pytest.raises((InvalidStatus, ConnectionClosed)), connect(url) as extra:
                extra.recv(timeout=5)
            assert srv.refused == 1
        finally:
            for p in pages:
                p.close()
        req = urllib.request.Request(srv.url, headers={"Host": "evil.example"})
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(req, timeout=5)


def test_a_port_in_use_is_a_one_line_error() -> None:
    _need_server()
    from kneectl.dashboard.server import DashboardServer
    from kneectl.errors import InputError

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    try:
        with pytest.raises(InputError, match="cannot listen there"):
            DashboardServer(_StubFeed(), "127.0.0.1", s.getsockname()[1])
    finally:
        s.close()


@pytest.mark.parametrize(("text", "want"), [(None, ("127.0.0.1", 8765)),
                                            ("0.0.0.0:9000", ("0.0.0.0", 9000)),
                                            (":0", ("127.0.0.1", 0)),
                                            ("localhost", ("localhost", 8765)),
                                            ("[::1]:80", ("::1", 80)),
                                            ("::1", ("::1", 8765)),
                                            ("[::1]", ("::1", 8765))])
def test_parse_address(text: str | None, want: tuple[str, int]) -> None:
    from kneectl.dashboard.server import parse_address

    assert parse_address(text) == want


def _kneectl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "kneectl.cli.app", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(("args", "needle"), [
    (["run", "--dashboard-address", ":0"], "--dashboard-address: only with --dashboard"),
    (["run", "--dashboard", "--dashboard-address", "h:port"], "the port is not a number"),
    (["run", "--dashboard", "--dashboard-address", ":70000"], "not in 0-65535"),
    (["dashboard", "--lsl", "no-such-stream-xyz", "--timeout", "0.5"], "no LSL stream"),
])
def test_dashboard_bad_options_are_one_line_errors(args: list[str], needle: str,
                                                   tmp_path: Path) -> None:
    if args[0] == "run":
        _need_server()
        args = [*args, "--out", str(tmp_path / "o")]
    else:
        pytest.importorskip("pylsl", reason="pip install 'kneectl[lsl]'")
    r = _kneectl(*args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


# -- LSL: the page attached to a running kneectl's state outlet -----------------------------
def test_lsl_feed_reads_kneectls_state_outlet() -> None:
    pylsl = pytest.importorskip("pylsl", reason="pip install 'kneectl[lsl]'")
    from kneectl.dashboard.feed import LslFeed
    from kneectl.devices.lsl import OUTLET_CHANNELS

    name = f"kneectl-dash-test-{os.getpid()}"
    info = pylsl.StreamInfo(name, "KneectlState", len(OUTLET_CHANNELS), pylsl.IRREGULAR_RATE,
                            pylsl.cf_double64, name)
    chans = info.desc().append_child("channels")
    for c in OUTLET_CHANNELS:
        chans.append_child("channel").append_child_value("label", c)
    outlet = pylsl.StreamOutlet(info)
    feed = LslFeed(name, timeout_s=5.0)
    col = {c: i for i, c in enumerate(OUTLET_CHANNELS)}
    deadline = time.monotonic() + 5
    msg = None
    while msg is None and time.monotonic() < deadline:
        for k in range(5):
            s = [0.0] * len(OUTLET_CHANNELS)
            s[col["setpoint_rad"]] = 0.5
            s[col["knee_angle_rad"]] = 0.25
            s[col["safe_state"]] = 1.0
            s[col["portion"]] = 2.0
            s[col["engaged"]] = 1.0
            s[col["cadence_steps_per_min"]] = 104.0
            outlet.push_sample(s, pylsl.local_clock() + k * 0.01)
        time.sleep(0.1)
        msg = feed.poll()
    assert msg is not None
    assert msg["state"]["portion"] == "CTW" and msg["state"]["safe"] is True
    assert msg["setpoint_deg"][-1] == pytest.approx(np.degrees(0.5), abs=0.01)
    assert msg["state"]["hazards_active"] is None  # the outlet carries none
    # the run stops: the page is told, not left showing the last values as live
    from kneectl.dashboard.feed import STREAM_STALE_S

    time.sleep(STREAM_STALE_S + 0.3)
    assert feed.poll() is None and feed.end is not None and not feed.hello["running"]
    del outlet


# -- the page in a real browser -------------------------------------------------------------
@pytest.fixture
def browser() -> Any:
    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright missing: pip install 'kneectl[dev]'")
    _need_server()
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


INJECT_AT_S = 9.0


def test_dashboard_in_chromium_updates_and_shows_the_injected_fault(browser: Any,
                                                                    tmp_path: Path) -> None:
    """A real-time run with --dashboard and a fault injected at 9 s: the page's plots get new
    points and redraw, and its hazards and safe state change when the fault comes."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "kneectl.cli.app", "run", "--dashboard", "--dashboard-address",
         "127.0.0.1:0", "--duration", "13", "--inject", f"out_of_range@{INJECT_AT_S:g}",
         "--no-status", "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        m = re.search(r"dashboard at (http://\S+)", line)
        assert m, f"no dashboard address: {line!r} {proc.stderr.read() if proc.stderr else ''}"
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        errors: list[str] = []
        page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.goto(m.group(1))
        page.wait_for_function("window.kneectlDashboard && window.kneectlDashboard.frames > 5",
                               timeout=20000)
        dash = "window.kneectlDashboard"
        p0, r0 = page.evaluate(f"[{dash}.points, {dash}.redraws]")
        page.wait_for_timeout(700)
        p1, r1 = page.evaluate(f"[{dash}.points, {dash}.redraws]")
        assert p1 > p0 and r1 > r0, "the plots did not update"
        assert page.locator("canvas").count() >= 4
        before = page.evaluate(f"{dash}.state")
        assert before["t_s"] < INJECT_AT_S, "the page connected too late to see the change"
        assert "sensor_out_of_range" not in before["hazards_started"]
        page.wait_for_function(
            f"{dash}.state && {dash}.state.hazards_started.includes('sensor_out_of_range')",
            timeout=20000)
        after = page.evaluate(f"{dash}.state")
        assert after["t_s"] >= INJECT_AT_S
        page.wait_for_function("document.getElementById('safe').dataset.safe === '1'",
                               timeout=5000)
        assert "SAFE STATE" in page.inner_text("#safe")
        page.wait_for_function(f"{dash}.end !== null", timeout=30000)
        assert "run ended" in page.inner_text("#end")
        assert errors == []
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""


# -- docs/dashboard.md ----------------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]


def test_dashboard_doc_states_the_codes_constants() -> None:
    from kneectl.dashboard.feed import PLOT_RATE_HZ, RATE_WINDOW_S
    from kneectl.dashboard.server import POLL_S

    text = (ROOT / "docs" / "dashboard.md").read_text()
    assert f"({round(1 / POLL_S)} messages a second)" in text
    assert f"over the last {RATE_WINDOW_S:g} s" in text
    assert f"at {PLOT_RATE_HZ:g} points a second" in text
    js = (ROOT / "src" / "kneectl" / "dashboard" / "static" / "dashboard.js").read_text()
    window_s = re.search(r"const WINDOW_S = (\d+);", js)
    assert window_s and f"The plots hold the last {window_s.group(1)} s" in text


def test_dashboard_doc_figures_are_the_benchmarks(
        bench_module: Callable[[str], ModuleType]) -> None:
    mod = bench_module("bench_dashboard")
    b = json.loads((ROOT / "docs" / "bench_dashboard.json").read_text())
    assert mod.render(b) in (ROOT / "docs" / "dashboard.md").read_text()
    assert set(b["median"]) == {"without", "websocket", "chromium"}
    assert (ROOT / "docs" / "dashboard.png").stat().st_size > 10_000
