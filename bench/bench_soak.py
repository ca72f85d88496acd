"""Soak bench: sim_joint + monitor (+ dashboard_bridge and Foxglove clients) for a long run at real rate.

Real processes in one ROS domain: sim_joint with a fault schedule, the monitor, dashboard_bridge
with --clients Foxglove clients (a child process of their own), and an INJECTOR (another child)
that publishes bad messages on /joint_states and /joint_commands at a low random rate and keeps
its own tally by kind. Half way (--restart-at) the simulator is stopped and started again (a new
time base, its schedule starting over). At the end the monitor's /diagnostics counters are
checked kind by kind against the injector's tally, and the bench reports samples lost, labels
per second, CPU and resident memory of every process at the start and at the end, how the
restart was handled, every counter, and the load average.

What each kind is and how the monitor must count it (KINDS); "recent" is a stamp 200 ms before
the newest /fault_label the injector received from a complete window, so both streams hold it:
  nan            a NaN or infinite position                -> rejected_non_finite
  wrong_length   effort shorter than name                  -> rejected_length_mismatch
  zero_stamp     header stamp 0                            -> rejected_zero_stamp
  truncated      CDR bytes cut short (published raw)       -> rejected_undecodable
  duplicated     a recent stamp again                      -> rejected_duplicate_stamp
  reordered      two recent stamps, the later one first    -> rejected_duplicate_stamp (each)
  name_order     a recent stamp, the joints shuffled       -> rejected_duplicate_stamp
  future_stamp   30 s ahead of the stream                  -> rejected_future_stamp
  past_stamp     30 s behind it                            -> rejected_past_stamp
  unknown_joints only joints the monitor does not watch    -> unknown_joint_messages and missing_joint_messages
A third publisher cannot reorder the simulator's own samples (DDS keeps each writer's order):
its late samples are late duplicates, counted as such. The injector pauses around the restart.

    .venv/bin/python bench/bench_soak.py [--minutes 30] [--rate 2] [--clients 2] [--restart-at 0.5]
                                         [--model PATH] [--seed 1]
--minutes 2 is the development mode. Writes results/bench_soak.csv and .json.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

from common import (BIN, BRIDGE_PORT_LINE, Domain, SpunNode, cpu_seconds, foxglove_clients, load_average, print_table,
                    rss_mb, start, stop, write_results)

MS = 1_000_000
STREAMS = ("joint_states", "joint_commands")
KINDS = {
    "nan": {"rejected_non_finite": 1},
    "wrong_length": {"rejected_length_mismatch": 1},
    "zero_stamp": {"rejected_zero_stamp": 1},
    "truncated": {"rejected_undecodable": 1},
    "duplicated": {"rejected_duplicate_stamp": 1},
    "reordered": {"rejected_duplicate_stamp": 1},
    "name_order": {"rejected_duplicate_stamp": 1},
    "future_stamp": {"rejected_future_stamp": 1},
    "past_stamp": {"rejected_past_stamp": 1},
    "unknown_joints": {"unknown_joint_messages": 1, "missing_joint_messages": 1},
}
# Counters nothing in this run may move but the simulator's restart (below) and the kinds above.
MUST_STAY_ZERO = ("out_of_order", "gaps", "dropped_samples", "rejected_too_old", "rejected_missing_effort",
                  "rejected_missing_position")
RECENT_MS = 200
FAR_S = 30
SAMPLE_S = 5.0


# -- the injector (child process: bench_soak.py --injector OUT --rate R --seed S) ----------------
class Injector:
    """Bad messages on both streams at `rate` per second (exponential spacing).

    SIGUSR1 pauses, SIGUSR2 resumes; run_injector writes the tally (per stream and kind, in messages) on SIGINT.
    """

    def __init__(self, node, rate: float, seed: int) -> None:
        import numpy as np
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from sim_joint.interface import STREAM_QOS

        self.np, self.JointState = np, JointState
        self.rng = np.random.default_rng(seed)
        self.rate = rate
        self.pubs = {s: node.create_publisher(JointState, s, STREAM_QOS) for s in STREAMS}
        node.create_subscription(DiagnosticArray, "fault_label", self._on_label,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.tally: Counter = Counter()
        self.paused = False
        self.reference: tuple[int, float] | None = None   # (newest complete-window label stamp, when received)
        self.next_at = time.monotonic() + 1.0
        node.create_timer(0.02, self._on_timer)

    def _on_label(self, msg) -> None:
        states = {kv.value for s in msg.status for kv in s.values if kv.key == "state"}
        if states & {"classified", "low_confidence", "sensor_only"}:
            self.reference = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, time.monotonic())

    def _on_timer(self) -> None:
        now = time.monotonic()
        if now < self.next_at:
            return
        self.next_at = now + max(0.05, float(self.rng.exponential(1.0 / self.rate)))
        if self.paused or self.reference is None or now - self.reference[1] > 1.0:
            return
        kind = list(KINDS)[int(self.rng.integers(len(KINDS)))]
        stream = STREAMS[int(self.rng.integers(2))]
        for data in self.messages(kind, self.reference[0]):
            self.pubs[stream].publish(data)
            self.tally[f"{stream}/{kind}"] += 1

    def state(self, names, stamp_ns: int, position, effort=None):
        from fault_monitor.ros.stamps import to_time

        effort = [0.0] * len(names) if effort is None else effort
        msg = self.JointState(name=list(names), position=[float(x) for x in position],
                              velocity=[0.0] * len(names), effort=[float(x) for x in effort])
        msg.header.stamp = to_time(stamp_ns)
        return msg

    def messages(self, kind: str, newest_ns: int) -> list:
        from rclpy.serialization import serialize_message

        from sim_joint.robot import JOINT_NAMES

        names, zeros = list(JOINT_NAMES), [0.0] * len(JOINT_NAMES)
        recent = newest_ns - RECENT_MS * MS
        if kind == "nan":
            bad = list(zeros)
            bad[int(self.rng.integers(len(bad)))] = [math.nan, math.inf, -math.inf][int(self.rng.integers(3))]
            return [self.state(names, recent, bad)]
        if kind == "wrong_length":
            return [self.state(names, recent, zeros, zeros[:4])]
        if kind == "zero_stamp":
            return [self.state(names, 0, zeros)]
        if kind == "truncated":
            data = serialize_message(self.state(names, recent, zeros))
            return [data[: int(len(data) * self.rng.uniform(0.2, 0.95))]]
        if kind == "reordered":
            return [self.state(names, recent - 10 * MS, zeros), self.state(names, recent - 20 * MS, zeros)]
        if kind == "name_order":
            order = list(self.rng.permutation(len(names))[::-1] if self.rng.random() < 0.5 else
                         self.rng.permutation(len(names)))
            order = order if order != list(range(len(names))) else order[::-1]
            return [self.state([names[i] for i in order], recent, zeros)]
        if kind in ("future_stamp", "past_stamp"):
            return [self.state(names, newest_ns + (1 if kind == "future_stamp" else -1) * FAR_S * 10**9, zeros)]
        if kind == "unknown_joints":
            return [self.state(["gripper_finger_joint", "gripper_wrist_joint"], recent, [0.0, 0.0])]
        return [self.state(names, recent, zeros)]                                        # duplicated


def run_injector(out: Path, rate: float, seed: int) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("soak_injector")
    injector = Injector(node, rate, seed)
    done = threading.Event()
    signal.signal(signal.SIGUSR1, lambda *a: setattr(injector, "paused", True))
    signal.signal(signal.SIGUSR2, lambda *a: setattr(injector, "paused", False))
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *a: done.set())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)
    out.write_text(json.dumps(dict(injector.tally)))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# -- the clients (child process: bench_soak.py --clients-worker URL N) --------------------------
async def run_clients(url: str, count: int) -> dict:
    stop_event = asyncio.Event()
    loop = asyncio.get_running_loop()
    for s in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(s, stop_event.set)
    clients = await foxglove_clients(url, count)
    received = [Counter() for _ in clients]
    started = time.monotonic()
    while not stop_event.is_set():
        await asyncio.sleep(0.25)
        for i, client in enumerate(clients):
            for topic, _, _ in client.drain():
                received[i][topic] += 1
    elapsed = time.monotonic() - started
    closed = sum(client.ws.close_code is not None for client in clients)
    for client in clients:
        await client.close()
    return {"seconds": elapsed, "closed_by_server": closed,
            "per_client_msgs_per_s": [sum(r.values()) / elapsed for r in received],
            "per_topic": [dict(r) for r in received]}


# -- the bench --------------------------------------------------------------------------------
class Listener(SpunNode):
    """/fault_label (per message: when, stamp, all STALE?, every joint labelled?) and the latest /diagnostics."""

    def __init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        super().__init__("soak_listener")
        self.labels: list[tuple[float, int, bool, bool]] = []
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.diagnostics_at = 0.0
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(DiagnosticArray, "fault_label", self._on_label, qos)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics, qos)
        self.spin_in_thread()

    def _on_label(self, msg) -> None:
        stale = all(s.level == b"\x03" for s in msg.status)
        labelled = not stale and all(kv.value for s in msg.status for kv in s.values if kv.key == "label")
        self.labels.append((time.monotonic(), msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                            stale, labelled))

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values} | {"_message": status.message}
        self.diagnostics_at = time.monotonic()

    def first(self, after: float, what: str) -> tuple[float, int] | None:
        for t, stamp, stale, labelled in list(self.labels):
            if t > after and (stale if what == "stale" else labelled):
                return t, stamp
        return None


def schedule_text(seconds: float, seed: int) -> str:
    """Schedule a fault every 40 s of sim time on a joint in turn, each class in turn, healed after 15 s."""
    from fault_monitor.labels import FAULTS
    from sim_joint.robot import JOINT_NAMES

    lines = ["faults:"]
    t, i = 10.0, seed
    while t + 15.0 < seconds:
        joint, label = JOINT_NAMES[i % len(JOINT_NAMES)], FAULTS[i % len(FAULTS)].code
        lines += [f"  - {{at: {t:.1f}, joint: {joint}, label: {label}}}",
                  f"  - {{at: {t + 15.0:.1f}, joint: {joint}, label: clear}}"]
        t, i = t + 40.0, i + 1
    return "\n".join(lines) + "\n"


class Stack:
    """The soak's processes, their logs, and CPU / RSS samples of each."""

    def __init__(self, args: argparse.Namespace, env: dict, logs: Path) -> None:
        self.args, self.env, self.logs = args, env, logs
        self.procs: dict[str, subprocess.Popen] = {}
        self.stopped: set[str] = set()     # stopped on purpose: not a crash
        self.samples: list[dict] = []
        self.sims = 0

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        self.procs[name] = start(argv, self.env, self.logs / f"{name}.log")
        return self.procs[name]

    def start_sim(self, seconds: float) -> subprocess.Popen:
        self.sims += 1
        schedule = self.logs / f"schedule_{self.sims}.yaml"
        schedule.write_text(schedule_text(seconds, self.args.seed + self.sims))
        return self.start(f"sim_joint_{self.sims}", [str(BIN / "sim_joint"), "--ros-args", "-p",
                                                     f"schedule:={schedule}", "-p", f"seed:={self.sims}"])

    def sample(self) -> None:
        row = {"t": time.monotonic(), "load": load_average()}
        for name, proc in self.procs.items():
            if proc.poll() is None:
                try:
                    row[name] = (cpu_seconds(proc.pid), rss_mb(proc.pid))
                except (OSError, ValueError):
                    pass
        self.samples.append(row)

    def stop(self, name: str) -> None:
        self.stopped.add(name)
        stop(self.procs[name])

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None and n not in self.stopped]

    def log(self, name: str) -> str:
        path = self.logs / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""


