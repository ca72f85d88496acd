"""An asyncio event loop in its own thread, for the dashboards' servers.

The ROS executor owns the main thread; the WebSocket/HTTP servers run on this loop. ROS
callbacks hand work to it with `call` (thread-safe); nothing else crosses threads.
"""

from __future__ import annotations

import asyncio
import os
import threading
from collections.abc import Awaitable, Callable
from typing import Protocol, TypeVar

T = TypeVar("T")


class Log(Protocol):
    """What the servers need of a logger: rclpy's node logger and logging.Logger both fit."""

    def info(self, message: str) -> object: ...
    def warning(self, message: str) -> object: ...
    def error(self, message: str) -> object: ...


class LoopThread:
    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)

    def _main(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_forever()

    def start(self) -> None:
        self._thread.start()

    def run(self, make: Callable[[], Awaitable[T]], timeout: float = 10.0) -> T:
        """Run a coroutine on the loop and wait for its result (from any other thread)."""
        async def wrapper() -> T:
            return await make()
        return asyncio.run_coroutine_threadsafe(wrapper(), self.loop).result(timeout)

    def call(self, fn: Callable[..., object], *args: object) -> None:
        """Schedule fn(*args) on the loop (thread-safe); ignored once the loop is closed."""
        try:
            self.loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # loop closed during shutdown
            pass

    def stop(self) -> None:
        """Cancel what is still running on the loop, wait for it briefly, then stop the loop."""
        if self._thread.is_alive():
            async def cancel_the_rest() -> None:
                tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
                for task in tasks:
                    task.cancel()
                if tasks:
                    await asyncio.wait(tasks, timeout=2.0)
            try:
                asyncio.run_coroutine_threadsafe(cancel_the_rest(), self.loop).result(5.0)
            except Exception:  # noqa: BLE001 - shutting down regardless
                pass
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(timeout=5.0)
        if not self.loop.is_running() and not self.loop.is_closed():
            self.loop.close()


def lower_priority(niceness: int) -> int:
    """Nice every thread of this process (DDS's, the loop's, foxglove-sdk's) to at least
    `niceness`, so a viewer never takes CPU from the monitor on a busy machine.

    On Linux nice is per thread and only new threads inherit it, hence the walk over
    /proc/self/task. Returns how many threads were changed (0 where /proc is missing)."""
    changed = 0
    try:
        threads = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        threads = [0]
    for tid in threads:
        try:
            if os.getpriority(os.PRIO_PROCESS, tid) < niceness:
                os.setpriority(os.PRIO_PROCESS, tid, niceness)
                changed += 1
        except OSError:  # a thread that ended meanwhile
            pass
    return changed
