"""The status page's server: one 127.0.0.1 port for the page's files and its live WebSocket.

  GET /             index.html          GET /app.js, /style.css   the page's code
  GET /state.json   the current statuses and change log (for scripts, curl)
  GET /ws           WebSocket: `LiveStatus.hello()` on connect, then its updates
Everything is read from fault_monitor/dashboards/static/, shipped with the package; the
page loads nothing from anywhere else. The page sends nothing the server needs; anything
a client does send is counted, logged (a few lines per client at most) and ignored. A
client that cannot keep up is disconnected; the page reconnects and starts from a fresh
hello, so it never shows a log with a hole in it.
"""

from __future__ import annotations

import asyncio
import http
import json
from pathlib import Path

from websockets.asyncio.server import ServerConnection, broadcast, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from fault_monitor.dashboards.event_loop import Log, LoopThread
from fault_monitor.dashboards.live_status import LiveStatus

STATIC_DIR = Path(__file__).resolve().parent / "static"
FILES = {"/": ("index.html", "text/html; charset=utf-8"),
         "/index.html": ("index.html", "text/html; charset=utf-8"),
         "/app.js": ("app.js", "text/javascript; charset=utf-8"),
         "/style.css": ("style.css", "text/css; charset=utf-8")}
MAX_CLIENT_BUFFER = 4 << 20
PROBLEMS_LOGGED_PER_CLIENT = 5


class StatusPageServer:
    def __init__(self, live: LiveStatus, port: int, log: Log, update_period_s: float = 0.1,
                 static_dir: Path = STATIC_DIR) -> None:
        self.live = live
        self.requested_port = port
        self.log = log
        self.update_period_s = update_period_s
        self.static_dir = static_dir
        self.clients: set[ServerConnection] = set()
        self.problems = 0
        self.port = 0
        self._runtime = LoopThread("status_page")
        self._server = None
        self._ticker: asyncio.Task | None = None

    def client_count(self) -> int:
        return len(self.clients)

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Bind 127.0.0.1:port (0: any free port; see .port). Raises OSError if it is taken."""
        missing = [name for name, _ in FILES.values() if not (self.static_dir / name).is_file()]
        if missing:
            raise FileNotFoundError(f"status page files missing from {self.static_dir}: {sorted(set(missing))}")
        self._runtime.start()

        async def open_server():
            server = await serve(self._on_client, "127.0.0.1", self.requested_port,
                                 process_request=self._on_http, max_size=1 << 16, compression=None,
                                 ping_interval=20, ping_timeout=20)
            self._ticker = asyncio.create_task(self._tick())
            return server
        try:
            self._server = self._runtime.run(open_server)
        except OSError:
            self._runtime.stop()
            raise
        self.port = int(next(iter(self._server.sockets)).getsockname()[1])

    def stop(self) -> None:
        if self._server is not None:
            async def shutdown() -> None:
                if self._ticker is not None:
                    self._ticker.cancel()
                self._server.close()  # close frames (1001) to every page
                try:
                    await asyncio.wait_for(self._server.wait_closed(), 2.0)
                except asyncio.TimeoutError:  # a page that does not answer the close: cut it off
                    for connection in list(self.clients):
                        connection.transport.abort()
                    try:
                        await asyncio.wait_for(self._server.wait_closed(), 2.0)
                    except asyncio.TimeoutError:
                        pass
            try:
                self._runtime.run(shutdown, timeout=6.0)
            except (RuntimeError, TimeoutError, asyncio.TimeoutError):
                pass
            self._server = None
        self._runtime.stop()

    # -- HTTP ---------------------------------------------------------------------------
    def _on_http(self, connection: ServerConnection, request: Request) -> Response | None:
        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None  # go on with the WebSocket handshake
        if path == "/state.json":
            return _response(http.HTTPStatus.OK, "application/json", json.dumps(self.live.snapshot()).encode())
        if path in FILES:
            name, content_type = FILES[path]
            return _response(http.HTTPStatus.OK, content_type, (self.static_dir / name).read_bytes())
        return _response(http.HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8",
                         f"{path[:200]} is not part of the fault_monitor status page; open /\n".encode())

    # -- WebSocket ----------------------------------------------------------------------
    async def _on_client(self, connection: ServerConnection) -> None:
        peer = "%s:%s" % connection.remote_address[:2]
        self.clients.add(connection)
        self.log.info(f"status page client {peer} connected ({len(self.clients)} open)")
        problems = 0
        try:
            await connection.send(json.dumps(self.live.hello()))
            async for message in connection:
                problems += 1
                self.problems += 1
                if problems <= PROBLEMS_LOGGED_PER_CLIENT:
                    self.log.warning(f"status page client {peer} sent {len(message)} unexpected bytes/chars "
                                     "(the page only listens); ignored")
        except ConnectionClosed:
            pass
        finally:
            self.clients.discard(connection)
            self.log.info(f"status page client {peer} disconnected ({len(self.clients)} open)")

    async def _tick(self) -> None:
        while True:
            await asyncio.sleep(self.update_period_s)
            try:
                self._send_updates()
            except Exception as exc:  # a bad update must not stop the page
                self.log.error(f"status page update failed: {type(exc).__name__}: {exc}")

    def _send_updates(self) -> None:
        updates = self.live.updates()
        if not updates or not self.clients:
            return
        for connection in list(self.clients):
            if connection.transport.get_write_buffer_size() > MAX_CLIENT_BUFFER:
                self.log.warning(f"status page client {connection.remote_address[0]} is not keeping up; "
                                 "disconnecting it (the page reconnects)")
                self.clients.discard(connection)
                connection.transport.abort()
        for update in updates:
            broadcast(self.clients, json.dumps(update, separators=(",", ":")))


def _response(status: http.HTTPStatus, content_type: str, body: bytes) -> Response:
    headers = Headers([("Content-Type", content_type), ("Content-Length", str(len(body))),
                       ("Cache-Control", "no-cache"), ("X-Content-Type-Options", "nosniff")])
    return Response(status.value, status.phrase, headers, body)
