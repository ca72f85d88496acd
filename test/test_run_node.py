"""run_node keeps a node alive through failing callbacks, and stops one whose callbacks all fail.

Real processes with real nodes, through both executors the nodes use.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

NODE = textwrap.dedent('''
    import sys, time
    from rclpy.node import Node
    from std_msgs.msg import String
    from fault_monitor.ros.run import run_node

    class Flaky(Node):
        """A timer that always raises, a subscription that raises, a healthy timer."""

        def __init__(self):
            super().__init__("flaky")
            self.healthy_ticks = 0
            self.broken_ticks = 0
            self.failing = sys.argv[2] == "flaky"
            self.create_timer(0.01, self.on_broken_timer)
            if self.failing:
                self.create_timer(0.05, self.on_healthy_timer)
                self.publisher = self.create_publisher(String, "chatter", 10)
                self.create_subscription(String, "chatter", self.on_message, 10)

        def on_broken_timer(self):
            self.broken_ticks += 1
            raise ZeroDivisionError("broken timer")

        def on_healthy_timer(self):
            self.healthy_ticks += 1
            self.publisher.publish(String(data="tick"))

        def on_message(self, msg):
            raise ValueError(f"cannot handle {msg.data}")

    # Done by what happened, not by a clock: on a loaded machine start-up eats any fixed span and
    # rcl timers skip the periods they miss. 90 s at most.
    start = time.monotonic()
    code = run_node("flaky", Flaky, [], executor=sys.argv[1], max_consecutive_failures=int(sys.argv[3]),
                    finished=lambda node: (node.healthy_ticks >= 20 and node.broken_ticks > 110)
                    or time.monotonic() - start > 90.0,
                    on_stop=lambda node: print(f"healthy ticks: {node.healthy_ticks}", flush=True))
    sys.exit(code)
''')


def run(tmp_path, ros_env, executor: str, mode: str, max_failures: int) -> subprocess.CompletedProcess:
    script = tmp_path / "flaky_node.py"
    script.write_text(NODE)
    env = dict(ros_env, ROS_LOG_DIR=str(tmp_path / "ros_log"))
    return subprocess.run([sys.executable, str(script), executor, mode, str(max_failures)], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=180)


@pytest.mark.parametrize("executor", ["events", "single"])
def test_failing_callbacks_are_logged_once_counted_and_the_node_keeps_running(tmp_path, ros_env, executor):
    result = run(tmp_path, ros_env, executor, "flaky", 1000)
    assert result.returncode == 0, result.stderr[-3000:]
    healthy = int(result.stdout.split("healthy ticks: ")[1].split()[0])
    assert healthy >= 20, result.stdout  # a 20 Hz timer still ticking beside the failures
    log = result.stderr
    assert log.count("Traceback") == 2, log  # once per kind of failure, not once per failure
    assert log.count("ZeroDivisionError: broken timer") == 1 and log.count("ValueError: cannot handle tick") == 1
    assert "FATAL" not in log  # the executor never saw them (EventsExecutor logs FATAL for each)
    summaries = log.split("callback failures since the last report: ")[1:]   # every 10 s, and at the stop
    repeats = sum(int(s.split("in on_broken_timer: ")[1].split(" more")[0]) for s in summaries
                  if "in on_broken_timer: " in s.split("\n")[0])
    assert repeats >= 100, summaries  # every failure after the first, counted
    files = list((tmp_path / "ros_log").glob("*.log"))
    assert files and any("ZeroDivisionError: broken timer" in f.read_text(errors="replace") for f in files)


def test_a_node_whose_callbacks_all_fail_stops_with_status_1(tmp_path, ros_env):
    result = run(tmp_path, ros_env, "events", "broken", 20)
    assert result.returncode == 1, result.stderr[-3000:]
    assert "stopping: 20 callbacks failed in a row" in result.stderr
    assert result.stderr.count("Traceback") == 1


def test_a_drain_ends_on_a_slice_without_callbacks_not_on_a_slow_one():
    """A drain now ends only when a slice ran no callback (the guard counts them), or at its cap.

    It once ended when one spin_once took its whole timeout, which a slow callback or a stalled process also does.
    """
    import logging

    from fault_monitor.ros.callback_guard import CallbackGuard
    from fault_monitor.ros.run import Quiet

    guard = CallbackGuard(logging.getLogger("test_drain"))
    callback = guard.wrap(lambda: None)
    quiet = Quiet(guard, limit_s=60.0)
    assert not quiet()            # before the first slice
    callback()
    assert not quiet()            # that slice ran a callback, however long it took
    assert quiet()                # this one ran none: the topics are quiet
    capped = Quiet(guard, limit_s=0.0)
    callback()
    assert capped()               # past the cap, even while callbacks still come
