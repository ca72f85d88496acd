"""Counting the connections the servers refuse or cut off, and logging them without flooding the log.

A page that retries a refused WebSocket, a port scanner or a pile of idle sockets would
otherwise write one line each. `IncidentLog` counts every incident by kind (the counters go
to /diagnostics), logs the first one at once with its detail, and after that at most one
summary line per period. `ConnectionGate` holds the number of open connections against
`max_connections`. Both live on the server's event loop (not thread-safe).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable

from fault_monitor.dashboards.event_loop import Log

KINDS = {  # counter key -> how the summary line names it
    "host": "wrong Host",
    "origin": "Origin not allowed",
    "capacity": "over max_connections",
    "request": "not a valid request",
    "idle": "no request in time",
    "protocol": "WebSocket protocol violations",
    "direct": "direct connections to foxglove-sdk's internal port",
}
_COUNTER_NAME = {"idle": "idle_closed", "protocol": "protocol_errors", "direct": "refused_direct"}
COUNTERS = tuple(_COUNTER_NAME.get(kind, f"refused_{kind}") for kind in KINDS)   # their names on /diagnostics
SUMMARY_PERIOD_S = 30.0


class IncidentLog:
    """Counts incidents by kind; logs the first at once, then one summary line per `period_s` at most."""

    def __init__(self, log: Log, server: str, period_s: float = SUMMARY_PERIOD_S,
                 call_later: Callable[[float, Callable[[], None]], object] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.log = log
        self.server = server
        self.period_s = period_s
        self.call_later = call_later
        self.clock = clock
        self.counts: dict[str, int] = dict.fromkeys(KINDS, 0)
        self._pending: Counter[str] = Counter()
        self._latest = ""
        self._next_line_at = float("-inf")
        self._flush_armed = False

    def note(self, kind: str, detail: str) -> None:
        """Count one incident; `detail` says what happened (peer, header, limit)."""
        if kind not in KINDS:
            raise ValueError(f"unknown incident kind {kind!r}; one of {sorted(KINDS)}")
        self.counts[kind] += 1
        self._pending[kind] += 1
        self._latest = detail
        now = self.clock()
        if now >= self._next_line_at:
            self._write(now)
        elif not self._flush_armed and self.call_later is not None:
            self._flush_armed = True
            self.call_later(self._next_line_at - now, self._flush)

    def counters(self) -> dict[str, int]:
        """For /diagnostics, named as in COUNTERS: refused_<kind> per refusal, idle_closed, protocol_errors."""
        return dict(zip(COUNTERS, (self.counts[kind] for kind in KINDS)))

    def _flush(self) -> None:
        self._flush_armed = False
        if self._pending:
            self._write(self.clock())

    def _write(self, now: float) -> None:
        total = sum(self._pending.values())
        if total == 1:
            kind = next(iter(self._pending))
            text = f"{self.server}: {KINDS[kind]}: {self._latest}"
        else:
            kinds = ", ".join(f"{n} {KINDS[kind]}" for kind, n in self._pending.most_common())
            text = f"{self.server}: {total} connections refused or closed in the last {self.period_s:g} s ({kinds}); " \
                   f"latest: {self._latest}"
        self.log.warning(text + f" (at most one such line per {self.period_s:g} s; counts on /diagnostics)")
        self._pending.clear()
        self._next_line_at = now + self.period_s


class ConnectionGate:
    """The open connections of one server against its cap."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.open = 0

    def enter(self) -> bool:
        """Take a place; False (and nothing taken) when `limit` connections are open already."""
        if self.open >= self.limit:
            return False
        self.open += 1
        return True

    def leave(self) -> None:
        self.open -= 1
