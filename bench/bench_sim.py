"""Simulator benchmarks.

1. Dataset generation: simulated seconds per CPU second, per core (target >= 20x), for
   the simulation alone (the default 1 ms RK4 plant step, the 0.1 ms Euler reference on the
   same episodes, and with 20 % plant-versus-model mismatch) and for generate_dataset end to
   end (simulation + compression).
2. Accuracy of the plant step: over one generalization episode per class (8 s of closed-loop
   motion each), the largest state difference between the RK4 step and the 0.1 ms reference,
   and each one's error against a converged solution (ten RK4 steps per sample).
3. The live sim_joint node: achieved rate and p99 inter-message interval over 30 s, seen
   by a subscriber in another process, and the node's CPU.

    .venv/bin/python bench/bench_sim.py [--live-seconds 30]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from common import BIN, Domain, cpu_seconds, print_table, start, stop, write_results

import numpy as np

from sim_joint.generate_dataset import generate
from sim_joint.integrator import DEFAULT_INTEGRATOR
from sim_joint.protocols import generalization_episodes
from sim_joint.simulator import ArmSimulator

REFERENCE = "euler_0.1ms"
CONVERGED = "rk4_0.1ms"


def simulation_only(integrator: str = DEFAULT_INTEGRATOR, mismatch: float = 0.0, episodes: int = 4) -> float:
    """Measure simulated seconds per CPU second over the first `episodes` episodes of seed 123."""
    specs = generalization_episodes(seed=123, num_episodes=episodes, mismatch_fixed=mismatch)
    cpu = simulated = 0.0
    for spec in specs:
        sim = ArmSimulator(replace(spec.sim_config(), integrator=integrator), schedule=spec.schedule())
        t = time.process_time()
        sim.run(spec.num_samples)
        cpu += time.process_time() - t
        simulated += spec.duration_s
    return simulated / cpu


def accuracy() -> list[dict]:
    """Largest |q_true| differences (rad) over one 8 s episode per class (seed 123)."""
    worst = {"healthy": np.zeros(3), "faulty": np.zeros(3)}
    for spec in generalization_episodes(seed=123, num_episodes=10):
        q = {}
        for integrator in (DEFAULT_INTEGRATOR, REFERENCE, CONVERGED):
            sim = ArmSimulator(replace(spec.sim_config(), integrator=integrator), schedule=spec.schedule())
            q[integrator] = sim.run(spec.num_samples)["q_true"]
        pairs = ((DEFAULT_INTEGRATOR, REFERENCE), (REFERENCE, CONVERGED), (DEFAULT_INTEGRATOR, CONVERGED))
        errors = [np.abs(q[a] - q[b]).max() for a, b in pairs]
        kind = "healthy" if spec.fault_joint < 0 else "faulty"
        worst[kind] = np.maximum(worst[kind], errors)
    rows = []
    for kind, (rk4_ref, ref_conv, rk4_conv) in worst.items():
        episodes = "1 episode" if kind == "healthy" else "9 episodes, F1-F9"
        rows += [{"figure": f"state error {DEFAULT_INTEGRATOR} vs {REFERENCE}, {kind} ({episodes})",
                  "value": f"{rk4_ref:.2e}", "unit": "rad (max |q_true| difference)"},
                 {"figure": f"state error vs converged ({CONVERGED}), {kind}: {REFERENCE} / {DEFAULT_INTEGRATOR}",
                  "value": f"{ref_conv:.2e} / {rk4_conv:.2e}", "unit": "rad"}]
    return rows


def end_to_end(episodes: int = 20) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    try:
        return generate("generalization", out / "d", seed=123, num_episodes=episodes, progress=False)
    finally:
        shutil.rmtree(out, ignore_errors=True)


LISTENER = r"""
import sys, time, numpy as np, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("bench_listener")
arrivals = {"joint_states": [], "joint_commands": []}
stamps = {"joint_states": [], "joint_commands": []}
def cb(topic):
    def f(msg):
        arrivals[topic].append(time.perf_counter())
        stamps[topic].append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    return f
