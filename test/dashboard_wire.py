"""Raw HTTP and WebSocket bytes for the dashboards' tests, and what they watch the servers with.

The requests a browser, a rebinding page or a broken client would send, over real sockets
to the real servers on 127.0.0.1; a logger that keeps the servers' lines; polling for counters.
"""

from __future__ import annotations

import base64
import logging
import os
import socket
import struct
import time

from conftest import wait_for


class Lines(logging.Handler):
    """The messages logged through it, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def recorded_logger(name: str) -> tuple[logging.Logger, Lines]:
    """Return a logger of its own (a unique name under `name`, not propagated) and the Lines it records."""
    log = logging.getLogger(f"{name}.{time.monotonic_ns()}")
    log.propagate = False
    lines = Lines()
    log.addHandler(lines)
    return log, lines


def wait_until(predicate, timeout: float = 30.0) -> bool:
    """Poll `predicate` every 20 ms for up to `timeout` seconds (generous: it returns once it holds)."""
    return wait_for(predicate, timeout, interval=0.02)


def upgrade_request(port: int, path: str = "/", host: str | None = None, origin: str | None = None,
                    subprotocol: str | None = "foxglove.websocket.v1", extra: str = "") -> bytes:
    """Return a WebSocket opening handshake as a browser sends it (Host defaults to 127.0.0.1:port)."""
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/1.1", f"Host: {host if host is not None else f'127.0.0.1:{port}'}",
             "Upgrade: websocket", "Connection: Upgrade", f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
    if subprotocol:
        lines.append(f"Sec-WebSocket-Protocol: {subprotocol}")
    if origin is not None:
        lines.append(f"Origin: {origin}")
    return ("\r\n".join(lines) + "\r\n" + extra + "\r\n").encode()


def get_request(port: int, path: str = "/", host: str | None = None, origin: str | None = None) -> bytes:
    lines = [f"GET {path} HTTP/1.1", f"Host: {host if host is not None else f'127.0.0.1:{port}'}"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def exchange(port: int, request: bytes, timeout: float = 10.0, headers_only: bool = False) -> bytes:
    """Send `request` and read until the server closes (or `timeout`): the whole response.

    headers_only: stop once the response's headers are in (an accepted WebSocket upgrade stays
    open and streams, so it would otherwise be read until the timeout).
    """
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(request)
        chunks = []
        try:
            while chunk := sock.recv(65536):
                chunks.append(chunk)
                if headers_only and b"\r\n\r\n" in b"".join(chunks):
                    break
        except (socket.timeout, ConnectionResetError):
            pass
    return b"".join(chunks)


def status_code(response: bytes) -> int:
    """Return the status of an HTTP response ('HTTP/1.1 403 Forbidden' -> 403); 0 if there is none."""
    parts = response.split(b"\r\n", 1)[0].split(b" ")
    return int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else 0


def body_of(response: bytes) -> str:
    return response.split(b"\r\n\r\n", 1)[-1].decode(errors="replace")


def client_frame(opcode: int, payload: bytes, masked: bool = True, fin: bool = True, rsv1: bool = False) -> bytes:
    """Return one WebSocket frame as a client writes it (RFC 6455 5.2).

    `masked=False` breaks the rule that client frames are masked.
    """
    first = (0x80 if fin else 0) | (0x40 if rsv1 else 0) | opcode
    length = len(payload)
    mask_bit = 0x80 if masked else 0
    if length < 126:
        header = struct.pack("!BB", first, mask_bit | length)
    elif length < 1 << 16:
        header = struct.pack("!BBH", first, mask_bit | 126, length)
    else:
        header = struct.pack("!BBQ", first, mask_bit | 127, length)
    if not masked:
        return header + payload
    key = os.urandom(4)
    return header + key + bytes(b ^ key[i % 4] for i, b in enumerate(payload))
