"""`demo` (`make demo`): sim_joint and monitor as two processes, a scripted fault schedule,
a live per-joint table, and a summary of detections, delays and false alarms.

    demo --duration 60            (make demo DURATION=60)
Ctrl-C stops both processes cleanly and still prints the summary.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fault_monitor.resources import share_path
from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id
from fault_monitor.scoring import Scorer

SCHEDULE = "config/demo_schedule.yaml"
REFRESH_S = 0.5


class DemoView:
    """Live state per joint from /fault_truth and /fault_label; fed by the demo's ROS node."""

    def __init__(self, joints: list[str], scorer: Scorer) -> None:
        self.joints = joints
        self.scorer = scorer
        self.truth: dict[str, tuple[str, int]] = {}
        self.rows: dict[str, dict] = {}
        self.start_ns: int | None = None
        self.last_stamp_ns = 0

    def on_truth(self, msg) -> None:
        from fault_monitor.ros.fault_label import status_values
        from fault_monitor.ros.stamps import parse_stamp, time_ns
        from fault_monitor.labels import get_label

        stamp = time_ns(msg.header.stamp)
        if self.start_ns is None:
            self.start_ns = stamp
        for status in msg.status:
            values = status_values(status)
            since = parse_stamp(values.get("since", "0")) or stamp
            self.truth[status.name] = (values["label"], since)
            self.scorer.add_truth(status.name, since, get_label(values["label"]))

    def on_label(self, msg) -> None:
        from fault_monitor.ros.fault_label import status_values
        from fault_monitor.ros.stamps import level_int, time_ns
        from fault_monitor.labels import get_label

        stamp = time_ns(msg.header.stamp)
        self.last_stamp_ns = max(self.last_stamp_ns, stamp)
        for status in msg.status:
            values = status_values(status)
            label = get_label(values["label"]) if values.get("label") else None
            if values.get("state") != "stale":
                self.scorer.add_prediction(status.name, stamp, label)
            self.rows[status.name] = {"label": values.get("label") or "-", "confidence": values.get("confidence", ""),
                                      "raw": values.get("raw_label") or "-", "level": level_int(status.level),
                                      "state": values.get("state", "")}

    def table(self) -> str:
        t = (self.last_stamp_ns - self.start_ns) / 1e9 if self.start_ns and self.last_stamp_ns else 0.0
        lines = [f"fault_monitor demo   sim time {t:6.1f} s", "",
                 f"{'joint':16s} {'truth':6s} {'label':6s} {'conf':>6s} {'raw':5s} {'level':6s} {'delay ms':>9s}"]
        levels = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
        for joint in self.joints:
            truth, since = self.truth.get(joint, ("?", 0))
            row = self.rows.get(joint, {})
            delay = ""
            if truth not in ("?", "F10") and row.get("label") == truth:
                detections = [p for p in self.scorer.predictions.get(joint, []) if p[0] >= since and p[1]
                              and p[1].code == truth]
                if detections:
                    delay = f"{(detections[0][0] - since) / 1e6:.0f}"
            lines.append(f"{joint:16s} {truth:6s} {row.get('label', '-'):6s} {row.get('confidence', ''):>6s} "
                         f"{row.get('raw', '-'):5s} {levels.get(row.get('level', -1), ''):6s} {delay:>9s}")
        return "\n".join(lines)


def _bin(name: str) -> str:
    candidate = Path(sys.executable).parent / name
    return str(candidate) if candidate.exists() else name


def run_demo(duration: float, schedule: Path, model: str | None, log_dir: Path) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray

    from sim_joint.robot import JOINT_NAMES

    owns_domain = "ROS_DOMAIN_ID" not in os.environ
    domain = claim_domain_id() if owns_domain else int(os.environ["ROS_DOMAIN_ID"])
    env = localhost_env(domain)
    monitor_args = [_bin("monitor"), "--ros-args"] + (["-p", f"model_path:={model}"] if model else [])
    sim_args = [_bin("sim_joint"), "--ros-args", "-p", f"schedule:={schedule}", "-p", f"duration:={duration + 1.0}"]
    logs = {name: open(log_dir / f"{name}.log", "wb") for name in ("monitor", "sim_joint")}
    procs: dict[str, subprocess.Popen] = {}
    scorer = Scorer()
    view = DemoView(list(JOINT_NAMES), scorer)
    interrupted = False
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("demo_view", context=context)
    node.create_subscription(DiagnosticArray, "fault_label", view.on_label, QoSProfile(depth=100))
    node.create_subscription(DiagnosticArray, "fault_truth", view.on_truth, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    previous = signal.getsignal(signal.SIGINT)

    def on_sigint(signum, frame):
        nonlocal interrupted
        interrupted = True

    signal.signal(signal.SIGINT, on_sigint)
    tty = sys.stdout.isatty()
    code = 0
    try:
        procs["monitor"] = subprocess.Popen(monitor_args, env=env, stdout=logs["monitor"], stderr=subprocess.STDOUT)
        procs["sim_joint"] = subprocess.Popen(sim_args, env=env, stdout=logs["sim_joint"], stderr=subprocess.STDOUT)
        print(f"demo: sim_joint + monitor in ROS domain {domain} for {duration:.0f} s "
              f"(schedule {schedule}; logs in {log_dir})", flush=True)
        next_print = time.monotonic()
        last_plain = 0.0
        while not interrupted:
            executor.spin_once(timeout_sec=0.05)
            for name, proc in procs.items():
                if proc.poll() is not None and not (name == "sim_joint" and proc.returncode == 0):
                    logs[name].flush()
                    tail = (log_dir / f"{name}.log").read_text(errors="replace")[-2000:]
                    print(f"\ndemo: {name} exited with code {proc.returncode}:\n{tail}", file=sys.stderr)
                    code = 1
            if code or procs["sim_joint"].poll() is not None:
                break
            now = time.monotonic()
            if now >= next_print:
                next_print = now + REFRESH_S
                if tty:
                    sys.stdout.write("\x1b[H\x1b[J" + view.table() + "\n")
                    sys.stdout.flush()
                elif now - last_plain >= 10.0:
                    last_plain = now
                    print(view.table() + "\n", flush=True)
    finally:
        for name in ("sim_joint", "monitor"):
            proc = procs.get(name)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        signal.signal(signal.SIGINT, previous)
        if owns_domain:
            release_domain_id(domain)
    print(view.table())
    print("\nsummary" + (" (interrupted)" if interrupted else "") + ":")
    print(scorer.report().text())
    return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=float(os.environ.get("DURATION", 60)),
                        help="simulated seconds (default 60, or $DURATION)")
    parser.add_argument("--schedule", type=Path, default=None, help=f"fault schedule (default {SCHEDULE})")
    parser.add_argument("--model", default=None, help="model .pt (default: the shipped model)")
    parser.add_argument("--log-dir", type=Path, default=None, help="where the two processes' logs go")
    args = parser.parse_args(argv)
    if args.duration <= 0:
        parser.error("--duration must be > 0")
    schedule = args.schedule or share_path(SCHEDULE)
    if not schedule.is_file():
        parser.error(f"--schedule {schedule}: no such file")
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="fault_monitor_demo_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    return run_demo(args.duration, schedule, args.model, log_dir)


if __name__ == "__main__":
    sys.exit(main())
