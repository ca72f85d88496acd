"""Monitor benchmarks (issue 4); every figure is printed and written to results/.

1. CPU of `monitor` on the 2 x 1 kHz streams of 6 joints from `sim_joint`, as a ratio to a
   bare rclpy subscriber (EventsExecutor, same QoS) receiving the same streams in the same
   run, and as % of one core; samples lost over the run; for both executors.
2. Latency from the arrival of a window's last sample to the /fault_label publish (the
   `latency_ms` the monitor reports): p50 / p99; and the node's own work per hop measured
   in process without DDS (enqueue/flush as the callbacks do), with its forward pass.
3. Detection delay from fault onset to the first correct debounced label, per class,
   median and p95, over >= 50 onsets (offline through the same MonitorPipeline, faster
   than real time).
4. False alarms over >= 10 simulated minutes of healthy operation.

    .venv/bin/python bench/bench_monitor.py [--seconds 60] [--healthy-minutes 10] [--onsets-per-class 6]
                                            [--skip-live | --skip-offline]
Writes results/bench_monitor_live.* (1, 2), bench_monitor_offline.* and bench_monitor_delay.* (3, 4).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from common import BIN, Domain, cpu_seconds, print_table, start, stop, write_results

from fault_monitor.labels import FAULTS
from fault_monitor.model_io import load_model
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig, feed_streams
from fault_monitor.scoring import Scorer
from sim_joint.faults import sample_fault
from sim_joint.protocols import random_trajectory
from sim_joint.robot import JOINT_NAMES, load_robot
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig

MS = 1_000_000

BARE = r"""
import rclpy, signal, sys
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from rclpy.signals import SignalHandlerOptions
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("bare_subscriber")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
count = [0]
def on_msg(msg):
    count[0] += 1
node.create_subscription(JointState, "joint_states", on_msg, qos)
node.create_subscription(JointState, "joint_commands", on_msg, qos)
ex = EventsExecutor(); ex.add_node(node)
# spin_once slices, as the monitor's run_node: EventsExecutor.spin() busy-waits in rclpy 7.1
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
while not stop:
    ex.spin_once(timeout_sec=0.1)
"""

LISTENER = r"""
import json, sys, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("bench_listener")
latency, diag = [], {}
def on_label(msg):
    v = {kv.key: kv.value for kv in msg.status[0].values}
    if v.get("state") in ("classified", "low_confidence"):
        latency.append(float(v["latency_ms"]))
def on_diag(msg):
    for s in msg.status:
        diag[s.name] = {kv.key: kv.value for kv in s.values}
