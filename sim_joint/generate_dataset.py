"""`generate_dataset`: simulate episodes of a protocol without ROS and write them to disk.

    generate_dataset --protocol generalization --episodes 400 --seed 1 --out data/gen
    generate_dataset --episodes 400 --seed 1 --mismatch 0.1 --out data/gen_mismatch

--mismatch M trains with plant-versus-model mismatch: each episode's plant deviates from the
nominal model by a relative magnitude drawn uniform in [0, M] (link masses, centres of mass,
inertias, friction, rotor inertia, payload; sim_joint/mismatch.py); --mismatch-fixed M gives
every episode magnitude M (benches). episodes.jsonl stores each episode's magnitude
(`mismatch`) and the payload ESTIMATE (`payload_kg`): what the controller and a monitor know.

Every episode also carries the identified dynamics of its own plant (`calibration`, from a
healthy commissioning run on other trajectories: sim_joint/calibration_run.py), which is what
the monitor uses for that arm; --no-calibration leaves them out (the monitor then uses the
nominal URDF).

Deterministic per seed (each episode has its own seed derived from the dataset seed and
its id), parallel over the available cores, one episode in memory per worker.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from threadpoolctl import threadpool_limits
from tqdm import tqdm

from fault_monitor.dataset import EpisodeRecord, append_index, write_episode, write_header
from fault_monitor.output_paths import OutputPathError, prepare_directory
from fault_monitor.residuals import TORQUE_LEADS
from fault_monitor.worker_pool import map_jobs, worker_count
from sim_joint.calibration_run import CALIBRATION_SEGMENT_S, CALIBRATION_SEGMENTS, calibrate_episode, calibration_array
from sim_joint.integrator import DEFAULT_INTEGRATOR, INTEGRATORS, check_integrator
from sim_joint.mismatch import MAX_MISMATCH
from sim_joint.protocols import PROTOCOLS, EpisodeSpec, episodes_for
from sim_joint.robot import JOINT_NAMES
from sim_joint.simulator import STREAMS, ArmSimulator


def simulate(spec: EpisodeSpec, integrator: str = DEFAULT_INTEGRATOR, calibration: bool = False,
             torque_lead: int = 0) -> dict:
    """Run one episode.

    Returns every stream (n, 6), `label`, and with `calibration` the identified dynamics of its plant
    (identified with the residual front end's `torque_lead`, residuals.py).
    """
    sim = ArmSimulator(replace(spec.sim_config(), integrator=integrator), schedule=spec.schedule())
    out = sim.run(spec.num_samples)
    arrays = {name: out[name] for name in STREAMS} | {"label": out.label}
    if calibration:
        arrays["calibration"] = calibration_array(calibrate_episode(spec, integrator, torque_lead))
    return arrays


def _work(args: tuple[Path, dict, str, bool, int]) -> tuple[EpisodeRecord, float]:
    root, spec_dict, integrator, calibration, torque_lead = args
    start = time.process_time()
    with threadpool_limits(1):  # one process per core: BLAS threads on top would fight over them
        arrays = simulate(EpisodeSpec.from_dict(spec_dict), integrator, calibration, torque_lead)
    record = write_episode(root, spec_dict, arrays)
    return record, time.process_time() - start


def generate(protocol: str, out: Path, seed: int, num_episodes: int | None = None, workers: int | None = None,
             progress: bool = True, limit: int | None = None, mismatch_max: float = 0.0,
             mismatch_fixed: float | None = None, integrator: str = DEFAULT_INTEGRATOR, calibration: bool = True,
             torque_lead: int = 0) -> dict:
    """Write the dataset; returns throughput figures (simulated s per CPU s).

    limit keeps only the first `limit` episodes of the protocol (quick checks); mismatch_max
    and mismatch_fixed: plant-versus-model mismatch (module doc); integrator: see
    sim_joint/integrator.py (euler_0.1ms reproduces datasets made before rk4_1ms); torque_lead: the
    residual front end's pairing of torque and state the calibrations are identified with (residuals.py).
    """
    check_integrator(integrator)
    specs = episodes_for(protocol, seed, num_episodes, mismatch_max, mismatch_fixed)[:limit]
    mismatch = ({"mode": "fixed", "magnitude": mismatch_fixed} if mismatch_fixed is not None
                else {"mode": "uniform", "max": mismatch_max} if mismatch_max else {"mode": "none"})
    header = {"num_episodes": len(specs), "mismatch": mismatch, "integrator": integrator,
              "calibration": {"segments": CALIBRATION_SEGMENTS, "segment_s": CALIBRATION_SEGMENT_S,
                              "torque_lead": torque_lead} if calibration else None}
    write_header(out, protocol, seed, JOINT_NAMES, STREAMS, header)
    workers = max(1, min(worker_count(workers or os.cpu_count() or 1), len(specs)))
    jobs = [(out, spec.to_dict(), integrator, calibration, torque_lead) for spec in specs]
    cpu = 0.0
    wall = time.perf_counter()
    records = []
    bar = tqdm(total=len(jobs), desc=f"{protocol} episodes", unit="ep", disable=not progress)
    try:
        for record, cpu_s in map_jobs(_work, jobs, workers, ordered=False):
            append_index(out, record)
            records.append(record)
            cpu += cpu_s
            bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - wall
    simulated = sum(spec.duration_s for spec in specs)
    if calibration:  # the commissioning runs are simulated too
        simulated += len(specs) * CALIBRATION_SEGMENTS * CALIBRATION_SEGMENT_S
    return {"episodes": len(specs), "simulated_s": simulated, "cpu_s": cpu, "wall_s": wall,
            "realtime_per_core": simulated / cpu if cpu else float("nan"), "workers": workers}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="generate_dataset", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--protocol", choices=PROTOCOLS, default="generalization")
    parser.add_argument("--episodes", type=int, default=None,
                        help="number of episodes (generalization; default 400). The paper protocol is fixed at 60.")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True, help="output directory (created)")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument("--limit", type=int, default=None, help="only the first N episodes (quick checks)")
    parser.add_argument("--integrator", choices=tuple(INTEGRATORS), default=DEFAULT_INTEGRATOR,
                        help="the plant's integrator (sim_joint/integrator.py); euler_0.1ms reproduces older datasets")
    parser.add_argument("--no-calibration", action="store_true",
                        help="leave out each episode's identified dynamics (the monitor then uses the nominal URDF)")
    parser.add_argument("--torque-lead", type=int, choices=TORQUE_LEADS, default=0,
                        help="identify each episode's dynamics with tau_meas paired this many samples ahead of the "
                        "state (fault_monitor/residuals.py; 0 keeps datasets made before the option)")
    mismatch = parser.add_mutually_exclusive_group()
    mismatch.add_argument("--mismatch", type=float, default=0.0, metavar="M",
                          help=f"plant-versus-model mismatch drawn per episode uniform in [0, M], M <= {MAX_MISMATCH} "
                          "(generalization protocol; default 0: the plant is the nominal model)")
    mismatch.add_argument("--mismatch-fixed", type=float, default=None, metavar="M",
                          help="every episode's mismatch exactly M (benches)")
    args = parser.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        parser.error("--episodes must be >= 1")
    for flag, value in (("--limit", args.limit), ("--workers", args.workers)):
        if value is not None and value < 1:   # --limit 0 wrote an empty dataset, -3 dropped the last three
            parser.error(f"{flag} must be >= 1, got {value}")
    try:
        prepare_directory(args.out, "--out", create=False)
    except OutputPathError as exc:
        parser.error(str(exc))
    if args.out.exists() and any(args.out.iterdir()):
        parser.error(f"--out {args.out} exists and is not empty")
    for flag, value in (("--mismatch", args.mismatch), ("--mismatch-fixed", args.mismatch_fixed)):
        if value is not None and not 0.0 <= value <= MAX_MISMATCH:  # NaN fails too
            parser.error(f"{flag} must lie in [0, {MAX_MISMATCH}], got {value}")
    if args.protocol == "paper" and (args.mismatch or args.mismatch_fixed is not None):
        parser.error("--mismatch and --mismatch-fixed apply to the generalization protocol only")
    stats = generate(args.protocol, args.out, args.seed, args.episodes, args.workers, limit=args.limit,
                     mismatch_max=args.mismatch, mismatch_fixed=args.mismatch_fixed, integrator=args.integrator,
                     calibration=not args.no_calibration, torque_lead=args.torque_lead)
    print(f"wrote {stats['episodes']} episodes ({stats['simulated_s']:.0f} simulated s) to {args.out} in "
          f"{stats['wall_s']:.1f} s wall; {stats['realtime_per_core']:.1f}x real time per core")
    return 0


if __name__ == "__main__":
    sys.exit(main())
