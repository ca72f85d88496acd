"""`demo` (`make demo`): sim_joint and monitor as two processes, with a scripted fault schedule.

A live per-joint table, and a summary of detections, delays and false alarms.

    demo --duration 60            (make demo DURATION=60)
Ctrl-C stops both processes cleanly and still prints the summary.

    demo --offline                the same run without ROS, deterministic: sim_joint's simulator
                                  with its defaults and the schedule writes a bag (in the log
                                  directory), which replay's offline path (the monitor's
                                  pipeline) scores; the same summary, in about a minute
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from fault_monitor import processes
from fault_monitor.output_paths import OutputPathError, prepare_directory
from fault_monitor.resources import share_path
from fault_monitor.ros.env import claim_domain_id, localhost_env, release_domain_id
from fault_monitor.scoring import Scorer

if TYPE_CHECKING:
    from sim_joint.schedule import ScheduledFault   # pinocchio: only once the arguments are read

SCHEDULE = "config/demo_schedule.yaml"
REFRESH_S = 0.5
MONITOR_READY_S = 120.0   # the monitor's start-up (torch, the model) on a slow, loaded machine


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


class DemoRun:
    """The two processes and the view's ROS node of one demo run."""

    def __init__(self, duration: float, schedule: Path, model: str | None, log_dir: Path) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from sim_joint.robot import JOINT_NAMES

        self.owns_domain = "ROS_DOMAIN_ID" not in os.environ
        self.domain = claim_domain_id() if self.owns_domain else int(os.environ["ROS_DOMAIN_ID"])
        self.env = localhost_env(self.domain)
        self.log_dir = log_dir
        self.args = {"monitor": [_bin("monitor"), "--ros-args"] + (["-p", f"model_path:={model}"] if model else []),
                     "sim_joint": [_bin("sim_joint"), "--ros-args", "-p", f"schedule:={schedule}", "-p",
                                   f"duration:={duration + 1.0}"]}
        self.procs: dict[str, subprocess.Popen] = {}
        self.scorer = Scorer()
        self.view = DemoView(list(JOINT_NAMES), self.scorer)
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=self.domain,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("demo_view", context=self.context)
        self.node.create_subscription(DiagnosticArray, "fault_label", self.view.on_label, QoSProfile(depth=100))
        self.node.create_subscription(DiagnosticArray, "fault_truth", self.view.on_truth, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)

    def start(self, interrupted, ready_timeout_s: float = MONITOR_READY_S) -> str | None:
        """Start the monitor, wait until it subscribes /joint_states, then the simulator; or say why not.

        The monitor takes seconds to start (torch, the model); started together, the simulator's
        first fault (at 4 s) came and went before it listened, on a loaded machine.
        """
        self.procs["monitor"] = processes.start(self.args["monitor"], self.env, self.log_dir / "monitor.log")
        deadline = time.monotonic() + ready_timeout_s
        while self.node.count_subscribers("/joint_states") < 1:
            if interrupted():
                return None
            if self.procs["monitor"].poll() is not None:
                return self.failed()
            if time.monotonic() > deadline:
                return f"monitor did not subscribe /joint_states within {ready_timeout_s:.0f} s"
            time.sleep(0.1)
        self.procs["sim_joint"] = processes.start(self.args["sim_joint"], self.env, self.log_dir / "sim_joint.log")
        return None

    def failed(self) -> str | None:
        """Why a process ended early (the simulator ending with 0 at its duration is the normal end)."""
        for name, proc in self.procs.items():
            if proc.poll() is not None and not (name == "sim_joint" and proc.returncode == 0):
                return f"{name} exited with code {proc.returncode}:\n{processes.log_tail(proc)}"
        return None

    def finished(self) -> bool:
        return "sim_joint" in self.procs and self.procs["sim_joint"].poll() is not None

    def close(self) -> None:
        import rclpy

        for name in ("sim_joint", "monitor"):
            if name in self.procs:
                processes.stop(self.procs[name])
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        if self.owns_domain:
            release_domain_id(self.domain)