def wait_until(predicate, timeout: float, what: str, stack: Stack) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        dead = stack.dead()
        if dead or time.monotonic() > end:
            tails = "\n".join(f"--- {n}:\n{stack.log(n)[-1500:]}" for n in (dead or stack.procs))
            raise SystemExit(f"bench_soak: {what} did not happen (dead: {dead}):\n{tails}")
        time.sleep(0.2)


def start_stack(stack: Stack, listener: Listener, tmp: Path) -> None:
    args = stack.args
    model = ["-p", f"model_path:={args.model}"] if args.model else []
    stack.start("monitor", [str(BIN / "monitor"), "--ros-args", *model])
    if args.clients:
        stack.start("bridge", [str(BIN / "dashboard_bridge"), "--ros-args", "-p", "port:=0"])
    wait_until(lambda: "monitoring" in stack.log("monitor"), 120, "the monitor's start", stack)
    stack.start_sim(args.minutes * 60 * args.restart_at + 60)
    wait_until(lambda: listener.first(0.0, "labelled") is not None, 120, "the first labels", stack)
    stack.start("injector", [str(BIN / "python"), __file__, "--injector", str(tmp / "tally.json"), "--rate",
                             str(args.rate), "--seed", str(args.seed)])
    if args.clients:
        wait_until(lambda: BRIDGE_PORT_LINE.search(stack.log("bridge")) is not None, 60, "the bridge's port", stack)
        port = BRIDGE_PORT_LINE.search(stack.log("bridge")).group(1)
        stack.start("clients", [str(BIN / "python"), __file__, "--clients-worker", f"ws://127.0.0.1:{port}",
                                str(args.clients)])


