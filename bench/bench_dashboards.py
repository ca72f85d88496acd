"""Dashboard load bench: how much watching the robot slows the monitor down.

sim_joint, monitor, dashboard_bridge and dashboard run as real processes. In alternating
segments (without, with, without, with, ...) there are either no viewers, or 5 Foxglove
clients on the bridge (foxglove.websocket.v1, every default topic at full rate) and 5
clients on the status page's WebSocket. The figure is the monitor's own /fault_label
`latency_ms` (last sample's arrival -> publish) p99 with clients / without, from the
same run; goal <= 1.20. Short alternating segments (12 of 5 s each way by default) keep
the drift of a shared machine's load out of the ratio; the load average is recorded. CPU
of every process per phase is printed too.

    .venv/bin/python bench/bench_dashboards.py [--seconds 60] [--segments 12] [--clients 5] [--decimate-hz 0]
--seconds is the time WITH clients (the same again without). The clients run in a child
process of their own, so their CPU is not the bench's listener's. Writes
results/bench_dashboards.csv and .json.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import (BIN, BRIDGE_PORT_LINE, REPO, Domain, SpunNode, cpu_seconds, foxglove_clients, print_table, start,
                    stop, write_results)

PORT_LINES = {"bridge": BRIDGE_PORT_LINE, "page": re.compile(r"http://127\.0\.0\.1:(\d+)/")}
SETTLE_S = 2.0          # after clients leave: the dashboards unsubscribe (discovery period 0.5 s)
GOAL = 1.20


# -- the clients (child process: bench_dashboards.py --clients-worker ...) -------------------
async def run_clients(bridge_url: str, page_url: str, count: int, seconds: float) -> dict:
    import websockets

    foxglove = await foxglove_clients(bridge_url, count)
    pages = [await websockets.connect(page_url, max_size=None) for _ in range(count)]
    page_counts = [0] * count

    async def read_page(i: int) -> None:
        try:
            async for _ in pages[i]:
                page_counts[i] += 1
        except websockets.ConnectionClosed:
            pass

    readers = [asyncio.create_task(read_page(i)) for i in range(count)]
    for client in foxglove:  # every client is live before the segment starts
        await client.next_message_on("/joint_states", 30)
        client.drain()
    print("connected", flush=True)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu_at_start = usage.ru_utime + usage.ru_stime
    start_time = time.monotonic()
    received = [0] * count
    while time.monotonic() - start_time < seconds:
        await asyncio.sleep(0.25)
        for i, client in enumerate(foxglove):
            received[i] += len(client.drain())
    elapsed = time.monotonic() - start_time
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu_s = usage.ru_utime + usage.ru_stime - cpu_at_start
    print("closing", flush=True)
    for client in foxglove:
        await client.close()
    for page in pages:
        await page.close()
    for task in readers:
        task.cancel()
    return {"clients_cpu_%": 100 * cpu_s / elapsed, "bridge_msgs_per_client_s": sum(received) / count / elapsed,
            "page_msgs_per_client_s": sum(page_counts) / count / elapsed}


def clients_worker(args: list[str]) -> int:
    bridge_url, page_url, count, seconds = args[0], args[1], int(args[2]), float(args[3])
    print(json.dumps(asyncio.run(run_clients(bridge_url, page_url, count, seconds))), flush=True)
    return 0


# -- the bench ------------------------------------------------------------------------------
DASHBOARD_STATUSES = ("dashboard_bridge: clients", "dashboard: page")


class LatencyListener(SpunNode):
    """Collects the monitor's latency_ms per /fault_label message with its arrival time.

    And the dashboards' latest own status from /diagnostics (drops, refusals).
    """

    def __init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        super().__init__("bench_dashboards_listener")
        self.samples: list[tuple[float, float]] = []
        self.dashboards: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "fault_label", self._on_label,
                                      QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics, 10)
        self.spin_in_thread()

    def _on_label(self, msg) -> None:
        values = {kv.key: kv.value for kv in msg.status[0].values}
        if values.get("state") in ("classified", "low_confidence"):
            self.samples.append((time.monotonic(), float(values["latency_ms"])))

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name in DASHBOARD_STATUSES:
                self.dashboards[status.name] = {kv.key: kv.value for kv in status.values}

    def between(self, begin: float, end: float) -> list[float]:
        return [latency for t, latency in self.samples if begin <= t < end]


def wait_for_line(log: Path, pattern: re.Pattern, proc: subprocess.Popen, timeout: float = 60.0) -> re.Match:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        match = pattern.search(log.read_text(errors="replace")) if log.exists() else None
        if match:
            return match
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    raise SystemExit(f"{log.name}: no {pattern.pattern!r} within {timeout} s:\n{log.read_text(errors='replace')}")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds with clients (the same without)")
    parser.add_argument("--segments", type=int, default=12, help="with-client segments, alternating with none")
    parser.add_argument("--clients", type=int, default=5, help="clients on the bridge and as many on the page")
    parser.add_argument("--decimate-hz", type=float, default=0.0, help="bridge decimate_hz (0: full 1 kHz)")
    parser.add_argument("--niceness", type=int, default=None, help="the dashboards' niceness (default: theirs, 19)")
    parser.add_argument("--model", default="", help="monitor model_path (default: the shipped model)")
    return parser.parse_args(argv)


def start_stack(args: argparse.Namespace, env: dict, logs: Path) -> dict[str, subprocess.Popen]:
    nice = ["-p", f"niceness:={args.niceness}"] if args.niceness is not None else []
    return {
        "sim_joint": start([str(BIN / "sim_joint")], env, logs / "sim_joint.log"),
        "monitor": start([str(BIN / "monitor"), *(["--ros-args", "-p", f"model_path:={args.model}"]
                                                  if args.model else [])], env, logs / "monitor.log"),
        "bridge": start([str(BIN / "dashboard_bridge"), "--ros-args", "-p", "port:=0", "-p",
                         f"decimate_hz:={args.decimate_hz}", *nice], env, logs / "bridge.log"),
        "page": start([str(BIN / "dashboard"), "--ros-args", "-p", "port:=0", *nice], env, logs / "page.log"),
    }


def wait_for_labels(listener: LatencyListener, monitor: subprocess.Popen, logs: Path) -> None:
    deadline = time.monotonic() + 90
    while len(listener.samples) < 20:
        if time.monotonic() > deadline or monitor.poll() is not None:
            raise SystemExit("no classified /fault_label from the monitor:\n"
                             + (logs / "monitor.log").read_text(errors="replace"))
        time.sleep(0.2)
    time.sleep(3.0)  # past start-up transients


class Phases:
    """Latency samples, CPU seconds per process and client figures, per phase (without / with clients)."""

    def __init__(self, listener: LatencyListener, procs: dict[str, subprocess.Popen]) -> None:
        self.listener = listener
        self.procs = procs
        self.data = {p: {"latency": [], "cpu": {n: 0.0 for n in procs}, "wall": 0.0, "clients": []}
                     for p in ("without clients", "with clients")}

    def cpu_now(self) -> dict[str, float]:
        return {n: cpu_seconds(p.pid) for n, p in self.procs.items()}

    def account(self, phase: str, begin: float, end: float, cpu0: dict[str, float]) -> None:
        data = self.data[phase]
        data["latency"] += self.listener.between(begin, end)
        data["wall"] += end - begin
        for n, cpu in self.cpu_now().items():
            data["cpu"][n] += cpu - cpu0[n]


def run_segments(args: argparse.Namespace, phases: Phases, env: dict, ports: tuple[str, str]) -> None:
    """Alternate: a segment without viewers, then one with the clients (a child process) connected."""
    segment_s = args.seconds / args.segments
    for segment in range(args.segments):
        cpu0, begin = phases.cpu_now(), time.monotonic()
        time.sleep(segment_s)
        phases.account("without clients", begin, time.monotonic(), cpu0)
        print(f"segment {segment + 1}/{args.segments}: {args.clients} + {args.clients} clients for {segment_s:.0f} s",
              flush=True)
        urls = [f"ws://127.0.0.1:{ports[0]}", f"ws://127.0.0.1:{ports[1]}/ws"]
        worker = subprocess.Popen([sys.executable, __file__, "--clients-worker", *urls, str(args.clients),
                                   str(segment_s)], env=env, stdout=subprocess.PIPE, text=True, cwd=REPO)
        if worker.stdout.readline().strip() != "connected":
            raise SystemExit("the clients did not connect (see the dashboards' logs)")
        cpu0, begin = phases.cpu_now(), time.monotonic()
        closing = worker.stdout.readline()
        phases.account("with clients", begin, time.monotonic(), cpu0)
        if closing.strip() != "closing":
            raise SystemExit("the clients stopped early")
        phases.data["with clients"]["clients"].append(json.loads(worker.stdout.readline()))
        worker.wait(timeout=30)
        time.sleep(SETTLE_S)


def summarize(phases: Phases) -> list[dict]:
    rows = []
    for phase, data in phases.data.items():
        latency = data["latency"]
        if len(latency) < 20:
            raise SystemExit(f"{phase}: only {len(latency)} latency samples")
        row = {"phase": phase, "seconds": round(data["wall"], 1), "labels": len(latency),
               "latency_p50_ms": round(percentile(latency, 50), 2), "latency_p99_ms": round(percentile(latency, 99), 2)}
        row |= {f"cpu_{n}_%": round(100 * c / data["wall"], 1) for n, c in data["cpu"].items()}
        clients = data["clients"]

        def mean(key: str, digits: int) -> float:
            return round(sum(c[key] for c in clients) / len(clients), digits) if clients else 0
        row |= {"bridge_msgs_per_client_s": mean("bridge_msgs_per_client_s", 0),
                "cpu_clients_%": mean("clients_cpu_%", 1), "page_msgs_per_client_s": mean("page_msgs_per_client_s", 1)}
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--clients-worker"]:
        return clients_worker(argv[1:])
    args = parse_args(argv)
    logs = Path(tempfile.mkdtemp(prefix="bench_dashboards_"))
    print(f"process logs in {logs}", flush=True)
    load_before = os.getloadavg()
    with Domain() as domain:
        procs = start_stack(args, domain.env, logs)
        listener = None
        try:
            ports = tuple(wait_for_line(logs / f"{name}.log", PORT_LINES[name], procs[name]).group(1)
                          for name in ("bridge", "page"))
            listener = LatencyListener()
            wait_for_labels(listener, procs["monitor"], logs)
            phases = Phases(listener, procs)
            run_segments(args, phases, domain.env, ports)
            dashboards = dict(listener.dashboards)
        finally:
            if listener is not None:
                listener.close()
            for proc in procs.values():
                stop(proc)
    rows = summarize(phases)
    ratio = rows[1]["latency_p99_ms"] / rows[0]["latency_p99_ms"]
    print_table(rows)
    verdict = "meets" if ratio <= GOAL else "misses"
    load = [round(load_before[0], 2), round(os.getloadavg()[0], 2)]
    bridge = dashboards.get(DASHBOARD_STATUSES[0], {})
    losses = {k: int(bridge.get(k, 0)) for k in ("dropped", "reader_overflows", "sent")}
    print(f"\n/fault_label latency p99 with {args.clients} bridge + {args.clients} page clients / without: "
          f"{ratio:.2f} ({verdict} the goal <= {GOAL:.2f}); 1-min load average {load[0]} before, {load[1]} after; "
          f"bridge: {losses['sent']} messages sent, {losses['dropped']} dropped for slow clients, "
          f"{losses['reader_overflows']} reader overflows")
    write_results("bench_dashboards", rows, {
        "p99_ratio_with_over_without": round(ratio, 3), "goal": GOAL, "clients_per_dashboard": args.clients,
        "seconds_with_clients": args.seconds, "segments": args.segments, "bridge_decimate_hz": args.decimate_hz,
        "dashboards_niceness": 19 if args.niceness is None else args.niceness,
        "bridge_topics": "default (/fault_label, /diagnostics, /joint_states, /joint_commands, /fault_truth)",
        "model": args.model or "shipped models/dcnn.pt", "load_average_1min_before_after": load,
        "bridge_counters_at_end": losses})
    return 0


if __name__ == "__main__":
    sys.exit(main())
