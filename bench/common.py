"""Helpers shared by the benches: the ROS environment, child processes, listeners, CPU accounting, output."""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "results"
BIN = Path(sys.executable).parent
os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(sys.prefix)))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from fault_monitor import processes  # noqa: E402
from fault_monitor.host import cpu_description  # noqa: E402
from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id  # noqa: E402

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process (from /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def rss_mb(pid: int) -> float:
    """Resident set size of a live process in MB (VmRSS from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def load_average() -> tuple[float, float, float]:
    """Return the 1, 5 and 15 minute load averages, rounded."""
    one, five, fifteen = os.getloadavg()
    return round(one, 2), round(five, 2), round(fifteen, 2)


class Domain:
    """A claimed ROS domain for the bench's processes (released on exit)."""

    def __enter__(self) -> "Domain":
        self.id = claim_domain_id()
        self.env = localhost_env(self.id)
        os.environ["ROS_DOMAIN_ID"] = str(self.id)
        return self

    def __exit__(self, *exc) -> None:
        release_domain_id(self.id)


def start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    """Start `args` in the repository with stdout and stderr into `log` (fault_monitor.processes.start)."""
    return processes.start(args, env, log, cwd=REPO)


stop = processes.stop   # SIGINT, then SIGKILL after a timeout, as the demo and the tests stop theirs


class SpunNode:
    """The bench's own rclpy node (in the default context), spun by an EventsExecutor in a daemon thread.

    A subclass creates its subscriptions on self.node, then calls spin_in_thread(); close() shuts rclpy down.
    """

    def __init__(self, name: str) -> None:
        import rclpy

        rclpy.init()
        self.node = rclpy.create_node(name)

    def spin_in_thread(self) -> None:
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        import rclpy
        from rclpy.executors import ExternalShutdownException
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
        executor.add_node(self.node)
        try:
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown()
        self._thread.join(timeout=5)


# dashboard_bridge's log line with the port it listens on (started with port:=0)
BRIDGE_PORT_LINE = re.compile(r"ws://127\.0\.0\.1:(\d+)")


async def foxglove_clients(url: str, count: int) -> list:
    """Connect `count` Foxglove clients to the bridge at `url`, each subscribed to its default topics."""
    from fault_monitor.dashboards.foxglove_client import FoxgloveClient
    from fault_monitor.dashboards.streams import DEFAULT_TOPICS

    clients = [await FoxgloveClient.connect(url) for _ in range(count)]
    for client in clients:
        await client.subscribe(DEFAULT_TOPICS)
    return clients


def add_tag_argument(parser) -> None:
    """--tag T: results/<name>_T.* instead of results/<name>.* (another model or operating point)."""
    parser.add_argument("--tag", default="", type=_tag, help="write results/<name>_<tag>.* instead of "
                        "results/<name>.* (another model or operating point beside the shipped one's figures)")


def _tag(value: str) -> str:
    if value and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", value):
        raise argparse.ArgumentTypeError(f"{value!r}: letters, digits, '_', '.' and '-' only (a file name part)")
    return value


def tagged(name: str, tag: str) -> str:
    """Return the results name of a bench run with --tag."""
    return f"{name}_{tag}" if tag else name


def write_results(name: str, rows: list[dict], meta: dict) -> None:
    """results/<name>.csv (one row per figure) and results/<name>.json (rows + how they were made)."""
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / f"{name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    meta = meta | {"command": " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]),
                   "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": machine(),
                   "load_average_1_5_15_min": [round(x, 2) for x in os.getloadavg()]}
    (RESULTS / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")


def machine() -> str:
    return cpu_description()


def print_table(rows: list[dict]) -> None:
    keys = list(rows[0])
    widths = [max(len(k), *(len(str(r[k])) for r in rows)) for k in keys]
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths)))
    for r in rows:
        print("  ".join(str(r[k]).ljust(w) for k, w in zip(keys, widths)))
