"""Monitor benchmarks: the live node's cost and latency, the pipeline's per-stage cost, detection offline.

1. Live (sim_joint, monitor, a bare rclpy subscriber and a listener as four processes): CPU
   of `monitor` on the 2 x 1 kHz streams of 6 joints as a ratio to a bare subscriber
   (EventsExecutor, typed JointState callbacks, same QoS) receiving the same streams over the
   same interval; samples lost (gaps and dropped samples on /diagnostics) and every reject;
   /fault_label latency (the monitor's `latency_ms`: the window's last sample's arrival ->
   publish) p50 / p99; labels per second; the monitor's resident memory, sampled each second.
   Both executors, --seconds each; then --memory-minutes with the EventsExecutor for the
   memory growth (RSS at the end against RSS after the first minute).
2. In process, no DDS, the shipped path (MonitorPipeline.add on CDR bytes, one message at a
   time): the cost of a message that completes no hop, of one that does, and where a hop's time
   goes (decode + write, residual front end, windows + classifier input, forward pass, tracker,
   verdicts, /fault_label message); the residual front end (ResidualFilter.process, a hop of
   50 samples at a time) per sample against the 1 ms budget.
3. Offline through the same MonitorPipeline (fault_monitor.pipeline.feed.feed_arrays, faster
   than real time): --onsets-per-class onsets of each fault class (random joint, trajectory,
   payload, noise, severity), and --healthy-minutes of healthy operation. An onset is
   OBSERVABLE when the residual front end can tell its class from every other on its joint
   (observability.py, with the injected fault's true size) in `debounce` consecutive hops;
   detection is counted over observable onsets (all onsets beside it), delays over detected
   observable onsets; false alarms in the healthy minutes, and during faults on the joints
   that are not faulty (bystanders) and on the faulty joint (a wrong fault label), per class.

    .venv/bin/python bench/bench_monitor.py [--seconds 60] [--memory-minutes 10] [--healthy-minutes 10]
                                            [--onsets-per-class 6] [--model PATH] [--baseline-tree DIR]
                                            [--tag T] [--skip-live | --skip-offline]
Writes results/bench_monitor_live.* (1, 2), bench_monitor_offline.* and bench_monitor_delay.* (3); with --tag T,
bench_monitor_live_T.* and so on.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from common import BIN, Domain, cpu_seconds, load_average, print_table, rss_mb, start, stop, write_results

from fault_monitor.labels import FAULTS, alpha_refusal
from fault_monitor.model_input import InputSpec
from fault_monitor.model_io import LoadedModel, default_model_path, load_model
from fault_monitor.observability import ambiguity_set, hidden_modes
from fault_monitor.pipeline import MonitorPipeline, PipelineConfig
from fault_monitor.pipeline.feed import encode_joint_states, feed_arrays
from fault_monitor.residuals import RESIDUAL_FIELDS, ResidualFilter
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.scoring import Scorer
from sim_joint.faults import JointFault, sample_fault
from sim_joint.protocols import random_trajectory
from sim_joint.robot import JOINT_NAMES, load_robot
from sim_joint.simulator import ArmSimulator, NoiseConfig, ScheduledFault, SimConfig

MS = 1_000_000
HOP = 50

BARE = r"""
import json, rclpy, signal, sys
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from rclpy.signals import SignalHandlerOptions
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("bare_subscriber")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
seen = {}   # per topic: messages, last stamp (ms), samples missing between stamps (the same count as the monitor's)
def subscribe(topic):
    state = seen[topic] = {"messages": 0, "last": -1, "lost": 0, "gaps": 0}
    def on_msg(msg):
        stamp = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + 500_000) // 1_000_000
        state["messages"] += 1
        if state["last"] >= 0 and 1 < stamp - state["last"] <= 1000:
            state["lost"] += stamp - state["last"] - 1
            state["gaps"] += 1
        state["last"] = max(state["last"], stamp)
    node.create_subscription(JointState, topic, on_msg, qos)