for t in arrivals:
    node.create_subscription(JointState, t, cb(t), QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
ex = EventsExecutor(); ex.add_node(node)
seconds = float(sys.argv[1]); out = sys.argv[2]
while not arrivals["joint_states"]:
    ex.spin_once(timeout_sec=0.1)
t0 = time.perf_counter()
while time.perf_counter() - t0 < seconds + 1.0:
    ex.spin_once(timeout_sec=0.05)
np.savez(out, **{f"a_{k}": np.array(v) for k, v in arrivals.items()},
         **{f"s_{k}": np.array(v) for k, v in stamps.items()})
"""


def live(seconds: float) -> list[dict]:
    rows = []
    with Domain() as domain, tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        script = tmp / "listener.py"
        script.write_text(LISTENER)
        sim = start([str(BIN / "sim_joint"), "--ros-args", "-p", f"duration:={seconds + 8}"], domain.env,
                    tmp / "sim.log")
        time.sleep(2.0)
        listener = start([str(BIN / "python"), str(script), str(seconds), str(tmp / "out.npz")], domain.env,
                         tmp / "listener.log")
        time.sleep(3.0)
        cpu0, t0 = cpu_seconds(sim.pid), time.monotonic()
        time.sleep(seconds)
        sim_cpu = (cpu_seconds(sim.pid) - cpu0) / (time.monotonic() - t0)
        listener.wait(timeout=seconds + 60)
        stop(sim)
        data = np.load(tmp / "out.npz")
        for topic in ("joint_states", "joint_commands"):
            arrival = data[f"a_{topic}"]
            stamps = data[f"s_{topic}"]
            keep = arrival >= arrival[0] + 1.0  # skip the discovery transient
            arrival, stamps = arrival[keep][: int(seconds * 1000)], stamps[keep][: int(seconds * 1000)]
            gaps = np.diff(arrival) * 1e3
            span = arrival[-1] - arrival[0]
            rows.append({"figure": f"live {topic} rate", "value": f"{(len(arrival) - 1) / span:.1f}", "unit": "msg/s"})
            rows.append({"figure": f"live {topic} p99 interval", "value": f"{np.percentile(gaps, 99):.3f}",
                         "unit": "ms"})
            rows.append({"figure": f"live {topic} max interval", "value": f"{gaps.max():.3f}", "unit": "ms"})
            spacing = set(np.diff(stamps).tolist())
            rows.append({"figure": f"live {topic} stamp spacing",
                         "value": ",".join(str(s // 1000) for s in sorted(spacing)), "unit": "us"})
        rows.append({"figure": "live sim_joint CPU", "value": f"{100 * sim_cpu:.1f}", "unit": "% of one core"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--live-seconds", type=float, default=30.0, help="0: skip the live node")
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    fast, reference = simulation_only(), simulation_only(REFERENCE)
    rows = [{"figure": f"simulation only ({DEFAULT_INTEGRATOR})", "value": f"{fast:.1f}",
             "unit": "x real time per core"},
            {"figure": f"simulation only ({REFERENCE}, the reference)", "value": f"{reference:.1f}",
             "unit": "x real time per core"},
            {"figure": f"speed-up {DEFAULT_INTEGRATOR} / {REFERENCE}", "value": f"{fast / reference:.2f}", "unit": "x"},
            {"figure": f"simulation only ({DEFAULT_INTEGRATOR}, 20 % model mismatch)",
             "value": f"{simulation_only(mismatch=0.2):.1f}", "unit": "x real time per core"}]
    rows += accuracy()
    e2e = end_to_end(args.episodes)
    rows.append({"figure": f"generate_dataset end to end ({e2e['workers']} workers)",
                 "value": f"{e2e['realtime_per_core']:.1f}", "unit": "x real time per core"})
    rows.append({"figure": "generate_dataset wall", "value": f"{e2e['simulated_s'] / e2e['wall_s']:.1f}",
                 "unit": "x real time (all cores)"})
    if args.live_seconds > 0:
        rows += live(args.live_seconds)
    print_table(rows)
    write_results("bench_sim", rows, {"live_seconds": args.live_seconds, "episodes": args.episodes})


if __name__ == "__main__":
    main()
