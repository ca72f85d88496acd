"""Running a node until Ctrl-C or SIGTERM, the same way in every executable.

rclpy's own signal handler shuts the context down, but EventsExecutor.spin() does not
return on it (rclpy 7.1), so a node would ignore Ctrl-C. Here the signals only set a
flag, the executor spins in short slices and checks it, and the node is destroyed and
rclpy shut down in order: a clean stop, no traceback. A node that writes what it
receives (record) asks for a drain: after the stop, the callbacks already queued are
still handled. A callback that raises is logged and counted, not fatal
(fault_monitor/ros/callback_guard.py).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable

from fault_monitor.ros.callback_guard import MAX_CONSECUTIVE_FAILURES, CallbackGuard

SLICE_S = 0.1
DRAIN_QUIET_S = 0.05   # a drain ends after a slice this long that ran no callback
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StartupError(RuntimeError):
    """A parameter, file or model that makes a node refuse to start (printed, exit code 2)."""


def make_executor(kind: str = "events", context=None):
    """Return an EventsExecutor ('events': measured far cheaper on 1 kHz streams) or a SingleThreadedExecutor."""
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def run_node(prog: str, factory: Callable[[], object], argv: list[str] | None = None, executor: str = "events",
             finished: Callable[[object], bool] | None = None, on_stop: Callable[[object], None] | None = None,
             exit_status: Callable[[object], int] | None = None,
             max_consecutive_failures: int = MAX_CONSECUTIVE_FAILURES, drain_s: float = 0.0) -> int:
    """Create the node with `factory` (after rclpy.init) and spin it until a signal or `finished(node)`.

    Callbacks run under a CallbackGuard: a failing callback is logged and counted, and only
    `max_consecutive_failures` in a row stop the node. With `drain_s` > 0 the executor keeps
    handling callbacks after the stop (a signal or `finished`) until a slice of DRAIN_QUIET_S
    runs none, at most `drain_s`, before `on_stop`: what DDS had delivered at the stop is
    handled, and with a publisher still sending, what comes in up to `drain_s` after it too.
    Returns 0 on a normal stop (or `exit_status(node)`, asked after `on_stop`), 1 when the
    callbacks kept failing, 2 when the factory raises StartupError (its message printed).
    """
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    previous = {s: signal.signal(s, lambda signum, frame: stop.set()) for s in STOP_SIGNALS}
    try:
        rclpy.init(args=sys.argv if argv is None else [prog, *argv], signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # e.g. malformed --ros-args
        restore_signals(previous)
        print(f"{prog}: cannot start ROS: {str(exc).split(', at ')[0]}", file=sys.stderr)
        return 2
    node = spinner = None
    code = 0
    try:
        node = factory()
        guard = CallbackGuard(node.get_logger(), max_consecutive_failures)
        guard.attach(node)
        node.callback_guard = guard
        spinner = make_executor(getattr(node, "executor_kind", executor))
        spinner.add_node(node)
        code = spin(spinner, node, guard, lambda: stop.is_set() or (finished is not None and finished(node)))
        if not code and drain_s > 0:
            code = spin(spinner, node, guard, Quiet(guard, drain_s), slice_s=DRAIN_QUIET_S)
    except StartupError as exc:
        print(f"{prog}: refusing to start: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for s in previous:  # a second Ctrl-C during the shutdown must not raise mid-way
            signal.signal(s, signal.SIG_IGN)
        if node is not None:
            code = stop_node(node, on_stop, exit_status, code)
        if spinner is not None:
            # Destroyed here, while signals are still ignored: its destructor calls back into
            # Python, and a Ctrl-C pending there aborts the process (pybind11 terminate).
            spinner.shutdown()
            del spinner
        rclpy.try_shutdown()
        # Stopped by a signal, the process is on its way out and the signals stay ignored:
        # with Python's SIGINT handler back, a second Ctrl-C would raise KeyboardInterrupt in
        # the caller or, once the interpreter finalises (it resets that handler to SIG_DFL),
        # kill the process with status -2 after the node had stopped cleanly.
        if not stop.is_set():
            restore_signals(previous)
    return code


def spin(spinner, node, guard: CallbackGuard, done: Callable[[], bool], slice_s: float = SLICE_S) -> int:
    """Spin in slices until `done()` or rclpy's shutdown; 1 if the callbacks kept failing, else 0."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        while not done() and rclpy.ok() and not guard.broken:
            try:
                spinner.spin_once(timeout_sec=slice_s)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:  # noqa: BLE001 - from a callback the guard could not wrap (a waitable)
                guard.record(exc)
    finally:
        guard.summarise(force=True)
    if guard.broken:
        node.get_logger().fatal(f"stopping: {guard.consecutive} callbacks failed in a row "
                                f"({guard.failures} failures in all)")
        return 1
    return 0


class Quiet:
    """The end of a drain: a slice of DRAIN_QUIET_S that ran no callback, or `limit_s` after the start.

    Counted by the guard, not timed: spin_once returns after one callback or at its timeout, and a
    slow callback or a stalled process is not a quiet topic.
    """

    def __init__(self, guard: CallbackGuard, limit_s: float) -> None:
        self.guard = guard
        self.deadline = time.monotonic() + limit_s
        self.calls: int | None = None    # callbacks run before the latest slice

    def __call__(self) -> bool:
        quiet = self.calls == self.guard.calls or time.monotonic() >= self.deadline
        self.calls = self.guard.calls
        return quiet


def stop_node(node, on_stop: Callable[[object], None] | None, exit_status: Callable[[object], int] | None,
              code: int) -> int:
    """`on_stop(node)`, then the exit status (`exit_status(node)` unless `code` already says a failure)."""
    if on_stop is not None:
        on_stop(node)
    if exit_status is not None and not code:
        code = exit_status(node)
    node.destroy_node()
    return code


def restore_signals(previous: dict) -> None:
    for s, handler in previous.items():
        signal.signal(s, handler)
