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


class Periodic:
    """Calls `fn` every `period_s` on `loop` while started; start/stop on the loop's thread only.

    Ticks that the loop missed (a busy machine) are skipped, not made up in a burst. An
    exception in `fn` is counted (`errors`) and the ticks go on; `on_error` hears of each
    distinct one once, so an error that repeats every tick cannot flood the log.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, period_s: float, fn: Callable[[], object],
                 on_error: Callable[[Exception], object]) -> None:
        self.loop = loop
        self.period_s = period_s
        self.fn = fn
        self.on_error = on_error
        self._handle: asyncio.TimerHandle | None = None
        self._next = 0.0
        self.errors = 0
        self._reported: set[str] = set()

    @property
    def running(self) -> bool:
        return self._handle is not None

    def start(self) -> None:
        if self._handle is None:
            self._next = self.loop.time() + self.period_s
            self._handle = self.loop.call_at(self._next, self._tick)

    def stop(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    def _tick(self) -> None:
        now = self.loop.time()
        self._next = max(self._next + self.period_s, now + self.period_s / 2)
        self._handle = self.loop.call_at(self._next, self._tick)
        try:
            self.fn()
        except Exception as exc:  # noqa: BLE001 - one bad tick must not stop the next
            self.errors += 1
            text = f"{type(exc).__name__}: {exc}"
            if text not in self._reported and len(self._reported) < 100:
                self._reported.add(text)
                self.on_error(exc)


def lower_priority(niceness: int) -> int:
    """Nice every thread of this process (DDS's, the loop's, foxglove-sdk's) to at least `niceness`.

    Then a viewer never takes CPU from the monitor on a busy machine. On Linux nice is per
    thread and only new threads inherit it, hence the walk over /proc/self/task. Returns how
    many threads were changed (0 where /proc is missing).
    """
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
