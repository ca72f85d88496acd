"""`replay`: bags through the monitor's own pipeline, offline (one bag or a fleet) or live onto ROS topics.

    replay bags/faults_a.mcap                      # -> replay_out/faults_a.replay.mcap, .report.json, .report.md,
                                                   #    .timeline.png
    replay bags/faults_a.mcap --out /tmp/r         # the same files in /tmp/r
    replay bags/*.mcap                             # a fleet: one Ray task per bag, replay_out/fleet.{md,json}
    replay robot.mcap --topic-map /robot/joint_states:=/joint_states --joint-map j1:=shoulder_joint ...
    replay bags/faults_a.mcap --live --speed 2     # publish at twice the recorded rate

Offline, every /joint_states and /joint_commands message goes to MonitorPipeline.add in bag
order, as the `monitor` node's subscriptions hand them over; the report says what each
stream is (rate from stamps, joints, effort), what the monitor said (label changes per
joint) and, with /fault_truth in the bag, how well (detections, delays, false alarms).
The residual input needs the payload the controller was told: --payload, else the bag's
metadata (payload_kg), else 0 with a note.

Exit status: 0 when anything usable was read (a damaged or truncated bag is read up to and
past the damage and the report says what was lost); 1 when nothing usable was read, on bad
options, or when a bag of a fleet failed (the other bags' reports are still written).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from fault_monitor.bag import BagError
from fault_monitor.model_io import ModelLoadError, load_model
from fault_monitor.replay.fleet import FleetJob, run_fleet
from fault_monitor.replay.fleet_summary import fleet_text, write_fleet
from fault_monitor.replay.live import replay_live
from fault_monitor.replay.offline import replay_offline
from fault_monitor.replay.options import ReplayOptions, UsageError, parse_map
from fault_monitor.replay.outputs import (DEFAULT_OUT_DIR, bag_stem, expand_bags, output_bag, output_stems,
                                          prepare_directory)
from fault_monitor.replay.report import report_text


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", type=Path, nargs="+", help="bag file, rosbag2 directory, or a directory of bags (a fleet)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output .mcap of one bag, or an output directory (default: ./{DEFAULT_OUT_DIR}/)")
    p.add_argument("--no-output", action="store_true", help="one bag: console report only; a fleet: no output bags")
    p.add_argument("--model", type=Path, default=None, help="model .pt (default: the shipped model)")
    p.add_argument("--payload", type=float, default=None, metavar="KG",
                   help="payload the controller was told (default: the bag's metadata, else 0 with a note)")
    p.add_argument("--calibration", type=Path, default=None, metavar="JSON",
                   help="the arm's identified dynamics (`calibrate` on a healthy bag; default: the URDF's)")
    p.add_argument("--topic-map", action="append", default=[], metavar="FROM:=TO")
    p.add_argument("--joint-map", action="append", default=[], metavar="BAG:=MONITORED")
    p.add_argument("--joints", default=None,
                   help="comma-separated monitored joints, in the model's order (default: the model's)")
    p.add_argument("--hop", type=int, default=50, help="ms of sensor time between classifications")
    p.add_argument("--debounce", type=int, default=3)
    p.add_argument("--confidence-threshold", type=float, default=0.6)
    p.add_argument("--threads", type=int, default=1, help="torch threads per replay (1: fastest on a busy machine)")
    p.add_argument("--alpha", type=float, default=None,
                   help="operating point, as the monitor's operating_point_alpha (default: the model's own)")
    fleet = p.add_argument_group("fleet (several bags)")
    fleet.add_argument("--workers", type=int, default=None, help="bags replayed at once (default: the cores)")
    fleet.add_argument("--address", default=None, help="an existing Ray cluster, HOST:PORT (default: Ray on this "
                                                       "machine)")
    fleet.add_argument("--no-ray", action="store_true", help="local processes instead of Ray")
    live = p.add_argument_group("live")
    live.add_argument("--live", action="store_true", help="publish on ROS topics instead of running offline")
    live.add_argument("--speed", type=float, default=1.0, help="recorded rate x speed")
    live.add_argument("--loop", action="store_true", help="play again and again")
    live.add_argument("--wait-for-subscribers", type=float, default=10.0, metavar="SECONDS",
                      help="wait up to this long for a subscriber on every topic before playing (0: none)")
    return p


def options_from(args: argparse.Namespace) -> ReplayOptions:
    return ReplayOptions(joints=tuple(args.joints.split(",")) if args.joints else (), hop=args.hop,
                         debounce=args.debounce, confidence_threshold=args.confidence_threshold, threads=args.threads,
                         topic_map=parse_map(args.topic_map, "topic"), joint_map=parse_map(args.joint_map, "joint"),
                         payload_kg=args.payload, calibration=args.calibration, alpha=args.alpha)


def replay_one(args: argparse.Namespace, bag: Path, options: ReplayOptions) -> int:
    model = load_model(args.model)
    out = None if args.no_output else output_bag(args.out, bag_stem(bag))
    report, score = replay_offline(bag, model, options, out)
    print(report_text(report, score))
    if out is not None:
        base = out.with_suffix("")
        print(f"wrote {out}, {base}.report.json, {base}.report.md, {base}.timeline.png")
    if not report.streams["joint_states"]["counters"]["samples"]:
        print("replay: nothing usable was read (no joint samples)", file=sys.stderr)
        return 1
    return 0


def replay_fleet(args: argparse.Namespace, bags: list[Path], options: ReplayOptions) -> int:
    if args.out is not None and args.out.suffix == ".mcap":
        raise UsageError(f"--out {args.out}: several bags need an output directory, not one .mcap")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be >= 1")
    workers = args.workers or os.cpu_count() or 1
    load_model(args.model)  # a bad model fails once, here, not once per bag
    directory = prepare_directory(args.out or DEFAULT_OUT_DIR, "--out")
    jobs = [FleetJob(str(bag), str(directory / f"{stem}.replay.mcap"), not args.no_output,
                     str(args.model) if args.model else None, options)
            for bag, stem in zip(bags, output_stems(bags))]

    def done(summary: dict) -> None:
        state = "ok" if summary["ok"] else f"FAILED: {summary['error']}"
        print(f"  {summary['bag']}: {state}", flush=True)

    start = time.perf_counter()
    print(f"replaying {len(bags)} bags into {directory}/", flush=True)
    summaries, backend = run_fleet(jobs, workers, args.address, not args.no_ray, done,
                                   lambda text: print(f"replay: {text}", file=sys.stderr, flush=True))
    wall = time.perf_counter() - start
    paths = write_fleet(summaries, backend, wall, directory)
    print(fleet_text(summaries, backend, wall))
    print(f"wrote {', '.join(map(str, paths))}")
    return 0 if all(s["ok"] for s in summaries) else 1


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        bags, fleet = expand_bags(args.bag)
        if args.live:
            if fleet:
                raise UsageError("--live plays one bag")
            if args.alpha is not None:
                raise UsageError("--alpha applies offline; a live replay's labels are the running monitor's "
                                 "(its operating_point_alpha parameter)")
            if not (math.isfinite(args.speed) and args.speed > 0):
                raise UsageError(f"--speed must be a finite number > 0, got {args.speed}")
            if not (math.isfinite(args.wait_for_subscribers) and args.wait_for_subscribers >= 0):
                raise UsageError("--wait-for-subscribers must be a finite number >= 0, "
                                 f"got {args.wait_for_subscribers}")
            return replay_live(bags[0], args.speed, parse_map(args.topic_map, "topic"), args.loop,
                               args.wait_for_subscribers)
        options = options_from(args)
        return replay_fleet(args, bags, options) if fleet else replay_one(args, bags[0], options)
    except (UsageError, ModelLoadError, BagError, ValueError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