node.create_subscription(DiagnosticArray, "fault_label", on_label, QoSProfile(depth=100))
node.create_subscription(DiagnosticArray, "diagnostics", on_diag, QoSProfile(depth=100))
ex = EventsExecutor(); ex.add_node(node)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.1)
json.dump({"latency": latency, "diagnostics": diag}, open(sys.argv[2], "w"))
"""


def live_run(seconds: float, executor: str, tmp: Path) -> dict:
    with Domain() as domain:
        (tmp / "bare.py").write_text(BARE)
        (tmp / "listener.py").write_text(LISTENER)
        monitor = start([str(BIN / "monitor"), "--ros-args", "-p", f"executor:={executor}"], domain.env,
                        tmp / f"monitor_{executor}.log")
        bare = start([str(BIN / "python"), str(tmp / "bare.py")], domain.env, tmp / "bare.log")
        time.sleep(4.0)  # model load and discovery before the stream starts
        sim = start([str(BIN / "sim_joint"), "--ros-args", "-p", f"duration:={seconds + 15}"], domain.env,
                    tmp / "sim.log")
        time.sleep(6.0)  # first windows filled, discovery settled
        listener = start([str(BIN / "python"), str(tmp / "listener.py"), str(seconds), str(tmp / "out.json")],
                         domain.env, tmp / "listener.log")
        time.sleep(2.0)
        c_monitor, c_bare, t0 = cpu_seconds(monitor.pid), cpu_seconds(bare.pid), time.monotonic()
        time.sleep(seconds - 4.0)
        elapsed = time.monotonic() - t0
        monitor_cpu = (cpu_seconds(monitor.pid) - c_monitor) / elapsed
        bare_cpu = (cpu_seconds(bare.pid) - c_bare) / elapsed
        listener.wait(timeout=60)
        for proc in (sim, monitor, bare):
            stop(proc)
        out = json.loads((tmp / "out.json").read_text())
    diag = out["diagnostics"]
    states = diag.get("monitor: input joint_states", {})
    commands = diag.get("monitor: input joint_commands", {})
    lost = sum(int(d.get(k, 0)) for d in (states, commands) for k in ("dropped_samples",))
    latency = np.array(out["latency"])
    return {"monitor_cpu": monitor_cpu, "bare_cpu": bare_cpu, "lost": lost,
            "messages": int(states.get("messages", 0)) + int(commands.get("messages", 0)),
            "gaps": int(states.get("gaps", 0)) + int(commands.get("gaps", 0)),
            "latency_p50": float(np.percentile(latency, 50)) if latency.size else float("nan"),
            "latency_p99": float(np.percentile(latency, 99)) if latency.size else float("nan"),
            "latency_n": int(latency.size)}


def hop_cost(model, seconds: float = 10.0) -> dict:
    """The node's own work per hop, in process and without DDS: messages enqueued one at a
    time exactly as the node's callbacks do, flush when due; the flushes that classified."""
    streams = ArmSimulator(SimConfig(seed=3)).run(int(seconds * 1000))
    pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES))
    names = list(JOINT_NAMES)
    flush_ms = []
    for k in range(streams.n):
        stamp = 10**18 + k * MS
        if pipeline.enqueue("joint_states", stamp, names, (streams["q_sensor"][k].tolist(),
                                                            streams["tau_meas"][k].tolist()), time.perf_counter_ns()):
            pipeline.flush()
        if pipeline.enqueue("joint_commands", stamp, names, (streams["q_ref"][k].tolist(),), time.perf_counter_ns()):
            classified = len(pipeline.inference_ms)
            started = time.perf_counter_ns()
            pipeline.flush()
            if len(pipeline.inference_ms) > classified:
                flush_ms.append((time.perf_counter_ns() - started) / 1e6)
    skip = 5  # the first forward passes allocate
    flush, inference = np.array(flush_ms[skip:]), np.array(pipeline.inference_ms[skip:])
    return {"hop_p50": float(np.percentile(flush, 50)), "hop_p99": float(np.percentile(flush, 99)),
            "inference_p50": float(np.percentile(inference, 50)), "inference_p99": float(np.percentile(inference, 99)),
            "hops": int(flush.size)}


def replay_through_pipeline(model, streams, pipeline: MonitorPipeline, scorer: Scorer, t0_ns: int) -> None:
    stamps = t0_ns + np.arange(streams.n, dtype=np.int64) * MS
    for j, joint in enumerate(JOINT_NAMES):
        scorer.add_truth_series(joint, stamps, streams.label[:, j])
    for stamp, verdicts in feed_streams(pipeline, stamps, JOINT_NAMES, streams["q_sensor"], streams["tau_meas"],
                                        streams["q_ref"]):
        for v in verdicts:
            scorer.add_prediction(v.joint, stamp, v.label)


def detection_delays(model, onsets_per_class: int, seed: int = 2024) -> tuple[list[dict], dict]:
    rng = np.random.default_rng(seed)
    torque = load_robot().torque_limit
    rows, all_events = [], []
    for label in FAULTS:
        scorer = Scorer()
        for i in range(onsets_per_class):
            joint = int(rng.integers(len(JOINT_NAMES)))
            onset = float(rng.uniform(2.0, 3.0))
            fault = sample_fault(label, float(torque[joint]), rng)
            cfg = SimConfig(trajectory=random_trajectory(rng), payload_kg=float(rng.uniform(0, 3)),
                            noise=NoiseConfig(scale=float(rng.uniform(0.5, 2.0))), seed=int(rng.integers(2**31)))
            streams = ArmSimulator(cfg, schedule=[ScheduledFault(onset, joint, fault)]).run(int((onset + 4.0) * 1000))
            pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES))
            t0 = (1000 + 100 * i) * 1_000_000_000
            replay_through_pipeline(model, streams, pipeline, scorer, t0)
        report = scorer.report()
        faults = [e for e in report.events]
        delays = [e.delay_ms for e in faults if e.detected]
        all_events += faults
        rows.append({"class": label.code, "onsets": len(faults), "detected": sum(e.detected for e in faults),
                     "median_ms": f"{np.median(delays):.0f}" if delays else "-",
                     "p95_ms": f"{np.percentile(delays, 95):.0f}" if delays else "-",
                     "false_alarms": len(report.false_alarms)})
    delays = [e.delay_ms for e in all_events if e.detected]
    summary = {"onsets": len(all_events), "detected": sum(e.detected for e in all_events),
               "median_ms": float(np.median(delays)) if delays else float("nan"),
               "p95_ms": float(np.percentile(delays, 95)) if delays else float("nan")}
    return rows, summary