def run_demo(duration: float, schedule: Path, model: str | None, log_dir: Path) -> int:
    interrupted = False

    def on_sigint(signum, frame):
        nonlocal interrupted
        interrupted = True

    run = DemoRun(duration, schedule, model, log_dir)
    previous = signal.signal(signal.SIGINT, on_sigint)
    code = 0
    try:
        print(f"demo: starting the monitor in ROS domain {run.domain} (logs in {log_dir}) ...", flush=True)
        failure = run.start(lambda: interrupted)
        if failure:
            print(f"\ndemo: {failure}", file=sys.stderr)
            code = 1
        else:
            print(f"demo: sim_joint + monitor for {duration:.0f} s (schedule {schedule})", flush=True)
            code = _show_until_done(run, lambda: interrupted)
    finally:
        run.close()
        signal.signal(signal.SIGINT, previous)
    print(run.view.table())
    print("\nsummary" + (" (interrupted)" if interrupted else "") + ":")
    print(run.scorer.report().text())
    return code


def run_offline(duration: float, schedule: Path, events: tuple[ScheduledFault, ...], model: str | None,
                log_dir: Path) -> int:
    """Run the demo's simulation (sim_joint's default parameters, the schedule's events) as a bag, replayed offline."""
    from fault_monitor.generate_bags import write_scenario_bag
    from fault_monitor.model_io import default_model_path, load_model
    from fault_monitor.replay import ReplayOptions, replay_offline
    from fault_monitor.scenarios import Scenario
    from sim_joint.trajectory import SineTrajectory

    seconds = duration + 1.0   # as the live demo runs sim_joint
    events = tuple(e for e in events if e.time_s < seconds)
    scenario = Scenario("demo", str(schedule), "the demo's schedule, offline", seconds, 0, 0.0, 1.0, SineTrajectory(),
                        events)
    bag = log_dir / "demo.mcap"
    print(f"demo --offline: simulating {seconds:.0f} s (schedule {schedule}) into {bag} ...", flush=True)
    write_scenario_bag(scenario, bag)
    _, score = replay_offline(bag, load_model(model or str(default_model_path())), ReplayOptions(timeline=False),
                              write_bag=False)
    print("\nsummary (offline):")
    print(score.text() if score is not None else "no /fault_truth in the bag")
    return 0


def _show_until_done(run: DemoRun, interrupted) -> int:
    """Spin the view and refresh the table until the simulation ends, a process fails or Ctrl-C."""
    tty = sys.stdout.isatty()
    next_print, last_plain = time.monotonic(), 0.0
    while not interrupted():
        run.executor.spin_once(timeout_sec=0.05)
        failure = run.failed()
        if failure:
            print(f"\ndemo: {failure}", file=sys.stderr)
            return 1
        if run.finished():
            return 0
        now = time.monotonic()
        if now >= next_print:
            next_print = now + REFRESH_S
            if tty:
                sys.stdout.write("\x1b[H\x1b[J" + run.view.table() + "\n")
                sys.stdout.flush()
            elif now - last_plain >= 10.0:
                last_plain = now
                print(run.view.table() + "\n", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=float(os.environ.get("DURATION", 60)),
                        help="simulated seconds (default 60, or $DURATION)")
    parser.add_argument("--schedule", type=Path, default=None, help=f"fault schedule (default {SCHEDULE})")
    parser.add_argument("--model", default=None, help="model .pt (default: the shipped model)")
    parser.add_argument("--log-dir", type=Path, default=None, help="where the two processes' logs go")
    parser.add_argument("--offline", action="store_true", help="no ROS: the same simulation as a bag through the "
                        "monitor's pipeline (replay's offline path), deterministic")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration must be a finite number > 0, got {args.duration}")
    schedule = args.schedule or share_path(SCHEDULE)
    if not schedule.is_file():
        parser.error(f"--schedule {schedule}: no such file")
    from sim_joint.schedule import ScheduleError, load_schedule   # pinocchio: only once the arguments are read
    try:
        events = tuple(load_schedule(schedule))   # sim_joint would refuse it, but only after the monitor had started
    except ScheduleError as exc:
        parser.error(f"--schedule {exc}")
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="fault_monitor_demo_"))
    try:
        prepare_directory(log_dir, "--log-dir")
    except OutputPathError as exc:
        parser.error(str(exc))
    if args.offline:
        return run_offline(args.duration, schedule, events, args.model, log_dir)
    return run_demo(args.duration, schedule, args.model, log_dir)


if __name__ == "__main__":
    sys.exit(main())
