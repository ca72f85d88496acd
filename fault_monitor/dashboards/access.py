"""Who may talk to the dashboards' servers: the Host and Origin checks, and the connection cap (no I/O).

Both servers bind 127.0.0.1, which keeps other machines out but not the web pages open in a
browser on this one:
- DNS rebinding: a page on evil.example re-points its name at 127.0.0.1 and reads
  http://evil.example:8080/state.json as same-origin. Its requests say `Host: evil.example:8080`,
  so a request whose Host names none of `allowed_hosts` is refused (403). Only the name is
  compared, not the port: a rebinding page cannot send a loopback name, and an ssh tunnel to
  another local port (`-L 9000:127.0.0.1:8080`) must keep working. HTTP/1.1 requires Host, so
  a request without one is malformed (400).
- Cross-site WebSocket: browsers let any page open ws://127.0.0.1:8765 (no CORS for
  WebSockets) but say where the page came from in `Origin`. A request carrying an Origin is
  refused (403) unless the origin's host is one of `allowed_hosts` (a page served from this
  machine, any port) or the origin is one of `allowed_origins` (the Foxglove and Lichtblick web
  apps, and `file://`, which the Electron desktop apps send). No Origin: not a browser, allowed.
  `null` (sandboxed frames, pages opened from disk in a browser) is refused unless listed: any
  site can make a sandboxed frame.
- Too many connections: past `max_connections` open ones a request is answered 503 with
  Retry-After, during the opening handshake. RFC 6455 lets a server refuse a handshake with any
  HTTP status (section 4.2.2); the alternative, close code 1013 (Try Again Later), would first
  complete the handshake, so a browser fires `onopen` for a connection that is never served.
"""

from __future__ import annotations

import http
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from fault_monitor.dashboards.incidents import SUMMARY_PERIOD_S
from fault_monitor.ros.params import ParamSpec, in_range

LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "[::1]")
VIEWER_ORIGINS = ("https://app.foxglove.dev", "https://studio.foxglove.dev", "https://lichtblick-suite.github.io",
                  "file://")
DEFAULT_MAX_CONNECTIONS = 16
RETRY_AFTER_S = 5


def string_list(what: str) -> Callable[[object], str | None]:
    """Check that a parameter is a list of strings (a ParamSpec validator)."""
    def check(value: object) -> str | None:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            return f"must be a list of {what}, got {value!r}"
        return None
    return check


# Both servers' parameters (the bridge adds allowed_origins for the web apps of Foxglove and Lichtblick).
ACCESS_PARAMETERS = [
    ParamSpec("allowed_hosts", list(LOOPBACK_HOSTS), "host names (any port) a request's Host header may name, "
              "and whose pages may connect; others get 403 (a web page that re-points its own name at 127.0.0.1). "
              "Add the name a reverse proxy uses", string_list("host names"), read_only=True),
    ParamSpec("max_connections", DEFAULT_MAX_CONNECTIONS, "open connections at most; more get HTTP 503 (counted "
              "on /diagnostics)", in_range(1, 10_000), read_only=True),
    ParamSpec("incident_summary_period", SUMMARY_PERIOD_S, "seconds between the log's summary lines of refused "
              "or cut-off connections (the first is logged at once; all are counted on /diagnostics)",
              in_range(0.1, 3600.0), read_only=True),
]


@dataclass(frozen=True)
class Refusal:
    """Why a request is refused: the HTTP status, a counter's name and a text for the client and the log."""

    status: http.HTTPStatus
    reason: str        # counter key: host, origin, capacity, request
    text: str

    @property
    def headers(self) -> list[tuple[str, str]]:
        return [("Retry-After", str(RETRY_AFTER_S))] if self.status == http.HTTPStatus.SERVICE_UNAVAILABLE else []


def host_name(authority: str) -> str | None:
    """Return the host of a Host header or an origin's authority.

    Lower-case, without the port, '[::1]' with its brackets; None if it is not host[:port].
    """
    authority = authority.strip().lower()
    if authority.startswith("["):
        name, bracket, rest = authority.partition("]")
        if not bracket:
            return None
        name += bracket
    else:
        name, colon, port = authority.partition(":")
        rest = colon + port
    if rest and not (rest.startswith(":") and rest[1:].isdigit()):
        return None
    return name or None


def normalize_origin(origin: str) -> str:
    """Return an origin as compared: lower-case, without a trailing slash (but 'file://' stays whole)."""
    value = origin.strip().lower()
    return value if value.endswith("://") else value.rstrip("/")