subscribe("joint_states")
subscribe("joint_commands")
ex = EventsExecutor(); ex.add_node(node)
# spin_once slices, as the monitor's run_node: EventsExecutor.spin() busy-waits in rclpy 7.1
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
while not stop:
    ex.spin_once(timeout_sec=0.1)
json.dump(seen, open(sys.argv[1], "w"))
"""

LISTENER = r"""
import json, sys, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node("bench_listener")
latency, diag, labels = [], {}, [0]
def on_label(msg):
    labels[0] += 1
    v = {kv.key: kv.value for kv in msg.status[0].values}
    if v.get("state") in ("classified", "low_confidence", "sensor_only"):
        latency.append(float(v["latency_ms"]))
def on_diag(msg):
    for s in msg.status:
        diag[s.name] = {kv.key: kv.value for kv in s.values}
node.create_subscription(DiagnosticArray, "fault_label", on_label, QoSProfile(depth=100))
node.create_subscription(DiagnosticArray, "diagnostics", on_diag, QoSProfile(depth=100))
ex = EventsExecutor(); ex.add_node(node)
start = time.monotonic()
end = start + float(sys.argv[1])
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.1)
json.dump({"latency": latency, "diagnostics": diag, "labels": labels[0], "seconds": time.monotonic() - start},
          open(sys.argv[2], "w"))