def restart_sim(stack: Stack, listener: Listener, remaining_s: float) -> dict:
    """Stop the simulator, start a new one; the injector pauses meanwhile. What the monitor made of it."""
    injector = stack.procs["injector"]
    injector.send_signal(signal.SIGUSR1)
    time.sleep(1.5)  # the injector's last messages written, its held stamps resolved
    old = stack.procs["sim_joint_1"]
    stopped = time.monotonic()
    stack.stop("sim_joint_1")
    time.sleep(2.0)
    stack.start_sim(remaining_s + 60)
    started = time.monotonic()
    wait_until(lambda: listener.first(started, "labelled") is not None, 120, "labels after the restart", stack)
    labelled = listener.first(started, "labelled")
    stale = listener.first(stopped, "stale")
    first_new = next((s for t, s, st, _ in list(listener.labels) if t > started and not st), None)
    time.sleep(3.0)
    injector.send_signal(signal.SIGUSR2)
    return {"old_sim_exit": old.returncode, "stale_after_stop_s": stale[0] - stopped if stale else None,
            "labels_after_new_sim_s": labelled[0] - started,
            "labels_after_first_new_hop_ms": (labelled[1] - first_new) / MS if first_new else None,
            "new_time_base_ahead_s": (first_new - last_stamp_before(listener, stopped)) / 1e9 if first_new else None}


