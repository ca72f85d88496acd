"""`generate_bags`: scenario bags written straight from the simulator, no ROS graph needed.

    generate_bags --out bags                      # every scenario in bags/scenarios/
    generate_bags --out /tmp/b faults_a.yaml      # chosen scenario files

Each bag holds /joint_states, /joint_commands and /fault_truth exactly as the live
`sim_joint` node publishes them (sim_joint/node.py): the same message builders
(sim_joint.messages), the same QoS offers, per sample k the JointStates stamped
epoch + k ms, and /fault_truth when a joint's label changes and at every full second
(after that sample's JointStates). The epoch is fixed (SIM_EPOCH_NS) and the log time of
every message is its stamp, so a scenario's bag is byte-identical on every run (of the
same code: its version is in the bag's metadata, with the scenario's payload_kg, which
`replay` gives the residual model). Regenerating the whole set also rewrites
the generated part of <out>/README.md (bag table, coverage, timelines).

A scenario is a YAML file (bags/scenarios/*.yaml):
    description: what the bag is for
    duration: 21.0          # s
    seed: 101               # noise seed
    payload_kg: 0.5         # optional, 0..3
    noise_scale: 1.0        # optional
    trajectory:             # optional overrides of the reference sinusoids, 6 values each
      amplitude: [...]      # also frequency, phase, offset
    faults:                 # sim_joint's schedule format (sim_joint/schedule.py)
      - {at: 2.0, joint: shoulder_joint, label: F1}
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fault_monitor.bag import BagError, BagWriter
from fault_monitor.bag.writer import DEFAULT_COMPRESSION_LEVEL
from fault_monitor.labels import FAULTS
from fault_monitor.output_paths import OutputPathError, prepare_directory
from fault_monitor.scenarios import SCENARIO_DIR, Scenario, ScenarioError, load_scenario, scenario_files
from fault_monitor.version import code_version
from fault_monitor.worker_pool import map_jobs
from sim_joint.faults import JointFault
from sim_joint.interface import PARAMETERS, STREAM_QOS, TRUTH_QOS
from sim_joint.messages import TruthTracker, joint_state
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import SAMPLE_PERIOD_S, ArmSimulator, ScheduledFault, Streams

SIM_EPOCH_NS = 1_700_000_000 * 1_000_000_000   # 2023-11-14T22:13:20Z: stamp of sample 0
SAMPLE_NS = 1_000_000
TRUTH_PERIOD_SAMPLES = 1000                      # sim_joint's truth_period default (1 s)
TOPICS = ("/joint_states", "/joint_commands", "/fault_truth")
COMPRESSION_LEVEL = DEFAULT_COMPRESSION_LEVEL  # levels up to 19 shrink these bags by under 3 %, at 8x the time


def event_sample(time_s: float) -> int:
    """Return the sample at whose start ArmSimulator applies an event at time_s (its own comparison)."""
    k = max(0, int(math.floor(time_s / SAMPLE_PERIOD_S)) - 2)
    while not time_s <= k * SAMPLE_PERIOD_S + 1e-12:
        k += 1
    return k


def _segments(num_samples: int, schedule: tuple[ScheduledFault, ...]) -> list[tuple[int, int]]:
    """[start, end) pieces in which the fault state is constant: cut at events and full seconds."""
    cuts = {0, num_samples, *range(TRUTH_PERIOD_SAMPLES, num_samples, TRUTH_PERIOD_SAMPLES)}
    cuts.update(k for k in (event_sample(e.time_s) for e in schedule) if k < num_samples)
    points = sorted(cuts)
    return list(zip(points[:-1], points[1:]))


@dataclass
class BagStats:
    """What writing one bag took, for `simulated_s` of data.

    CPU seconds of the simulation and of the bag writing (message building, serialization,
    compression).
    """

    path: Path
    simulated_s: float
    sim_cpu_s: float
    bag_cpu_s: float
    messages: dict[str, int]

    @staticmethod
    def _ratio(simulated: float, cpu: float) -> float:
        return simulated / cpu if cpu > 0 else float("inf")

    @property
    def realtime(self) -> float:
        """Simulated seconds per CPU second, everything included."""
        return self._ratio(self.simulated_s, self.sim_cpu_s + self.bag_cpu_s)

    @property
    def bag_realtime(self) -> float:
        """Simulated seconds per CPU second of the bag writing alone."""
        return self._ratio(self.simulated_s, self.bag_cpu_s)

    @property
    def sim_realtime(self) -> float:
        return self._ratio(self.simulated_s, self.sim_cpu_s)


def stream_qos() -> dict[str, list]:
    """Return the profiles sim_joint offers per topic (its own constants, so bags cannot drift from it)."""
    return {"/joint_states": [STREAM_QOS], "/joint_commands": [STREAM_QOS], "/fault_truth": [TRUTH_QOS]}


def robot_name() -> str:
    return str(next(p.default for p in PARAMETERS if p.name == "robot_name"))


def write_scenario_bag(scenario: Scenario, path: str | Path, duration_s: float | None = None,
                       compression_level: int = COMPRESSION_LEVEL) -> BagStats:
    """Simulate `scenario` (or its first duration_s seconds) into the bag `path` (replaced)."""
    path = Path(path)
    n = scenario.num_samples if duration_s is None else min(scenario.num_samples, int(round(duration_s * 1000)))
    names = list(JOINT_NAMES)
    robot = robot_name()
    sim = ArmSimulator(scenario.sim_config(), schedule=list(scenario.schedule))
    out = Streams(TRUTH_PERIOD_SAMPLES)
    truth = TruthTracker(names, robot, TRUTH_PERIOD_SAMPLES, SIM_EPOCH_NS)
    # payload_kg: what the controller was told, as a robot's configuration would record it (replay reads it)
    custom = {"generator": "fault_monitor generate_bags", "scenario": scenario.name, "seed": str(scenario.seed),
              "payload_kg": f"{scenario.payload_kg:g}", "code_version": code_version()}
    # Written under its own name (the name is in its rosbag2 metadata) in a scratch directory,
    # then moved over the old bag: a reader never sees a half-written one.
    scratch = path.parent / f".{path.name}.partial"
    scratch.mkdir(exist_ok=True)
    tmp = scratch / path.name
    start = time.process_time()
    sim_cpu = 0.0
    try:
        with BagWriter(tmp, overwrite=True, compression_level=compression_level, custom_data=custom) as bag:
            for topic, qos in stream_qos().items():
                bag.add_topic(topic, "diagnostic_msgs/msg/DiagnosticArray" if topic == "/fault_truth"
                              else "sensor_msgs/msg/JointState", qos)
            for a, b in _segments(n, scenario.schedule):
                before = time.process_time()
                sim.advance(out, 0, b - a)
                sim_cpu += time.process_time() - before
                labels = out.label[: b - a]
                if (labels != labels[0]).any():  # the segment cut missed an event: a bug, never bad input
                    raise RuntimeError(f"{scenario.name}: fault state changed inside samples {a}..{b}")
                arrays = out.arrays
                q, v, tau = arrays["q_sensor"], arrays["v_sensor"], arrays["tau_meas"]
                q_ref, qd_ref, tau_cmd = arrays["q_ref"], arrays["qd_ref"], arrays["tau_cmd"]
                for i in range(b - a):
                    stamp = SIM_EPOCH_NS + (a + i) * SAMPLE_NS
                    bag.write("/joint_states", joint_state(names, stamp, q[i], v[i], tau[i]), stamp)
                    bag.write("/joint_commands", joint_state(names, stamp, q_ref[i], qd_ref[i], tau_cmd[i]), stamp)
                    if i == 0:  # segments start at every event and every full second
                        message = truth.update(sim.faults, a, stamp)
                        if message is not None:
                            bag.write("/fault_truth", message, stamp)
            messages = {topic: bag.count(topic) for topic in TOPICS}
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        scratch.rmdir()
    total_cpu = time.process_time() - start
    return BagStats(path, n / 1000, sim_cpu, total_cpu - sim_cpu, messages)


def timeline(scenario: Scenario) -> list[tuple[float, str, str]]:
    """(time, joint, what) of every scheduled change, in time order."""
    out = []
    for event in scenario.schedule:
        label = event.fault.label
        what = "clear (F10 healthy)" if not label.is_fault else label.text + _parameters(event.fault)
        out.append((event.time_s, JOINT_NAMES[event.joint], what))
    return out


def _parameters(fault: JointFault) -> str:
    parts = []
    if fault.freeze_sensor:
        parts.append("encoder frozen")
    elif fault.sensor_gain != 1.0:
        parts.append(f"λ={fault.sensor_gain:g}")
    if fault.sensor_offset and not fault.freeze_sensor:
        parts.append(f"f_b={math.degrees(fault.sensor_offset):.3g}°")
    if fault.actuator_gain != 1.0:
        parts.append(f"ρ={fault.actuator_gain:g}")
    if fault.actuator_offset:
        parts.append(f"f_a={fault.actuator_offset:.3g} N m")
    return f" ({', '.join(parts)})" if parts else ""


def scenario_markdown(scenario: Scenario) -> str:
    """Return the bags/README.md section of a scenario (the README's test keeps the two equal)."""
    lines = [f"### {scenario.name}.mcap", "", scenario.description, "",
             f"{scenario.duration_s:g} s, seed {scenario.seed}, payload {scenario.payload_kg:g} kg, noise x"
             f"{scenario.noise_scale:g}; topics {', '.join(TOPICS)}.", ""]
    events = timeline(scenario)
    if events:
        lines += ["| t (s) | joint | change |", "|---|---|---|"]
        lines += [f"| {t:g} | {joint} | {what} |" for t, joint, what in events]
    else:
        lines.append("No faults: every joint healthy (F10) throughout.")
    return "\n".join(lines)


README_BEGIN = "<!-- generated by generate_bags from bags/scenarios: do not edit by hand -->"
README_END = "<!-- end of generated part -->"
SIZE_BUDGET_BYTES = 20_000_000


def readme_block(scenarios: list[Scenario], sizes: dict[str, int], counts: dict[str, int]) -> str:
    """Return the generated part of bags/README.md: the table of bags and one section per scenario."""
    lines = ["| file | duration | size | messages |", "|---|---|---|---|"]
    for s in scenarios:
        lines.append(f"| {s.name}.mcap | {s.duration_s:g} s | {sizes[s.name] / 1e6:.1f} MB | {counts[s.name]} |")
    total_s = sum(s.duration_s for s in scenarios)
    lines.append(f"| total | {total_s:g} s | {sum(sizes.values()) / 1e6:.1f} MB "
                 f"(budget {SIZE_BUDGET_BYTES / 1e6:g} MB) | {sum(counts.values())} |")
    faulty = [s for s in scenarios if s.schedule]
    coverage = ["| class | " + " | ".join(s.name for s in faulty) + " |", "|---|" + "---|" * len(faulty)]
    for label in FAULTS:
        cells = [", ".join(sorted({JOINT_NAMES[e.joint] for e in s.schedule if e.fault.label is label},
                                  key=JOINT_NAMES.index)) or "-" for s in faulty]
        coverage.append(f"| {label.text} | " + " | ".join(cells) + " |")
    healthy = [s.name for s in scenarios if not s.schedule]
    note = (f"F10 (healthy): every joint between its faults, and every joint throughout "
            f"{', '.join(healthy)}." if healthy else "F10 (healthy): every joint between its faults.")
    return "\n\n".join(["\n".join(lines), "Fault classes by joint:", "\n".join(coverage), note,
                        *(scenario_markdown(s) for s in scenarios)])


def update_readme(readme: Path, scenarios: list[Scenario], sizes: dict[str, int], counts: dict[str, int]) -> bool:
    """Rewrite the generated part of `readme` (between the markers); False if it has none."""
    try:
        text = readme.read_text()
    except OSError:
        return False
    if README_BEGIN not in text or README_END not in text:
        return False
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    readme.write_text(f"{head}{README_BEGIN}\n\n{readme_block(scenarios, sizes, counts)}\n\n{README_END}{tail}")
    return True


def _work(job: tuple[str, str, float | None, int]) -> BagStats:
    source, out, duration, level = job
    scenario = load_scenario(source)
    return write_scenario_bag(scenario, Path(out) / f"{scenario.name}.mcap", duration, level)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="generate_bags", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scenarios", nargs="*", type=Path,
                        help=f"scenario files (default: every *.yaml in {SCENARIO_DIR} or --scenario-dir)")
    parser.add_argument("--out", type=Path, required=True, help="directory for the .mcap files (created)")
    parser.add_argument("--scenario-dir", type=Path, default=None, help=f"default: {SCENARIO_DIR}")
    parser.add_argument("--duration", type=float, default=None,
                        help="write only the first DURATION seconds of each scenario (previews)")
    parser.add_argument("--compression-level", type=int, default=COMPRESSION_LEVEL, help="zstd level 1..22")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: cores, at most one per bag)")
    args = parser.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be > 0")
    if not 1 <= args.compression_level <= 22:
        parser.error("--compression-level must lie in 1..22")
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be >= 1")
    try:
        files = list(args.scenarios) or scenario_files(args.scenario_dir)
        for f in files:  # validate every file before simulating anything
            load_scenario(f)
        prepare_directory(args.out, "--out")
    except (ScenarioError, OutputPathError) as exc:
        print(f"generate_bags: {exc}", file=sys.stderr)
        return 2
    jobs = [(str(f), str(args.out), args.duration, args.compression_level) for f in files]
    workers = min(args.workers or os.cpu_count() or 1, len(jobs))
    try:
        results = list(map_jobs(_work, jobs, workers))
    except BagError as exc:
        print(f"generate_bags: {exc}", file=sys.stderr)
        return 1
    for stats in results:
        counts = ", ".join(f"{t} {c}" for t, c in stats.messages.items())
        print(f"{stats.path}: {stats.simulated_s:g} s, {stats.path.stat().st_size / 1e6:.2f} MB, {counts}; "
              f"{stats.realtime:.1f}x real time per core (simulation {stats.sim_realtime:.1f}x, "
              f"bag writing {stats.bag_realtime:.1f}x)")
    if not args.scenarios and args.duration is None:  # the whole set: its README follows it
        scenarios = [load_scenario(f) for f in files]
        sizes = {s.name: r.path.stat().st_size for s, r in zip(scenarios, results)}
        counts = {s.name: sum(r.messages.values()) for s, r in zip(scenarios, results)}
        if update_readme(args.out / "README.md", scenarios, sizes, counts):
            print(f"updated {args.out / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
