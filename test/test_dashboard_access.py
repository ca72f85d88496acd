"""Who may talk to the dashboards: Host and Origin checks, the connection cap, idle sockets, close codes.

The policy on its own, then both real servers (the bridge's FoxgloveServer and the status
page's StatusPageServer) on 127.0.0.1, reached over real sockets with the bytes a
DNS-rebinding page, a cross-site page, a port scanner or a broken client would send.
"""

import asyncio
import http
import socket
import time

import pytest
import websockets

from dashboard_wire import (body_of, client_frame, exchange, get_request, recorded_logger, status_code,
                            upgrade_request, wait_until)

from fault_monitor.dashboards.access import VIEWER_ORIGINS, AccessPolicy, RequestHead, host_name
from fault_monitor.dashboards.foxglove_server import FoxgloveServer
from fault_monitor.dashboards.incidents import IncidentLog
from fault_monitor.dashboards.live_status import LiveStatus
from fault_monitor.dashboards.status_page_server import StatusPageServer
from fault_monitor.fusion import Fusion


# -- the policy ---------------------------------------------------------------------------
@pytest.mark.parametrize("authority, expected", [
    ("127.0.0.1:8080", "127.0.0.1"), ("LocalHost", "localhost"), ("[::1]:8765", "[::1]"),
    ("evil.example:8080", "evil.example"), ("localhost:http", None), ("[::1", None), ("::1", None), ("", None),
])
def test_host_names_are_read_without_their_port(authority, expected):
    assert host_name(authority) == expected


def headers(**values: str) -> dict[str, str]:
    return RequestHead.parse(("GET / HTTP/1.1\r\n" + "".join(f"{k.replace('_', '-')}: {v}\r\n"
                                                             for k, v in values.items()) + "\r\n").encode()).headers


@pytest.mark.parametrize("request_headers, expected", [
    ({"Host": "127.0.0.1:8765"}, None),
    ({"Host": "localhost:9000"}, None),                               # an ssh tunnel to another local port
    ({"Host": "[::1]:8765", "Origin": "http://localhost:3000"}, None),
    ({"Host": "127.0.0.1:8765", "Origin": "https://app.foxglove.dev"}, None),
    ({"Host": "127.0.0.1:8765", "Origin": "file://"}, None),          # Foxglove / Lichtblick desktop (Electron)
    ({}, (400, "request")),
    ({"Host": "evil.example:8765"}, (403, "host")),                   # DNS rebinding
    ({"Host": "127.0.0.1:8765", "Origin": "https://evil.example"}, (403, "origin")),
    ({"Host": "127.0.0.1:8765", "Origin": "null"}, (403, "origin")),   # sandboxed frame of any site
    ({"Host": "127.0.0.1:8765", "Origin": "http://localhost.evil.example"}, (403, "origin")),
])
def test_policy_decides_on_host_then_origin(request_headers, expected):
    policy = AccessPolicy(allowed_origins=VIEWER_ORIGINS)
    refusal = policy.check(headers(**request_headers))
    if expected is None:
        assert refusal is None, refusal
    else:
        assert (refusal.status.value, refusal.reason) == expected, refusal


def test_policy_extras_and_the_cap():
    policy = AccessPolicy(["localhost", "127.0.0.1", "robot.lan"], ["null"], max_connections=2)
    assert policy.check(headers(Host="robot.lan")) is None
    assert policy.check(headers(Host="robot.lan:8080", Origin="http://robot.lan:8080")) is None
    assert policy.check(headers(Host="127.0.0.1", Origin="null")) is None
    assert policy.check(headers(Host="[::1]:80")).reason == "host"       # no longer listed
    full = policy.check(headers(Host="127.0.0.1:1"), admitted=False)
    assert full.status == http.HTTPStatus.SERVICE_UNAVAILABLE and full.headers == [("Retry-After", "5")]
    assert "max_connections" in full.text