def last_stamp_before(listener: Listener, t: float) -> int:
    return max(s for tt, s, st, _ in list(listener.labels) if tt <= t and not st)


def soak(stack: Stack, listener: Listener) -> dict:
    """Run for --minutes of streaming with one restart; samples every SAMPLE_S."""
    args = stack.args
    total = args.minutes * 60.0
    began = time.monotonic()
    restart = None
    streamed = 0.0
    while streamed < total:
        stack.sample()
        time.sleep(SAMPLE_S)
        streamed = time.monotonic() - began - (restart["downtime_s"] if restart else 0.0)
        if restart is None and streamed >= total * args.restart_at:
            t = time.monotonic()
            restart = restart_sim(stack, listener, total - streamed)
            restart["downtime_s"] = time.monotonic() - t
        dead = stack.dead()
        if dead:
            raise SystemExit(f"bench_soak: {dead} died:\n" + "\n".join(stack.log(n)[-3000:] for n in dead))
    stack.sample()
    return {"began": began, "ended": time.monotonic(), "restart": restart or {}}


def finish(stack: Stack, listener: Listener, tmp: Path) -> dict:
    """Stop the injector and clients, let /diagnostics catch up, stop the rest; exit codes and logs."""
    stack.stop("injector")
    clients = {}
    if "clients" in stack.procs:
        stack.stop("clients")   # it prints its figures as one JSON line into its log
        lines = stack.log("clients").strip().splitlines()
        clients = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {"error": stack.log("clients")}
    asked = time.monotonic()
    wait_until(lambda: listener.diagnostics_at > asked + 1.5, 30, "the final /diagnostics", stack)
    final = dict(listener.diagnostics)
    codes = {}
    for name in [n for n in stack.procs if n.startswith("sim_joint")] + ["bridge", "monitor"]:
        if name in stack.procs:
            alive = stack.procs[name].poll() is None or name in stack.stopped
            stack.stop(name)
            codes[name] = {"alive_at_end": alive, "exit": stack.procs[name].returncode}
    codes["injector"] = {"exit": stack.procs["injector"].returncode}
    tally = json.loads((tmp / "tally.json").read_text()) if (tmp / "tally.json").exists() else {}
    problems = {n: [w for w in ("Traceback", "callback failed") if w in stack.log(n)] for n in stack.procs}
    return {"final": final, "codes": codes, "tally": tally, "clients": clients, "log_problems": problems}


