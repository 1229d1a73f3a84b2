"""The dashboard's web server: one page, its scripts, and a WebSocket of the feed's messages.

An ASGI app (starlette) served by uvicorn in a daemon thread with its own asyncio loop, so the
control loop's thread only shares the interpreter with it: the server wakes every
:data:`POLL_S` (25 Hz), polls the feed (:mod:`kneectl.dashboard.feed`), and sends the message
to every connected page. Why these: starlette and uvicorn are the small, well-kept ASGI pair
(an app of four routes, WebSockets through the ``websockets`` package), with no framework
around them; the page's plots are uPlot (MIT, 50 kB, shipped in ``static/``), which redraws
thousands of points at 25 Hz on a small board's browser where SVG-based libraries do not.

Routes: ``/`` (the page), ``/static/...`` (uPlot, the page's script and style), ``/ws`` (a
``hello`` message with the run's facts, then ``frames`` messages, then ``end`` when the run
stopped), ``/api/state`` (the latest ``frames`` message and the hello, JSON: for scripts and
tests without a browser).

Needs ``kneectl[dashboard]``; imported only when ``--dashboard`` is given.
"""

from __future__ import annotations

import asyncio
import socket
import threading
from pathlib import Path
from typing import Any, Protocol

from kneectl.errors import InputError

__all__ = ["POLL_S", "DashboardServer", "Feed", "parse_address"]

POLL_S = 0.04  # the feed is polled and sent at 25 Hz
STATIC = Path(__file__).with_name("static")
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class Feed(Protocol):
    hello: dict[str, Any]
    end: dict[str, Any] | None

    def poll(self) -> dict[str, Any] | None: ...


def parse_address(text: str | None, option: str = "--dashboard-address") -> tuple[str, int]:
    """``HOST:PORT``, ``HOST`` or ``:PORT`` (or None/empty: the defaults, 127.0.0.1:8765);
    port 0 picks a free port; ``option`` names the option in the errors."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(DEFAULT_PORT)
    host = host.strip("[]") or DEFAULT_HOST
    try:
        p = int(port)
    except ValueError:
        raise InputError(f"{option} {text!r}: the port is not a number "
                         "(HOST:PORT, e.g. 127.0.0.1:8765)") from None
    if not 0 <= p <= 65535:
        raise InputError(f"{option} {text!r}: port {p} is not in 0-65535")
    return host, p


class DashboardServer:
    """Serve ``feed`` on ``host:port`` from a daemon thread (a context manager: started on
    enter, stopped on exit; the socket is bound at construction, so a port in use is a
    one-line error before the run starts)."""

    def __init__(self, feed: Feed, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 option: str = "--dashboard-address") -> None:
        self.feed = feed
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))
        except OSError as exc:  # in use, not an address of this machine, unknown name
            self._sock.close()
            raise InputError(f"{option} {host}:{port}: cannot listen there: "
                             f"{exc.strerror or exc}") from None
        self._sock.listen(16)
        self.host, self.port = self._sock.getsockname()[:2]
        self.latest: dict[str, Any] | None = None
        self.messages_sent = 0
        self._clients: set[Any] = set()
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in str(self.host) else self.host
        return f"http://{host}:{self.port}/"

    # -- the app ----------------------------------------------------------------------------
    def _app(self) -> Any:
        from starlette.applications import Starlette
        from starlette.responses import FileResponse, JSONResponse
        from starlette.routing import Mount, Route, WebSocketRoute
        from starlette.staticfiles import StaticFiles
        from starlette.websockets import WebSocket, WebSocketDisconnect

        async def page(_request: Any) -> Any:
            return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

        async def state(_request: Any) -> Any:
            return JSONResponse({"hello": self.feed.hello, "latest": self.latest,
                                 "end": self.feed.end, "messages_sent": self.messages_sent})

        async def ws(websocket: WebSocket) -> None:
            await websocket.accept()
            await websocket.send_json(self.feed.hello)
            if self.latest is not None:
                await websocket.send_json(self.latest)
            if self.feed.end is not None:
                await websocket.send_json(self.feed.end)
            self._clients.add(websocket)
            try:
                while True:  # the page sends nothing; this notices it leave
                    await websocket.receive_text()
            except WebSocketDisconnect:
                pass
            finally:
                self._clients.discard(websocket)

        async def pump() -> None:
            ended = False
            hello_running = bool(self.feed.hello.get("running"))
            while True:
                await asyncio.sleep(POLL_S)
                try:
                    msg = self.feed.poll()
                except Exception as exc:  # the page says so; the run goes on
                    msg = {"type": "error", "detail": f"{type(exc).__name__}: {exc}"}
                out: list[dict[str, Any]] = []
                if bool(self.feed.hello.get("running")) != hello_running:
                    hello_running = not hello_running
                    out.append(self.feed.hello)
                if msg is not None:
                    if msg.get("type") == "frames":
                        self.latest = msg
                    out.append(msg)
                if self.feed.end is not None and not ended:
                    ended = True
                    out.append(self.feed.end)
                for m in out:
                    await self._broadcast(m)

        from contextlib import asynccontextmanager

        @asynccontextmanager
        async def lifespan(_app: Any) -> Any:
            task = asyncio.create_task(pump())
            try:
                yield
            finally:
                task.cancel()

        return Starlette(routes=[Route("/", page), Route("/api/state", state),
                                 WebSocketRoute("/ws", ws),
                                 Mount("/static", StaticFiles(directory=STATIC))],
                         lifespan=lifespan)

    async def _broadcast(self, msg: dict[str, Any]) -> None:
        for c in list(self._clients):
            try:
                await c.send_json(msg)
            except Exception:  # a page that went away
                self._clients.discard(c)
        self.messages_sent += 1

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> DashboardServer:
        import uvicorn
        from uvicorn.config import WS_PROTOCOLS

        # websockets' own sans-I/O protocol where this uvicorn has it (0.35+; the legacy
        # one is deprecated in websockets 14)
        ws = "websockets-sansio" if "websockets-sansio" in WS_PROTOCOLS else "websockets"
        config = uvicorn.Config(self._app(), log_level="warning", ws=ws, lifespan="on",
                                access_log=False)
        self._server = uvicorn.Server(config)

        def serve() -> None:
            try:
                self._server.run(sockets=[self._sock])
            except BaseException as exc:  # reported by start()
                self._error = exc
            finally:
                self._started.set()

        self._thread = threading.Thread(target=serve, name="kneectl-dashboard", daemon=True)
        self._thread.start()
        while not self._started.wait(0.02):
            if self._server.started:
                break
        if self._error is not None:
            raise InputError(f"{self.url}: the dashboard's server did not start: "
                             f"{self._error}")
        return self

    def stop(self, linger_s: float = 0.0) -> None:
        """Stop serving (after ``linger_s`` s, so that open pages get the ``end``)."""
        if self._server is None or self._thread is None:
            self._sock.close()
            return
        if linger_s > 0:
            self._thread.join(linger_s)
        self._server.should_exit = True
        self._thread.join(5.0)
        self._sock.close()

    def __enter__(self) -> DashboardServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()