def test_request_heads_parse_and_name_their_subprotocols():
    head = (b"GET /x HTTP/1.1\r\nHost: x\r\nsec-websocket-protocol: foxglove.sdk.v1 , foxglove.websocket.v1\r\n"
            b"Sec-WebSocket-Protocol: other\r\n\r\n")
    request = RequestHead.parse(head)
    assert (request.method, request.target, request.headers.get("HOST")) == ("GET", "/x", "x")
    assert request.offered_subprotocols() == ["foxglove.sdk.v1", "foxglove.websocket.v1", "other"]
    assert RequestHead.parse(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n").offered_subprotocols() == []
    for garbage in (b"\x16\x03\x01\x02\x00\r\n\r\n", b"GET /\r\n\r\n", b"GET / HTTP/1.1\r\nno colon\r\n\r\n"):
        assert RequestHead.parse(garbage) is None, garbage


def test_incidents_are_counted_each_and_logged_once_per_period():
    log, lines = recorded_logger("incidents")
    now = [100.0]
    later: list = []
    incidents = IncidentLog(log, "test server", period_s=30.0, call_later=lambda delay, fn: later.append((delay, fn)),
                            clock=lambda: now[0])
    for n in range(50):
        incidents.note("host", f"peer {n}: Host 'evil.example'")
    incidents.note("idle", "peer 50: no request")
    assert len(lines.lines) == 1 and "peer 0: Host 'evil.example'" in lines.lines[0]
    [(delay, flush)] = later                       # one summary armed, not one per incident
    now[0] += delay
    flush()
    assert len(lines.lines) == 2
    assert "50 connections refused or closed in the last 30 s (49 wrong Host, 1 no request in time)" in lines.lines[1]
    assert incidents.counters()["refused_host"] == 50 and incidents.counters()["idle_closed"] == 1
    with pytest.raises(ValueError, match="unknown incident kind"):
        incidents.note("nonsense", "")


# -- both servers, over real sockets --------------------------------------------------------
class Door:
    """One running server with what a test needs of it."""

    def __init__(self, kind: str, max_connections: int = 16, period_s: float = 1.0) -> None:
        self.kind = kind
        self.log, self.lines = recorded_logger(f"door.{kind}")
        policy = AccessPolicy(allowed_origins=VIEWER_ORIGINS if kind == "bridge" else (),
                              max_connections=max_connections)
        if kind == "bridge":
            self.server = FoxgloveServer("test", 0, self.log, serve_sdk=False, policy=policy, handshake_timeout_s=1.0,
                                         incident_period_s=period_s)
            self.ws_path, self.subprotocol = "/", "foxglove.websocket.v1"
        else:
            live = LiveStatus(Fusion(), None, "defaults", fused_rate_hz=50.0)
            self.server = StatusPageServer(live, 0, self.log, policy=policy, handshake_timeout_s=1.0,
                                           incident_period_s=period_s)
            self.ws_path, self.subprotocol = "/ws", None
        self.server.start()
        self.port = self.server.port

    def upgrade(self, **kwargs) -> bytes:
        return upgrade_request(self.port, self.ws_path, subprotocol=self.subprotocol, **kwargs)

    def counters(self) -> dict[str, int]:
        return self.server.counters()


@pytest.fixture(params=["bridge", "page"])
def door(request):
    opened = Door(request.param)
    yield opened
    opened.server.stop()


def test_a_dns_rebinding_page_is_refused_by_its_host_header(door):
    rebinding = exchange(door.port, get_request(door.port, "/state.json", host=f"evil.example:{door.port}"))
    assert status_code(rebinding) == 403 and "allowed_hosts" in body_of(rebinding)
    upgrade = exchange(door.port, door.upgrade(host=f"evil.example:{door.port}"), timeout=3)
    assert status_code(upgrade) == 403
    local = exchange(door.port, door.upgrade(host=f"localhost:{door.port}"), headers_only=True, timeout=10)
    assert status_code(local) == 101
    assert wait_until(lambda: door.counters()["refused_host"] == 2)


def test_websockets_from_other_sites_are_refused_and_from_local_pages_served(door):
    assert status_code(exchange(door.port, door.upgrade(origin="https://evil.example"))) == 403
    assert status_code(exchange(door.port, door.upgrade(origin="null"))) == 403
    for allowed in ("http://localhost:3000", f"http://127.0.0.1:{door.port}", None):
        accepted = exchange(door.port, door.upgrade(origin=allowed), headers_only=True, timeout=10)
        assert status_code(accepted) == 101, allowed
    foxglove_app = status_code(exchange(door.port, door.upgrade(origin="https://app.foxglove.dev"),
                                        headers_only=True, timeout=10))
    assert foxglove_app == (101 if door.kind == "bridge" else 403)   # the page serves its own page only
    assert wait_until(lambda: door.counters()["refused_origin"] == (2 if door.kind == "bridge" else 3))


def test_past_max_connections_a_request_gets_503_and_idle_sockets_are_closed_and_counted():
    for kind in ("bridge", "page"):
        door = Door(kind, max_connections=3)
        try:
            idle = [socket.create_connection(("127.0.0.1", door.port)) for _ in range(3)]
            assert wait_until(lambda: door.counters()["open_connections"] == 3)
            refused = exchange(door.port, door.upgrade())
            assert status_code(refused) == 503 and b"Retry-After: 5" in refused
            assert "max_connections" in body_of(refused)
            # the idle ones are cut off after the handshake timeout (1 s here), counted, and free their places
            assert all(sock.recv(1) == b"" for sock in idle)
            assert wait_until(lambda: door.counters()["idle_closed"] == 3 and door.counters()["open_connections"] == 0)
            assert status_code(exchange(door.port, door.upgrade(), headers_only=True, timeout=10)) == 101
            assert door.counters()["refused_capacity"] == 1
        finally:
            for sock in idle:
                sock.close()
            door.server.stop()


@pytest.mark.parametrize("kind", ["bridge", "page"])
def test_refused_and_idle_connections_do_not_write_a_log_line_each(kind):
    door = Door(kind, period_s=6.0)   # longer than the 25 refusals take on a starved machine
    try:
        refuse_and_probe(door)
    finally:
        door.server.stop()


def refuse_and_probe(door: Door) -> None:
    for _ in range(20):
        assert status_code(exchange(door.port, door.upgrade(host="evil.example"))) == 403
    for _ in range(5):
        socket.create_connection(("127.0.0.1", door.port)).close()   # a port scan: connect, say nothing
    assert wait_until(lambda: door.counters()["refused_host"] == 20 and door.counters()["idle_closed"] == 5)
    assert len(door.lines.lines) == 1 and "evil.example" in door.lines.lines[0]   # the first one at once
    assert wait_until(lambda: len(door.lines.lines) >= 2, 30)        # and a summary a period later
    time.sleep(0.5)                                                   # ... and only one
    about = [line for line in door.lines.lines if "at most one such line per 6 s" in line]
    assert len(about) == 2 and len(door.lines.lines) == 2, door.lines.lines
    assert "evil.example" in about[0] and "24 connections refused or closed" in about[1], about
    assert "19 wrong Host, 5 no request in time" in about[1]


def close_code_after(door: Door, frames: bytes, subprotocols=None) -> int | None:
    async def scenario():
        async with websockets.connect(f"ws://127.0.0.1:{door.port}{door.ws_path}",
                                      subprotocols=subprotocols) as ws:
            ws.transport.write(frames)  # bytes websockets itself would never send
            with pytest.raises(websockets.ConnectionClosed) as closed:
                while True:
                    await asyncio.wait_for(ws.recv(), 5)
            return closed.value.rcvd.code if closed.value.rcvd else None
    return asyncio.run(scenario())


@pytest.mark.parametrize("frame, code", [
    (client_frame(0x1, b"\xff\xfe not UTF-8"), 1007),                 # invalid UTF-8 in a text frame
    (client_frame(0x1, b'{"op": "subscribe"}', masked=False), 1002),  # client frames must be masked
    (client_frame(0x1, b"{}", rsv1=True), 1002),                      # a reserved bit, no extension agreed
    (client_frame(0x3, b"x"), 1002),                                  # a reserved opcode
    (client_frame(0x0, b"x"), 1002),                                  # a continuation with nothing to continue
], ids=["invalid-utf8", "unmasked", "reserved-bit", "reserved-opcode", "lone-continuation"])  # masks are random
def test_protocol_violations_close_with_the_rfc_6455_code_and_are_counted(door, frame, code):
    subprotocols = [door.subprotocol] if door.subprotocol else None
    assert close_code_after(door, frame, subprotocols) == code
    assert wait_until(lambda: door.counters()["protocol_errors"] == 1)


def test_the_page_closes_a_client_that_sends_binary_with_1003():
    door = Door("page")
    try:
        assert close_code_after(door, client_frame(0x2, b"\x00\x01binary")) == 1003
        assert door.counters()["protocol_errors"] == 1
    finally:
        door.server.stop()


def test_foxglove_sdk_s_internal_port_refuses_a_browser_and_counts_it():
    log, lines = recorded_logger("sdk")
    server = FoxgloveServer("test", 0, log, incident_period_s=1.0)
    server.start()
    try:
        assert server._sdk is not None, lines.lines
        internal = server._sdk.port

        async def direct():
            with pytest.raises((websockets.InvalidMessage, websockets.InvalidHandshake, OSError, EOFError)):
                await websockets.connect(f"ws://127.0.0.1:{internal}", subprotocols=["foxglove.sdk.v1"],
                                         open_timeout=5)
        asyncio.run(direct())
        assert wait_until(lambda: server.counters()["refused_direct"] == 1), lines.lines

        async def through_the_router():
            async with websockets.connect(f"ws://127.0.0.1:{server.port}", subprotocols=["foxglove.sdk.v1"]) as ws:
                return await asyncio.wait_for(ws.recv(), 5)
        assert '"op":"serverInfo"' in asyncio.run(through_the_router())
        rebinding = exchange(server.port, upgrade_request(server.port, host="evil.example",
                                                          subprotocol="foxglove.sdk.v1"))
        assert status_code(rebinding) == 403   # checked before the splice to foxglove-sdk
    finally:
        server.stop()