def counter_checks(tally: dict, final: dict) -> list[dict]:
    """Each counter of each stream: expected from the tally (and the one restart), found on /diagnostics."""
    rows = []
    for stream in STREAMS:
        values = final.get(f"monitor: input {stream}", {})
        expected: Counter = Counter()
        for key, n in tally.items():
            s, kind = key.split("/")
            if s == stream:
                for counter, per in KINDS[kind].items():
                    expected[counter] += per * n
        for counter in sorted(set(expected) | set(MUST_STAY_ZERO)):
            found = int(values.get(counter, -1))
            rows.append({"figure": f"{stream}: {counter}", "value": str(found),
                         "unit": f"expected {expected[counter]}", "check": "ok" if found == expected[counter] else
                         "MISMATCH"})
        base = int(values.get("restarts", -1)) + int(values.get("jumps_forward", -1))
        rows.append({"figure": f"{stream}: new time bases (restarts + jumps_forward)", "value": str(base),
                     "unit": "expected 1 (the simulator's restart)", "check": "ok" if base == 1 else "MISMATCH"})
        rows.append({"figure": f"{stream}: stalls (silences >= stale_timeout)", "value": values.get("stalls", "?"),
                     "unit": f"longest {values.get('longest_stall_s', '?')} s; >= 1 expected (the restart)",
                     "check": "ok" if int(values.get("stalls", 0)) >= 1 else "MISMATCH"})
    return rows


def usage(stack: Stack, name: str, at_end: bool, span_s: float = 60.0) -> tuple[float, float] | None:
    """CPU % of one core over the first (or last) span_s of a process's samples, and its RSS there (MB)."""
    rows = [(s["t"], *s[name]) for s in stack.samples if name in s]
    if len(rows) < 2:
        return None
    if at_end:
        last = rows[-1]
        first = next((r for r in rows if r[0] >= last[0] - span_s), rows[0])
        return 100 * (last[1] - first[1]) / max(last[0] - first[0], 1e-9), last[2]
    start_row = rows[min(2, len(rows) - 2)]   # past the start-up
    end_row = next((r for r in rows if r[0] >= start_row[0] + span_s), rows[-1])
    return 100 * (end_row[1] - start_row[1]) / max(end_row[0] - start_row[0], 1e-9), start_row[2]


def resource_rows(stack: Stack) -> list[dict]:
    rows = []
    for name in stack.procs:
        begin, end = usage(stack, name, False), usage(stack, name, True)
        if begin is None or end is None:
            continue
        growth = 100 * (end[1] / begin[1] - 1)
        rows.append({"figure": f"{name}: CPU start / end", "value": f"{begin[0]:.1f} / {end[0]:.1f}",
                     "unit": "% of one core (first and last minute)", "check": ""})
        check = ("ok" if growth <= 5 else "MISSED") if name == "monitor" else ""
        rows.append({"figure": f"{name}: resident memory start / end", "value": f"{begin[1]:.1f} / {end[1]:.1f}",
                     "unit": f"MB, growth {growth:+.2f} %" + (" (goal <= 5 %)" if name == "monitor" else ""),
                     "check": check})
    return rows


def label_rows(listener: Listener, run: dict) -> list[dict]:
    labels = [x for x in listener.labels if run["began"] <= x[0] <= run["ended"]]
    per_second = Counter(int(t - run["began"]) for t, *_ in labels)
    seconds = range(5, int(run["ended"] - run["began"]) - 5)
    rates = [per_second.get(s, 0) for s in seconds]
    simulated, first = 0.0, None   # per time base (a jump of more than 1 s starts a new one)
    hops = [s for _, s, stale, _ in labels if not stale]
    for previous, stamp in zip(hops, hops[1:]):
        first = previous if first is None else first
        if abs(stamp - previous) > 10**9:
            simulated, first = simulated + (previous - first) / 1e9, stamp
    simulated += (hops[-1] - first) / 1e9 if hops and first is not None else 0.0
    return [{"figure": "simulated time streamed", "value": f"{simulated / 60:.1f}", "unit": "min (at real rate)",
             "check": ""},
            {"figure": "/fault_label per second, mean / min (1 s bins)",
             "value": f"{len(labels) / (run['ended'] - run['began']):.2f} / {min(rates) if rates else 0}",
             "unit": "msg/s (one per 50 ms hop; STALE ones too)", "check": ""}]


