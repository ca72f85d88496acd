"""The status page's server: one 127.0.0.1 port for the page's files and its live WebSocket.

  GET /             index.html          GET /app.js, /style.css   the page's code
  GET /state.json   the current statuses and change log (for scripts, curl)
  GET /ws           WebSocket: `LiveStatus.hello()` on connect, then its updates
Everything is read from fault_monitor/dashboards/static/, shipped with the package; the
page loads nothing from anywhere else.

Every request is checked first (access.AccessPolicy: Host, Origin, max_connections, counted
by incidents.IncidentLog; a TCP connection takes its place at the cap as soon as it opens).
The page sends nothing the server needs: a text message from a client is counted, logged (a
few lines per client at most) and ignored; a binary one ends the connection with 1003, the
RFC 6455 code for data an endpoint does not accept; invalid UTF-8 ends it with 1007 (websockets
does that). A client that cannot keep up is disconnected; the page reconnects and starts from
a fresh hello, so it never shows a log with a hole in it.

The 1 kHz joint streams are not fed by ROS callbacks: while a page is open the node attaches
its raw readers (`attach_streams`) and the loop takes their newest messages every
`sample_period_s` (the fused chart's rate), so the ROS executor does no work per sample.
"""

from __future__ import annotations

import asyncio
import functools
import http
import json
from collections.abc import Callable
from pathlib import Path

from websockets.asyncio.server import ServerConnection, broadcast, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode
from websockets.http11 import Request, Response

from fault_monitor.dashboards.access import AccessPolicy
from fault_monitor.dashboards.event_loop import Log, LoopThread, Periodic
from fault_monitor.dashboards.incidents import SUMMARY_PERIOD_S, ConnectionGate, IncidentLog
from fault_monitor.dashboards.live_status import LiveStatus

STATIC_DIR = Path(__file__).resolve().parent / "static"
FILES = {"/": ("index.html", "text/html; charset=utf-8"),
         "/index.html": ("index.html", "text/html; charset=utf-8"),
         "/app.js": ("app.js", "text/javascript; charset=utf-8"),
         "/style.css": ("style.css", "text/css; charset=utf-8")}
MAX_CLIENT_BUFFER = 4 << 20
PROBLEMS_LOGGED_PER_CLIENT = 5
HANDSHAKE_TIMEOUT_S = 10.0
VIOLATION_CODES = (CloseCode.PROTOCOL_ERROR, CloseCode.INVALID_DATA, CloseCode.MESSAGE_TOO_BIG)
Take = Callable[[], list[tuple[bytes, int]]]   # ros_topics.RawReader.take_all


