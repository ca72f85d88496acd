"""Running a node until Ctrl-C or SIGTERM, the same way in every executable.

rclpy's own signal handler shuts the context down, but EventsExecutor.spin() does not
return on it (rclpy 7.1), so a node would ignore Ctrl-C. Here the signals only set a
flag, the executor spins in short slices and checks it, and the node is destroyed and
rclpy shut down in order: a clean stop, no traceback.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

SLICE_S = 0.1


class StartupError(RuntimeError):
    """A parameter, file or model that makes a node refuse to start (printed, exit code 2)."""


def make_executor(kind: str = "events"):
    """EventsExecutor ('events': measured far cheaper on 1 kHz streams) or SingleThreadedExecutor."""
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def run_node(prog: str, factory: Callable[[], object], argv: list[str] | None = None, executor: str = "events",
             finished: Callable[[object], bool] | None = None, on_stop: Callable[[object], None] | None = None) -> int:
    """Create the node with `factory` (after rclpy.init) and spin it until a signal or `finished(node)`.

    Returns 0 on a normal stop, 2 when the factory raises StartupError (its message printed)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from rclpy._rclpy_pybind11 import RCLError

    stop = threading.Event()
    previous = {s: signal.signal(s, lambda signum, frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        rclpy.init(args=sys.argv if argv is None else [prog, *argv], signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # e.g. malformed --ros-args
        for s, handler in previous.items():
            signal.signal(s, handler)
        print(f"{prog}: cannot start ROS: {str(exc).split(', at ')[0]}", file=sys.stderr)
        return 2
    node = spinner = None
    try:
        node = factory()
        spinner = make_executor(executor if not hasattr(node, "executor_kind") else node.executor_kind)
        spinner.add_node(node)
        while not stop.is_set() and rclpy.ok() and not (finished and finished(node)):
            spinner.spin_once(timeout_sec=SLICE_S)
    except StartupError as exc:
        print(f"{prog}: refusing to start: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for s in previous:  # a second Ctrl-C during the shutdown must not raise mid-way
            signal.signal(s, signal.SIG_IGN)
        if node is not None:
            if on_stop is not None:
                on_stop(node)
            node.destroy_node()
        if spinner is not None:
            # Destroyed here, while signals are still ignored: its destructor calls back into
            # Python, and a Ctrl-C pending there aborts the process (pybind11 terminate).
            spinner.shutdown()
            del spinner
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