def summary_rows(run: dict, end: dict, stack: Stack) -> list[dict]:
    final, codes = end["final"], end["codes"]
    lost = sum(int(final.get(f"monitor: input {s}", {}).get("dropped_samples", -1)) for s in STREAMS)
    crashed = [n for n, c in codes.items() if c.get("exit") not in (0, None) or c.get("alive_at_end") is False]
    problems = {n: w for n, w in end["log_problems"].items() if w}
    injected = sum(end["tally"].values())
    by_kind = Counter()
    for key, n in end["tally"].items():
        by_kind[key.split("/")[1]] += n
    r = run["restart"]
    loads = [s["load"][0] for s in stack.samples]
    rows = [{"figure": "samples lost (dropped_samples, both streams)", "value": str(lost), "unit": "goal 0",
             "check": "ok" if lost == 0 else "MISSED"},
            {"figure": "crashes (exit codes, processes gone, tracebacks, callback failures)",
             "value": str(len(crashed) + len(problems)), "unit": f"{crashed} {problems}",
             "check": "ok" if not crashed and not problems else "MISSED"},
            {"figure": "bad messages injected (both streams)", "value": str(injected),
             "unit": ", ".join(f"{kind} {n}" for kind, n in by_kind.most_common()), "check": ""},
            {"figure": "restart: STALE after the old simulator stopped",
             "value": f"{r.get('stale_after_stop_s', 0):.2f}", "unit": "s (stale_timeout 0.5 s)", "check": ""},
            {"figure": "restart: labels after the new simulator started",
             "value": f"{r.get('labels_after_new_sim_s', 0):.1f}",
             "unit": f"s wall (its start-up included); {r.get('labels_after_first_new_hop_ms')} ms of sensor time "
                     f"after the first hop of the new time base, {r.get('new_time_base_ahead_s', 0):.1f} s ahead",
             "check": ""},
            {"figure": "load average (1 min) start / mean / max / end",
             "value": f"{loads[0]:.2f} / {sum(loads) / len(loads):.2f} / {max(loads):.2f} / {loads[-1]:.2f}",
             "unit": f"{os.cpu_count()} CPUs", "check": ""}]
    if end["clients"]:
        c = end["clients"]
        rows.append({"figure": "bridge clients: messages per client per second",
                     "value": " / ".join(f"{x:.0f}" for x in c.get("per_client_msgs_per_s", [])),
                     "unit": f"{c.get('closed_by_server', '?')} closed by the server", "check": ""})
    return rows


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="streaming time (sim time at real rate)")
    parser.add_argument("--rate", type=float, default=2.0, help="bad messages per second (mean)")
    parser.add_argument("--clients", type=int, default=2, help="Foxglove clients on dashboard_bridge (0: no bridge)")
    parser.add_argument("--restart-at", type=float, default=0.5, help="fraction of the run at which sim restarts")
    parser.add_argument("--model", default="", help="monitor model_path (default: the shipped model)")
    parser.add_argument("--seed", type=int, default=1)
    return parser.parse_args(argv)


def main(argv: list[str]) -> int:
    if argv[:1] == ["--injector"]:
        return run_injector(Path(argv[1]), float(argv[3]), int(argv[5]))
    if argv[:1] == ["--clients-worker"]:
        print(json.dumps(asyncio.run(run_clients(argv[1], int(argv[2])))), flush=True)
        return 0
    args = parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp_dir, Domain() as domain:
        tmp = Path(tmp_dir)
        stack = Stack(args, domain.env, tmp / "logs")
        listener = Listener()
        load_at_start = load_average()
        try:
            start_stack(stack, listener, tmp)
            run = soak(stack, listener)
            end = finish(stack, listener, tmp)
        finally:
            for proc in stack.procs.values():
                stop(proc)
            listener.close()
        rows = summary_rows(run, end, stack) + label_rows(listener, run) + resource_rows(stack)
        rows += counter_checks(end["tally"], end["final"])
        print_table(rows)
        write_results("bench_soak", rows, {"minutes": args.minutes, "rate": args.rate, "clients": args.clients,
                                           "model": args.model or "shipped", "load_average_at_start": load_at_start,
                                           "restart": run["restart"], "tally": end["tally"],
                                           "exit_codes": end["codes"], "clients_detail": end["clients"],
                                           "final_diagnostics": end["final"],
                                           "load_series": [s["load"] for s in stack.samples]})
    return 1 if any(r["check"] in ("MISMATCH", "MISSED") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
