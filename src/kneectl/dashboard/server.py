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
import contextlib
import json
import socket
import threading
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlsplit

from kneectl.errors import InputError

__all__ = ["POLL_S", "DashboardServer", "Feed", "parse_address"]

POLL_S = 0.04  # the feed is polled and sent at 25 Hz
MAX_CLIENTS = 8  # pages served at once: every one costs the control loop's interpreter time
CLIENT_QUEUE = 50  # messages (2 s) a page may fall behind before it is dropped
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
    if text.startswith("[") and text.endswith("]"):  # [::1]: an IPv6 host, default port
        return text[1:-1], DEFAULT_PORT
    if text.count(":") > 1 and not text.startswith("["):  # ::1, fe80::1: a bare IPv6 host
        return text, DEFAULT_PORT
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
        self._clients: dict[Any, asyncio.Queue[str]] = {}
        self.refused = 0  # pages turned away (MAX_CLIENTS)
        self.dropped = 0  # pages dropped for not reading
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        """The page's address (on a wildcard address: this machine's loopback one; other
        computers use this machine's name or address)."""
        host = {"0.0.0.0": "127.0.0.1", "::": "::1"}.get(str(self.host), str(self.host))
        host = f"[{host}]" if ":" in host else host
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
            # a page of another site open in the same browser may not read the gait
            origin = websocket.headers.get("origin")
            if origin is not None and urlsplit(origin).netloc != websocket.headers.get("host"):
                await websocket.close(code=1008)
                return
            if len(self._clients) >= MAX_CLIENTS:  # each costs the loop's interpreter time
                self.refused += 1
                await websocket.close(code=1013)
                return
            await websocket.accept()
            queue: asyncio.Queue[str] = asyncio.Queue(maxsize=CLIENT_QUEUE)
            for m in (self.feed.hello, self.latest, self.feed.end):
                if m is not None:
                    queue.put_nowait(json.dumps(m))
            self._clients[websocket] = queue
            sender = asyncio.create_task(self._send(websocket, queue))
            try:
                while True:  # the page sends nothing; this notices it leave
                    got = await websocket.receive()
                    if got.get("type") == "websocket.disconnect":
                        break
            except (WebSocketDisconnect, RuntimeError):
                pass
            finally:
                self._clients.pop(websocket, None)
                sender.cancel()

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

        from starlette.middleware import Middleware
        from starlette.middleware.trustedhost import TrustedHostMiddleware

        # a name that is not this server's (DNS rebinding) is refused; on a wildcard
        # address any name may reach it, as asked
        wildcard = self.host in ("0.0.0.0", "::")
        hosts = ["*"] if wildcard else [str(self.host), "localhost", "127.0.0.1", "::1",
                                        f"[{self.host}]"]
        return Starlette(routes=[Route("/", page), Route("/api/state", state),
                                 WebSocketRoute("/ws", ws),
                                 Mount("/static", StaticFiles(directory=STATIC))],
                         middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts)],
                         lifespan=lifespan)

    async def _broadcast(self, msg: dict[str, Any]) -> None:
        """Queue ``msg`` (encoded once) for every page; a page whose queue is full - it has
        stopped reading - is dropped, so that it holds up neither the others nor the feed."""
        text = json.dumps(msg)
        for c, q in list(self._clients.items()):
            try:
                q.put_nowait(text)
            except asyncio.QueueFull:
                self._clients.pop(c, None)
                self.dropped += 1
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(c.close(code=1008), 0.5)
        self.messages_sent += 1

    @staticmethod
    async def _send(websocket: Any, queue: asyncio.Queue[str]) -> None:
        with contextlib.suppress(Exception):  # the page went away: its handler ends it
            while True:
                await websocket.send_text(await queue.get())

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