"""


# -- 1. live --------------------------------------------------------------------------------
def live_run(seconds: float, executor: str, tmp: Path, model_path: str, tree: str | None = None) -> dict:
    """Run sim_joint, monitor, a bare subscriber and a listener; CPU and RSS over the same `seconds`.

    `tree`: a copy of another version's fault_monitor/ (and sim_joint/) for the monitor to run instead of
    this checkout's.
    """
    with Domain() as domain:
        (tmp / "bare.py").write_text(BARE)
        (tmp / "listener.py").write_text(LISTENER)
        env = domain.env | ({"PYTHONPATH": tree} if tree else {})
        monitor = start([str(BIN / "monitor"), "--ros-args", "-p", f"executor:={executor}", "-p",
                         f"model_path:={model_path}"], env, tmp / f"monitor_{executor}.log")
        bare = start([str(BIN / "python"), str(tmp / "bare.py"), str(tmp / "bare.json")], domain.env, tmp / "bare.log")
        time.sleep(4.0)  # model load and discovery before the stream starts
        sim = start([str(BIN / "sim_joint"), "--ros-args", "-p", f"duration:={seconds + 30}"], domain.env,
                    tmp / "sim.log")
        time.sleep(6.0)  # first windows filled, discovery settled
        listener = start([str(BIN / "python"), str(tmp / "listener.py"), str(seconds), str(tmp / "out.json")],
                         domain.env, tmp / "listener.log")
        time.sleep(2.0)
        load_before = load_average()
        c_monitor, c_bare, t0 = cpu_seconds(monitor.pid), cpu_seconds(bare.pid), time.monotonic()
        rss = []
        while time.monotonic() - t0 < seconds - 4.0:
            rss.append((time.monotonic() - t0, rss_mb(monitor.pid)))
            time.sleep(1.0)
        elapsed = time.monotonic() - t0
        monitor_cpu = (cpu_seconds(monitor.pid) - c_monitor) / elapsed
        bare_cpu = (cpu_seconds(bare.pid) - c_bare) / elapsed
        load_after = load_average()
        listener.wait(timeout=120)
        alive = monitor.poll() is None
        for proc in (sim, monitor, bare):
            stop(proc)
        out = json.loads((tmp / "out.json").read_text())
        out["bare"] = json.loads((tmp / "bare.json").read_text()) if (tmp / "bare.json").exists() else {}
        out["sim_resyncs"] = (tmp / "sim.log").read_text(errors="replace").count("re-anchoring")
    return summarize_live(out, monitor_cpu, bare_cpu, rss, alive, (load_before, load_after))


def summarize_live(out: dict, monitor_cpu: float, bare_cpu: float, rss: list, alive: bool, loads: tuple) -> dict:
    diag = out["diagnostics"]
    streams = [diag.get(f"monitor: input {s}", {}) for s in ("joint_states", "joint_commands")]

    def total(key: str) -> int:
        return sum(int(d.get(key, 0)) for d in streams)

    rejected = {k: total(k) for k in streams[0] if k.startswith("rejected_")}
    latency = np.array(out["latency"])
    after_minute = [m for t, m in rss if t >= 60.0] or [m for _, m in rss]
    return {"monitor_cpu": monitor_cpu, "bare_cpu": bare_cpu, "lost": total("dropped_samples"),
            "gaps": total("gaps"), "messages": total("messages"), "out_of_order": total("out_of_order"),
            "rejected": sum(rejected.values()), "rejected_by_reason": rejected,
            "latency_p50": float(np.percentile(latency, 50)) if latency.size else float("nan"),
            "latency_p99": float(np.percentile(latency, 99)) if latency.size else float("nan"),
            "latency_n": int(latency.size), "labels_per_s": out["labels"] / max(out["seconds"], 1e-9),
            "rss_start_mb": rss[0][1], "rss_after_minute_mb": after_minute[0], "rss_end_mb": rss[-1][1],
            "rss_max_mb": max(m for _, m in rss), "monitor_alive": alive, "load": loads,
            "stalls": total("stalls"), "bare_lost": sum(t.get("lost", 0) for t in out["bare"].values()),
            "sim_resyncs": out["sim_resyncs"],
            "inference": diag.get("monitor: inference", {})}


def live_rows(r: dict, label: str, seconds: float) -> list[dict]:
    loads = f"load {r['load'][0][0]:.2f} -> {r['load'][1][0]:.2f}"
    return [
        {"figure": f"monitor CPU ({label})", "value": f"{100 * r['monitor_cpu']:.1f}", "unit": "% of one core"},
        {"figure": f"bare subscriber CPU (events, typed; same run as {label})", "value": f"{100 * r['bare_cpu']:.1f}",
         "unit": "% of one core"},
        {"figure": f"monitor / bare subscriber ({label})", "value": f"{r['monitor_cpu'] / r['bare_cpu']:.2f}",
         "unit": f"ratio (goal <= 1.3); {loads}"},
        {"figure": f"samples lost ({label}, {seconds:.0f} s)", "value": str(r["lost"]),
         "unit": f"of {r['messages']} messages; {r['gaps']} gaps, {r['out_of_order']} out of order, "
                 f"{r['rejected']} rejected, {r['stalls']} stalls; the bare subscriber lost {r['bare_lost']}; "
                 f"sim_joint fell 1 s behind {r['sim_resyncs']} times (goal 0)"},
        {"figure": f"/fault_label latency p50 / p99 ({label})",
         "value": f"{r['latency_p50']:.2f} / {r['latency_p99']:.2f}",
         "unit": f"ms (goal p99 <= 5; n={r['latency_n']}); {loads}"},
        {"figure": f"labels per second ({label})", "value": f"{r['labels_per_s']:.1f}", "unit": "/fault_label msg/s"},
        {"figure": f"monitor resident memory ({label}): start / after 1 min / end / max",
         "value": f"{r['rss_start_mb']:.1f} / {r['rss_after_minute_mb']:.1f} / {r['rss_end_mb']:.1f} / "
                  f"{r['rss_max_mb']:.1f}", "unit": "MB"},
    ]


def memory_rows(r: dict, minutes: float) -> list[dict]:
    growth = 100 * (r["rss_end_mb"] / r["rss_after_minute_mb"] - 1)
    detail = f"{r['rss_after_minute_mb']:.1f} -> {r['rss_end_mb']:.1f} MB, max {r['rss_max_mb']:.1f}"
    return [{"figure": f"monitor memory growth over {minutes:g} min (end vs after the first minute)",
             "value": f"{growth:+.2f}", "unit": f"% (goal <= 5); {detail}"}]


# -- 2. in process ---------------------------------------------------------------------------
class StageClock:
    """Wall time spent in named methods of the real pipeline objects (wrapped in place)."""

    def __init__(self) -> None:
        self.ns: Counter = Counter()
        self.calls: Counter = Counter()
        self.wrapped: list[tuple[object, str]] = []

    def wrap(self, owner: object, attribute: str, name: str) -> None:
        method = getattr(owner, attribute)
        self.wrapped.append((owner, attribute))

        def timed(*args, **kwargs):
            t = time.perf_counter_ns()
            try:
                return method(*args, **kwargs)
            finally:
                self.ns[name] += time.perf_counter_ns() - t
                self.calls[name] += 1

        setattr(owner, attribute, timed)

    def restore(self) -> None:
        for owner, attribute in self.wrapped:
            delattr(owner, attribute)   # the instance attribute goes, the class's method shows again


def robot_for(model: LoadedModel):
    return build_robot_model(None, JOINT_NAMES, RobotParameters()) if model.spec.kind == "residual" else None


def encoded_streams(seconds: float, seed: int = 3) -> tuple[list[bytes], list[bytes]]:
    streams = ArmSimulator(SimConfig(seed=seed)).run(int(seconds * 1000))
    stamps = 10**18 + np.arange(streams.n, dtype=np.int64) * MS
    states = encode_joint_states(JOINT_NAMES, stamps, streams["q_sensor"], streams["v_sensor"], streams["tau_meas"])
    commands = encode_joint_states(JOINT_NAMES, stamps, streams["q_ref"], streams["qd_ref"], streams["tau_cmd"])
    return states, commands


def hop_cost(model: LoadedModel, seconds: float = 20.0) -> dict:
    """Time the node's work in process: add() per message as its callbacks call it, and each hop's stages."""
    from fault_monitor.ros.fault_label import fault_label_message

    states, commands = encoded_streams(seconds)
    pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES), robot_for(model))
    clock = StageClock()
    clock.wrap(pipeline, "_write", "decode + write")
    clock.wrap(pipeline.features, "advance", "residual front end")
    clock.wrap(pipeline.classifier, "classify", "classify (windows, input, forward pass)")
    clock.wrap(model, "logits", "forward pass")
    clock.wrap(pipeline, "_decide", "tracker")
    clock.wrap(pipeline, "_verdicts", "verdicts")
    plain, hops, message = [], [], []
    for k in range(len(states)):
        for stream, data in (("joint_states", states[k]), ("joint_commands", commands[k])):
            t = time.perf_counter_ns()
            out = pipeline.add(stream, data, t)
            spent = time.perf_counter_ns() - t
            (hops if out.hops else plain).append(spent)
            for stamp, verdicts in out.hops:
                t = time.perf_counter_ns()
                fault_label_message(verdicts, "aubo_i3", stamp)
                message.append(time.perf_counter_ns() - t)
    clock.restore()
    skip = 5  # the first hops allocate
    hop_ms, plain_us = np.array(hops[skip:]) / 1e6, np.array(plain) / 1e3
    n_hops = max(len(hops), 1)
    return {"plain_mean_us": float(plain_us.mean()), "plain_p99_us": float(np.percentile(plain_us, 99)),
            "hop_p50": float(np.percentile(hop_ms, 50)), "hop_p99": float(np.percentile(hop_ms, 99)),
            "hops": int(hop_ms.size), "message_ms": float(np.median(message) / 1e6),
            "per_stream_second_ms": (np.sum(plain) + np.sum(hops) + np.sum(message)) / 1e6 / seconds,
            "stages_ms_per_hop": {name: ns / 1e6 / n_hops for name, ns in clock.ns.items()},
            "inference": [float(x) for x in np.percentile(list(pipeline.classifier.inference_ms)[skip:], (50, 99))]}


def residual_cost(model: LoadedModel, seconds: float = 10.0) -> dict:
    """ResidualFilter.process per sample, a hop (50 samples) at a time, as FeatureStage calls it."""
    spec = model.spec if model.spec.kind == "residual" else InputSpec()
    robot = build_robot_model(None, JOINT_NAMES, RobotParameters())
    streams = ArmSimulator(SimConfig(seed=4)).run(int(seconds * 1000))
    flt = ResidualFilter(robot, spec.residual)
    per_sample = []
    for s in range(0, streams.n, HOP):
        part = slice(s, s + HOP)
        t = time.perf_counter_ns()
        flt.process(streams["q_sensor"][part], streams["v_sensor"][part], streams["tau_meas"][part])
        per_sample.append((time.perf_counter_ns() - t) / 1e3 / HOP)
    us = np.array(per_sample[2:])
    return {"mean_us": float(us.mean()), "p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "used_by_model": model.spec.kind == "residual"}


def in_process_rows(cost: dict, residual: dict) -> list[dict]:
    rows = [{"figure": "add() of a message that completes no hop, mean / p99",
             "value": f"{cost['plain_mean_us']:.1f} / {cost['plain_p99_us']:.1f}", "unit": "us"},
            {"figure": "add() of a message that completes a hop, p50 / p99",
             "value": f"{cost['hop_p50']:.2f} / {cost['hop_p99']:.2f}", "unit": f"ms over {cost['hops']} hops"},
            {"figure": "forward pass of 6 windows in the pipeline, p50 / p99",
             "value": f"{cost['inference'][0]:.2f} / {cost['inference'][1]:.2f}", "unit": "ms, 1 thread"},
            {"figure": "/fault_label message built from the verdicts, p50", "value": f"{cost['message_ms']:.3f}",
             "unit": "ms per hop"},
            {"figure": "the pipeline per second of the two streams, in process",
             "value": f"{cost['per_stream_second_ms']:.1f}", "unit": "ms of CPU per s (1000 ms = one core)"}]
    rows += [{"figure": f"  of a hop: {name}", "value": f"{ms:.3f}",
              "unit": "ms per hop (mean; the writes between boundaries included)"}
             for name, ms in cost["stages_ms_per_hop"].items()]
    used = "the model's input" if residual["used_by_model"] else "not used by this model (Eq. 12 input)"
    rows.append({"figure": "residual front end (ResidualFilter.process, 50-sample blocks) per sample, mean / p99",
                 "value": f"{residual['mean_us']:.1f} / {residual['p99_us']:.1f}",
                 "unit": f"us of the 1000 us budget ({100 * residual['mean_us'] / 1000:.1f} %); {used}"})
    return rows


# -- 3. offline: detection, delays, false alarms ----------------------------------------------
def fault_sizes(fault: JointFault) -> np.ndarray:
    """(3,) |f_b| (rad), kappa = 1/lambda - 1 and 1 - rho of a fault (0: not this kind)."""
    gain = fault.sensor_gain
    kappa = 1.0 / gain - 1.0 if 0.0 < gain < 1.0 else 0.0
    return np.array([abs(fault.sensor_offset), kappa, 1.0 - fault.actuator_gain])


def observable(model: LoadedModel, streams, payload: float, joint: int, fault: JointFault, onset: int,
               debounce: int) -> bool:
    """Say whether the residual front end tells the class apart on its joint in `debounce` hops in a row."""
    spec = model.spec if model.spec.kind == "residual" else InputSpec()
    robot = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=payload))
    block = ResidualFilter(robot, spec.residual).process(streams["q_sensor"], streams["v_sensor"],
                                                         streams["tau_meas"])
    arrays = {name: streams[name].T for name in ("q_sensor", "v_sensor", "q_ref", "tau_meas", "tau_cmd")}
    arrays |= {name: getattr(block, name).T for name in RESIDUAL_FIELDS}
    signals = spec.signals(arrays)[joint]                                          # (C, T)
    window = model.window
    ends = np.arange(max(onset + HOP, window - 1), streams.n, HOP)
    windows = np.stack([signals[:, e - window + 1: e + 1] for e in ends])          # (B, C, N1)
    sizes = np.repeat(fault_sizes(fault)[None], len(ends), axis=0)
    hidden = hidden_modes(windows, np.full(len(ends), joint), True, model.observability, sizes)
    visible = [len(ambiguity_set(fault.label, h)) == 1 for h in hidden]
    run = best = 0
    for v in visible:
        run = run + 1 if v else 0
        best = max(best, run)
    return best >= debounce


def score_through_pipeline(model: LoadedModel, streams, payload: float, scorer: Scorer, t0_ns: int) -> None:
    robot = build_robot_model(None, JOINT_NAMES, RobotParameters(payload_kg=payload)) \
        if model.spec.kind == "residual" else None
    pipeline = MonitorPipeline(model, PipelineConfig(joints=JOINT_NAMES), robot)
    stamps = t0_ns + np.arange(streams.n, dtype=np.int64) * MS
    for j, joint in enumerate(JOINT_NAMES):
        scorer.add_truth_series(joint, stamps, streams["label"][:, j])
    out = feed_arrays(pipeline, stamps, JOINT_NAMES, {k: streams[k] for k in
                                                      ("q_sensor", "v_sensor", "tau_meas", "q_ref", "qd_ref",
                                                       "tau_cmd")})
    for stamp, verdicts in out.hops:
        for v in verdicts:
            scorer.add_prediction(v.joint, stamp, v.label)


def random_config(rng: np.random.Generator) -> SimConfig:
    return SimConfig(trajectory=random_trajectory(rng), payload_kg=float(rng.uniform(0, 3)),
                     noise=NoiseConfig(scale=float(rng.uniform(0.5, 2.0))), seed=int(rng.integers(2**31)))


def onset_episode(model: LoadedModel, label, i: int, rng: np.random.Generator, torque: np.ndarray) -> dict:
    joint = int(rng.integers(len(JOINT_NAMES)))
    onset_s = float(rng.uniform(2.0, 3.0))
    fault = sample_fault(label, float(torque[joint]), rng)
    cfg = random_config(rng)
    streams = ArmSimulator(cfg, schedule=[ScheduledFault(onset_s, joint, fault)]).run(int((onset_s + 4.0) * 1000))
    scorer = Scorer()
    score_through_pipeline(model, streams, cfg.payload_kg, scorer, (1000 + 100 * i) * 10**9)
    report = scorer.report()
    event = next(e for e in report.events if e.joint == JOINT_NAMES[joint])
    seen = observable(model, streams, cfg.payload_kg, joint, fault, int(round(onset_s * 1000)), 3)
    during = [fa for fa in report.false_alarms if fa.stamp_ns >= event.onset_ns]
    return {"joint": JOINT_NAMES[joint], "observable": seen, "detected": event.detected, "delay_ms": event.delay_ms,
            "said": event.first_label, "said_ms": event.first_label_ms,
            "alarms_before_onset": len(report.false_alarms) - len(during),
            "bystander_alarms": sum(fa.joint != event.joint for fa in during),
            "own_joint_alarms": sum(fa.joint == event.joint for fa in during),
            "fault": label.code, "onset_s": round(onset_s, 3),
            "alarms": [{"joint": fa.joint, "label": fa.predicted, "ms_after_onset": (fa.stamp_ns - event.onset_ns) / MS}
                       for fa in report.false_alarms]}


def class_row(code: str, episodes: list[dict]) -> dict:
    seen = [e for e in episodes if e["observable"]]
    delays = [e["delay_ms"] for e in seen if e["detected"]]
    return {"class": code, "onsets": len(episodes), "observable": len(seen),
            "detected_observable": sum(e["detected"] for e in seen),
            "detected_all": sum(e["detected"] for e in episodes),
            "median_ms": f"{np.median(delays):.0f}" if delays else "-",
            "p95_ms": f"{np.percentile(delays, 95):.0f}" if delays else "-",
            "bystander_false_alarms": sum(e["bystander_alarms"] for e in episodes),
            "wrong_label_on_faulty_joint": sum(e["own_joint_alarms"] for e in episodes)}


def detection_delays(model: LoadedModel, onsets_per_class: int, seed: int = 2024) -> tuple[list[dict], dict]:
    rng = np.random.default_rng(seed)
    torque = load_robot().torque_limit
    rows, episodes = [], []
    for label in FAULTS:
        mine = [onset_episode(model, label, i, rng, torque) for i in range(onsets_per_class)]
        rows.append(class_row(label.code, mine))
        episodes += mine
    seen = [e for e in episodes if e["observable"]]
    delays = [e["delay_ms"] for e in seen if e["detected"]]
    # When the faulty joint first carried any fault label: a sensor gain and an offset look alike until the
    # joint's angle moves, so a fault can be flagged in time and named right only later.
    flagged = [e["said_ms"] for e in seen if e["said_ms"] is not None]
    summary = {"onsets": len(episodes), "observable": len(seen), "detected": sum(e["detected"] for e in seen),
               "detected_all": sum(e["detected"] for e in episodes),
               "median_ms": float(np.median(delays)) if delays else float("nan"),
               "p95_ms": float(np.percentile(delays, 95)) if delays else float("nan"),
               "flagged": len(flagged),
               "flagged_median_ms": float(np.median(flagged)) if flagged else float("nan"),
               "flagged_p95_ms": float(np.percentile(flagged, 95)) if flagged else float("nan"),
               "bystander_false_alarms": sum(e["bystander_alarms"] for e in episodes),
               "wrong_label_on_faulty_joint": sum(e["own_joint_alarms"] for e in episodes),
               "alarms_before_onset": sum(e["alarms_before_onset"] for e in episodes), "episodes": episodes}
    return rows, summary


def healthy_false_alarms(model: LoadedModel, minutes: float, seed: int = 77) -> dict:
    rng = np.random.default_rng(seed)
    scorer = Scorer()
    episodes = int(np.ceil(minutes))
    for i in range(episodes):
        cfg = random_config(rng)
        streams = ArmSimulator(cfg).run(60_000)
        score_through_pipeline(model, streams, cfg.payload_kg, scorer, (5000 + 100 * i) * 10**9)
    report = scorer.report()
    wrong = sum(1 for preds in scorer.predictions.values() for _, lab in preds if lab is not None and lab.is_fault)
    return {"minutes": episodes, "false_alarms": len(report.false_alarms), "fault_hops": wrong,
            "hops": sum(len(p) for p in scorer.predictions.values()),
            "examples": [f"{fa.joint} {fa.predicted}" for fa in report.false_alarms[:10]]}


def offline_rows(delay: dict, healthy: dict) -> list[dict]:
    return [
        {"figure": "detected observable onsets", "value": f"{delay['detected']} / {delay['observable']}",
         "unit": f"of {delay['onsets']} onsets ({delay['detected_all']} detected counting all)"},
        {"figure": "detection delay median / p95 (detected observable onsets)",
         "value": f"{delay['median_ms']:.0f} / {delay['p95_ms']:.0f}", "unit": "ms (goal <= 300 / <= 1000)"},
        {"figure": "first fault label of any class on the faulty joint, median / p95",
         "value": f"{delay['flagged_median_ms']:.0f} / {delay['flagged_p95_ms']:.0f}",
         "unit": f"ms, {delay['flagged']} of {delay['observable']} observable onsets flagged"},
        {"figure": f"false alarms in {healthy['minutes']} healthy minutes", "value": str(healthy["false_alarms"]),
         "unit": f"label changes (goal 0); fault-labelled joint-hops {healthy['fault_hops']}/{healthy['hops']}"},
        {"figure": "bystander false alarms during the faults", "value": str(delay["bystander_false_alarms"]),
         "unit": f"label changes on healthy joints; {delay['wrong_label_on_faulty_joint']} wrong fault labels "
                 f"on the faulty joints; {delay['alarms_before_onset']} before the onsets"}]


# -- main -------------------------------------------------------------------------------------
def run_live(args: argparse.Namespace, model: LoadedModel) -> list[dict]:
    rows = []
    runs = [("events", None, "events executor"), ("single", None, "single executor")]
    if args.baseline_tree:
        runs.insert(1, ("events", args.baseline_tree, f"events executor, baseline {Path(args.baseline_tree).name}"))
    with tempfile.TemporaryDirectory() as tmp:
        for executor, tree, label in runs:
            r = live_run(args.seconds, executor, Path(tmp), str(model.path), tree)
            rows += live_rows(r, label, args.seconds)
            if not r["monitor_alive"]:
                raise SystemExit(f"the monitor died during the {label} run:\n"
                                 + (Path(tmp) / f"monitor_{executor}.log").read_text(errors="replace")[-3000:])
        if args.memory_minutes > 0:
            r = live_run(args.memory_minutes * 60, "events", Path(tmp), str(model.path))
            rows += live_rows(r, f"events executor, {args.memory_minutes:g} min", args.memory_minutes * 60)
            rows += memory_rows(r, args.memory_minutes)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0, help="each executor's live run")
    parser.add_argument("--memory-minutes", type=float, default=10.0, help="the memory run (0: none)")
    parser.add_argument("--healthy-minutes", type=float, default=10.0)
    parser.add_argument("--onsets-per-class", type=int, default=6)
    parser.add_argument("--model", default=str(default_model_path()), help="model .pt (default: the shipped one)")
    parser.add_argument("--alpha", type=float, default=None,
                        help="operating point: the class prior to this power (default: the model's own)")
    parser.add_argument("--baseline-tree", default="", help="a directory holding another version's fault_monitor/ "
                        "and sim_joint/ (git archive <commit> fault_monitor sim_joint models | tar -x -C DIR): its "
                        "monitor is measured beside this checkout's, events executor, same run")
    parser.add_argument("--tag", default="", help="results/bench_monitor_<part>_<tag>.* instead of "
                        "bench_monitor_<part>.* (e.g. a stand-in model's run beside the shipped one's)")
    parser.add_argument("--skip-live", action="store_true", help="only the offline figures (3)")
    parser.add_argument("--skip-offline", action="store_true", help="only the live and in-process figures (1, 2)")
    args = parser.parse_args()
    if alpha_refusal("--alpha", args.alpha):
        parser.error(alpha_refusal("--alpha", args.alpha))
    suffix = f"_{args.tag}" if args.tag else ""
    model = load_model(args.model)
    if args.alpha is not None:
        model.set_alpha(args.alpha)
    model.use_backend(threads=1)
    meta = {"model": model.model_id, "model_path": str(model.path), "input": model.spec.kind, "window": model.window,
            "backend": model.backend.describe(), "cpus": os.cpu_count()}
    if not args.skip_live:
        load_before = load_average()
        rows = in_process_rows(hop_cost(model), residual_cost(model))
        rows += run_live(args, model)
        print_table(rows)
        write_results(f"bench_monitor_live{suffix}", rows, meta | {
            "seconds": args.seconds, "memory_minutes": args.memory_minutes, "load_average_at_start": load_before})
    if args.skip_offline:
        return
    delay_rows, delay = detection_delays(model, args.onsets_per_class)
    healthy = healthy_false_alarms(model, args.healthy_minutes)
    offline = offline_rows(delay, healthy)
    print()
    print_table(offline)
    print()
    print_table(delay_rows)
    write_results(f"bench_monitor_offline{suffix}", offline, meta | {"healthy": healthy, "summary": delay})
    write_results(f"bench_monitor_delay{suffix}", delay_rows, meta | {"onsets_per_class": args.onsets_per_class})


if __name__ == "__main__":
    main()
