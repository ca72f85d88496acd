"""One failing callback must not kill a node: failures are logged once, counted and summarised.

rclpy's executors re-raise a callback's exception out of spin_once (the EventsExecutor also
logs it as FATAL, every time), which ends the process. CallbackGuard wraps the callbacks
of a node's timers, subscriptions and services, those created later included, so the
exception never reaches the executor:

- the first failure of each kind (exception type and the line that raised it) is logged
  with its traceback, an error on the node's logger (console and ROS log file);
- repeats are only counted, and a summary per kind is logged at most every SUMMARY_PERIOD_S
  and when the node stops;
- `max_consecutive` failures in a row (default 100: 0.1 s of a 1 kHz stream, 5 s of a 20 Hz
  timer), with no callback succeeding in between, mean the node is broken, not unlucky:
  `broken` becomes true and run_node stops it with exit status 1, so a supervisor (launch
  respawn, systemd) can restart it. Failures with successes in between never stop a node.
run_node leaves the guard on the node as `node.callback_guard` (`failures`, `by_kind`), for
a node's own diagnostics to report; `calls` counts the callbacks run (run_node's drain ends
on a slice without any).
"""

from __future__ import annotations

import inspect
import time
import traceback
from collections import Counter
from collections.abc import Callable

SUMMARY_PERIOD_S = 10.0
MAX_CONSECUTIVE_FAILURES = 100
WRAPPED_FACTORIES = ("create_timer", "create_subscription", "create_service")


def failure_kind(exc: BaseException) -> str:
    """Name what makes two failures the same, e.g. 'ZeroDivisionError at node.py:42 in _on_timer'."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" at {frames[-1].filename.rsplit('/', 1)[-1]}:{frames[-1].lineno} in {frames[-1].name}" if frames else ""
    return f"{type(exc).__name__}{where}"


class CallbackGuard:
    """Counts and logs callback failures of one node; see the module docstring."""

    def __init__(self, logger, max_consecutive: int = MAX_CONSECUTIVE_FAILURES,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.logger = logger
        self.max_consecutive = max_consecutive
        self.clock = clock
        self.calls = 0
        self.failures = 0
        self.consecutive = 0
        self.by_kind: Counter[str] = Counter()
        self._unreported: Counter[str] = Counter()
        self._last_summary = clock()

    @property
    def broken(self) -> bool:
        return self.consecutive >= self.max_consecutive

    def record(self, exc: BaseException) -> None:
        """Count one failure; log it with its traceback if it is the first of its kind."""
        kind = failure_kind(exc)
        self.failures += 1
        self.consecutive += 1
        self.by_kind[kind] += 1
        if self.by_kind[kind] == 1:
            trace = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            self.logger.error(f"callback failed ({kind}); the node keeps running, repeats are counted:\n{trace}")
        else:
            self._unreported[kind] += 1
        self.summarise()

    def summarise(self, force: bool = False) -> None:
        """Log the repeats counted since the last summary (every SUMMARY_PERIOD_S, or now if `force`)."""
        now = self.clock()
        if not self._unreported or (not force and now - self._last_summary < SUMMARY_PERIOD_S):
            return
        parts = "; ".join(f"{kind}: {count} more" for kind, count in self._unreported.items())
        self.logger.error(f"callback failures since the last report: {parts} ({self.failures} in all)")
        self._unreported.clear()
        self._last_summary = now

    def wrap(self, callback: Callable, service: bool = False) -> Callable:
        """Return `callback` guarded, with the same arity where rclpy looks at it.

        A subscription callback taking (message, message_info) must still bind two arguments and
        not one. A failed service callback answers with its (default) response, so the client is
        not left waiting.
        """
        if getattr(callback, "guarded_by", None) is self:
            return callback

        def call(*args):
            self.calls += 1
            try:
                result = callback(*args)
            except Exception as exc:  # noqa: BLE001 - the point: no exception reaches the executor
                self.record(exc)
                return args[1] if service else None
            self.consecutive = 0
            return result

        if takes_message_info(callback):
            def guarded(message, info):
                return call(message, info)
        else:
            def guarded(*args):
                return call(*args)
        guarded.guarded_by = self  # type: ignore[attr-defined]
        return guarded

    def attach(self, node) -> None:
        """Guard every callback `node` has and will create (its create_* methods are wrapped)."""
        for entity in [*node.timers, *node.subscriptions]:
            entity.callback = self.wrap(entity.callback)
        for entity in node.services:
            entity.callback = self.wrap(entity.callback, service=True)
        for name in WRAPPED_FACTORIES:
            factory = getattr(node, name)

            def create(*args, _factory=factory, _service=name == "create_service", **kwargs):
                entity = _factory(*args, **kwargs)
                entity.callback = self.wrap(entity.callback, service=_service)
                return entity

            setattr(node, name, create)


def takes_message_info(callback: Callable) -> bool:
    """Apply rclpy's rule (Subscription.callback): one argument binds -> message only, else two -> with info."""
    try:
        signature = inspect.signature(callback)
    except (TypeError, ValueError):
        return False
    try:
        signature.bind(object())
        return False
    except TypeError:
        pass
    try:
        signature.bind(object(), object())
        return True
    except TypeError:
        return False