class _GatedConnection(ServerConnection):
    """A connection that takes its place at the cap when the TCP connection opens.

    One that ends before a complete request is counted as idle or invalid.
    """

    def __init__(self, page: "StatusPageServer", *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.page = page
        self.admitted = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        self.admitted = self.page.gate.enter()

    def connection_lost(self, exc: Exception | None) -> None:
        super().connection_lost(exc)
        if self.admitted:
            self.page.gate.leave()
            self.admitted = False
        if getattr(self, "request", None) is None:
            peer = "%s:%s" % (self.remote_address or ("?", 0))[:2]
            failure = self.protocol.handshake_exc
            if failure is None or isinstance(failure.__cause__, EOFError):  # silent until closed or timed out
                self.page.incidents.note("idle", f"{peer}: no complete request within "
                                                 f"{self.page.handshake_timeout_s:g} s")
            else:
                cause = f": {failure.__cause__}" if failure.__cause__ else ""
                self.page.incidents.note("request", f"{peer}: not a valid request ({failure}{cause})")


class StatusPageServer:
    def __init__(self, live: LiveStatus, port: int, log: Log, update_period_s: float = 0.1,
                 static_dir: Path = STATIC_DIR, policy: AccessPolicy | None = None, sample_period_s: float = 0.02,
                 handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S, incident_period_s: float = SUMMARY_PERIOD_S) -> None:
        self.live = live
        self.requested_port = port
        self.log = log
        self.update_period_s = update_period_s
        self.static_dir = static_dir
        self.policy = policy or AccessPolicy()
        self.handshake_timeout_s = handshake_timeout_s
        self.clients: set[ServerConnection] = set()
        self.problems = 0
        self.port = 0
        self._runtime = LoopThread("status_page")
        self.gate = ConnectionGate(self.policy.max_connections)
        self.incidents = IncidentLog(log, "status page", incident_period_s, self._runtime.loop.call_later)
        self._streams: tuple[Take, Take] | None = None
        self._sampler = Periodic(self._runtime.loop, sample_period_s, self._sample, self._failed("sampling"))
        self._updater = Periodic(self._runtime.loop, update_period_s, self._send_updates, self._failed("update"))
        self._server = None

    def client_count(self) -> int:
        return len(self.clients)

    def counters(self) -> dict[str, int]:
        return {"viewers": len(self.clients), "open_connections": self.gate.open, "problems": self.problems,
                "sampling_errors": self._sampler.errors, "update_errors": self._updater.errors} \
            | self.incidents.counters()

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Bind 127.0.0.1:port (0: any free port; see .port). Raises OSError if it is taken."""
        missing = [name for name, _ in FILES.values() if not (self.static_dir / name).is_file()]
        if missing:
            raise FileNotFoundError(f"status page files missing from {self.static_dir}: {sorted(set(missing))}")
        self._runtime.start()

        async def open_server():
            server = await serve(self._on_client, "127.0.0.1", self.requested_port,
                                 process_request=self._on_request, max_size=1 << 16, compression=None,
                                 ping_interval=20, ping_timeout=20, open_timeout=self.handshake_timeout_s,
                                 create_connection=functools.partial(_GatedConnection, self))
            self._updater.start()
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
                self._sampler.stop()
                self._updater.stop()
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

    # -- the joint streams (any thread) ---------------------------------------------------
    def attach_streams(self, states: Take, commands: Take) -> None:
        """Take /joint_states and /joint_commands from these readers while attached."""
        self._runtime.call(self._set_streams, (states, commands))

    def detach_streams(self) -> None:
        self._runtime.call(self._set_streams, None)

    def _set_streams(self, streams: tuple[Take, Take] | None) -> None:
        self._streams = streams
        if streams is None:
            self._sampler.stop()
        else:
            self._sampler.start()

    def _sample(self) -> None:
        if self._streams is not None:
            states, commands = self._streams
            for cdr, _ in commands():
                self.live.on_joint_commands(cdr)
            for cdr, _ in states():
                self.live.on_joint_states(cdr)

    def _failed(self, what: str) -> Callable[[Exception], None]:
        def report(exc: Exception) -> None:  # one bad update must not stop the page (Periodic goes on)
            self.log.error(f"status page {what} failed: {type(exc).__name__}: {exc} (logged once; counted as "
                           f"{what}_errors)")
        return report

    # -- HTTP ---------------------------------------------------------------------------
    def _on_request(self, connection: _GatedConnection, request: Request) -> Response | None:
        refusal = self.policy.check(request.headers, connection.admitted)
        if refusal is not None:
            self.incidents.note(refusal.reason, f"{'%s:%s' % connection.remote_address[:2]}: {refusal.status.value} "
                                f"{refusal.text}")
            response = connection.respond(refusal.status, refusal.text + "\n")
            for name, value in refusal.headers:
                response.headers[name] = value
            return response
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
        try:
            await connection.send(json.dumps(self.live.hello()))
            await self._listen(connection, peer)
        except ConnectionClosed as closed:  # websockets failed it: 1002 framing, 1007 not UTF-8, 1009 too big
            if closed.sent is not None and closed.sent.code in VIOLATION_CODES:
                self.incidents.note("protocol", f"status page client {peer}: closed with {closed.sent.code} "
                                                f"({closed.sent.reason})")
        finally:
            self.clients.discard(connection)
            self.log.info(f"status page client {peer} disconnected ({len(self.clients)} open)")

    async def _listen(self, connection: ServerConnection, peer: str) -> None:
        problems = 0
        async for message in connection:
            self.problems += 1
            if isinstance(message, bytes):
                self.incidents.note("protocol", f"status page client {peer} sent a binary message; closed with "
                                                "1003 (the page accepts none)")
                await connection.close(CloseCode.UNSUPPORTED_DATA, "this server accepts no binary messages")
                return
            problems += 1
            if problems <= PROBLEMS_LOGGED_PER_CLIENT:
                self.log.warning(f"status page client {peer} sent {len(message)} unexpected chars "
                                 "(the page only listens); ignored")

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