def healthy_false_alarms(model, minutes: float, seed: int = 77) -> dict:
    rng = np.random.default_rng(seed)
    scorer = Scorer()
    episodes = int(np.ceil(minutes))
    for i in range(episodes):
        cfg = SimConfig(trajectory=random_trajectory(rng), payload_kg=float(rng.uniform(0, 3)),
                        noise=NoiseConfig(scale=float(rng.uniform(0.5, 2.0))), seed=int(rng.integers(2**31)))
        streams = ArmSimulator(cfg).run(60_000)
        pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES))
        replay_through_pipeline(model, streams, pipeline, scorer, (5000 + 100 * i) * 1_000_000_000)
    report = scorer.report()
    wrong = sum(1 for preds in scorer.predictions.values() for _, lab in preds if lab is not None and lab.is_fault)
    return {"minutes": episodes, "false_alarms": len(report.false_alarms), "fault_hops": wrong,
            "hops": sum(len(p) for p in scorer.predictions.values()),
            "examples": [f"{fa.joint} {fa.predicted}" for fa in report.false_alarms[:10]]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--healthy-minutes", type=float, default=10.0)
    parser.add_argument("--onsets-per-class", type=int, default=6)
    parser.add_argument("--skip-live", action="store_true", help="only the offline figures (3, 4)")
    parser.add_argument("--skip-offline", action="store_true", help="only the live figures (1, 2)")
    args = parser.parse_args()
    model = load_model()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_live:
            for executor in ("events", "single"):
                r = live_run(args.seconds, executor, Path(tmp))
                rows += [
                    {"figure": f"monitor CPU ({executor} executor)", "value": f"{100 * r['monitor_cpu']:.1f}",
                     "unit": "% of one core"},
                    {"figure": "bare subscriber CPU (events, same run)", "value": f"{100 * r['bare_cpu']:.1f}",
                     "unit": "% of one core"},
                    {"figure": f"monitor / bare subscriber ({executor})",
                     "value": f"{r['monitor_cpu'] / r['bare_cpu']:.2f}", "unit": "ratio (goal <= 1.3)"},
                    {"figure": f"samples lost ({executor}, {args.seconds:.0f} s)", "value": str(r["lost"]),
                     "unit": f"of {r['messages']} messages, {r['gaps']} gaps"},
                    {"figure": f"/fault_label latency p50 ({executor})", "value": f"{r['latency_p50']:.2f}",
                     "unit": "ms"},
                    {"figure": f"/fault_label latency p99 ({executor})", "value": f"{r['latency_p99']:.2f}",
                     "unit": f"ms (goal <= 5; n={r['latency_n']})"},
                ]
    if not args.skip_live:
        cost = hop_cost(model)
        rows += [{"figure": "hop in process, no DDS: write + fuse + classify, p50 / p99",
                  "value": f"{cost['hop_p50']:.2f} / {cost['hop_p99']:.2f}", "unit": f"ms over {cost['hops']} hops"},
                 {"figure": "of which the forward pass of 6 windows, p50 / p99",
                  "value": f"{cost['inference_p50']:.2f} / {cost['inference_p99']:.2f}", "unit": "ms, 1 thread"}]
    if rows:
        print_table(rows)
        write_results("bench_monitor_live", rows, {"seconds": args.seconds, "model": model.model_id})
    if args.skip_offline:
        return
    delay_rows, delay = detection_delays(model, args.onsets_per_class)
    offline = [{"figure": "detection delay median (all classes)", "value": f"{delay['median_ms']:.0f}",
                "unit": f"ms over {delay['detected']}/{delay['onsets']} detected onsets (goal <= 500)"},
               {"figure": "detection delay p95 (all classes)", "value": f"{delay['p95_ms']:.0f}",
                "unit": "ms (goal <= 1000)"}]
    healthy = healthy_false_alarms(model, args.healthy_minutes)
    offline.append({"figure": f"false alarms in {healthy['minutes']} healthy minutes",
                    "value": str(healthy["false_alarms"]),
                    "unit": f"label changes (goal 0); fault-labelled hops {healthy['fault_hops']}/{healthy['hops']}"})
    print()
    print_table(offline)
    print()
    print_table(delay_rows)
    write_results("bench_monitor_offline", offline, {"model": model.model_id, "healthy": healthy})
    write_results("bench_monitor_delay", delay_rows, {"onsets_per_class": args.onsets_per_class,
                                                       "model": model.model_id})

if __name__ == "__main__":
    main()