class AccessPolicy:
    """The checks of one server, built from its parameters; `check` decides for one request."""

    def __init__(self, allowed_hosts: Iterable[str] = LOOPBACK_HOSTS, allowed_origins: Iterable[str] = (),
                 max_connections: int = DEFAULT_MAX_CONNECTIONS) -> None:
        self.allowed_hosts = frozenset(h.strip().lower() for h in allowed_hosts)
        self.allowed_origins = frozenset(normalize_origin(o) for o in allowed_origins)
        self.max_connections = int(max_connections)

    def check(self, headers: Mapping[str, str], admitted: bool = True) -> Refusal | None:
        """Return None if the request may go on, else why not.

        `headers` is case-insensitive (websockets' Headers or RequestHead.headers); `admitted`
        is False when the connection came past the cap.
        """
        host = headers.get("Host")
        if host is None:
            return Refusal(http.HTTPStatus.BAD_REQUEST, "request", "request has no Host header (HTTP/1.1 requires one)")
        name = host_name(host)
        hosts = ", ".join(sorted(self.allowed_hosts))
        if name is None or name not in self.allowed_hosts:
            return Refusal(http.HTTPStatus.FORBIDDEN, "host",
                           f"Host {host[:100]!r} is not a name this server answers to ({hosts}; a page that re-pointed "
                           "its own name at 127.0.0.1?). Add it to the allowed_hosts parameter if it is yours.")
        origin = headers.get("Origin")
        if origin is not None and not self.origin_allowed(origin):
            return Refusal(http.HTTPStatus.FORBIDDEN, "origin",
                           f"Origin {origin[:100]!r} may not connect: only pages served from {hosts} or one of "
                           "the allowed_origins parameter "
                           f"({', '.join(sorted(self.allowed_origins)) or 'none'}).")
        if not admitted:
            return Refusal(http.HTTPStatus.SERVICE_UNAVAILABLE, "capacity",
                           f"{self.max_connections} connections are open, the most this server takes (the "
                           f"max_connections parameter); retry in {RETRY_AFTER_S} s.")
        return None

    def origin_allowed(self, origin: str) -> bool:
        normalized = normalize_origin(origin)
        if normalized in self.allowed_origins:
            return True
        scheme, sep, authority = normalized.partition("://")
        return bool(sep) and scheme in ("http", "https") and "/" not in authority \
            and host_name(authority) in self.allowed_hosts


@dataclass(frozen=True)
class RequestHead:
    """The start line and headers of an HTTP request, as the bridge's router reads them."""

    method: str
    target: str
    headers: "CaseInsensitive"

    @classmethod
    def parse(cls, head: bytes) -> "RequestHead | None":
        """None unless `head` (up to and including the blank line) is an HTTP/1.x request."""
        lines = head.decode("latin-1").split("\r\n")
        parts = lines[0].split(" ")
        if len(parts) != 3 or not parts[2].startswith("HTTP/1.") or not parts[0].isalpha():
            return None
        headers: dict[str, str] = {}
        for line in lines[1:]:
            if not line:
                continue
            name, sep, value = line.partition(":")
            if not sep or not name or name != name.strip():
                return None
            key = name.lower()
            headers[key] = f"{headers[key]}, {value.strip()}" if key in headers else value.strip()
        return cls(parts[0], parts[1], CaseInsensitive(headers))

    def offered_subprotocols(self) -> list[str]:
        """Return the subprotocols a WebSocket upgrade offers (Sec-WebSocket-Protocol, every header line)."""
        value = self.headers.get("Sec-WebSocket-Protocol") or ""
        return [v.strip() for v in value.split(",") if v.strip()]


class CaseInsensitive(dict):
    """Header names as keys, compared without case (stored lower-case)."""

    def get(self, key: str, default: str | None = None) -> str | None:  # type: ignore[override]
        return super().get(key.lower(), default)


def refusal_response(refusal: Refusal) -> bytes:
    """Return the whole HTTP response that refuses a request (the connection is closed after it)."""
    body = (refusal.text + "\n").encode()
    lines = [f"HTTP/1.1 {refusal.status.value} {refusal.status.phrase}", "Content-Type: text/plain; charset=utf-8",
             f"Content-Length: {len(body)}", "Connection: close",
             *(f"{name}: {value}" for name, value in refusal.headers)]
    return ("\r\n".join(lines) + "\r\n\r\n").encode() + body
