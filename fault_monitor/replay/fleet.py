"""Fleet replay: many bags at once, one task per bag, on Ray (local by default, --address for a cluster).

    replay bags/*.mcap                       # Ray on this machine's cores (ray.init(num_cpus=--workers))
    replay /data/bags --address HOST:PORT    # an existing Ray cluster (its nodes need fault_monitor
                                             # installed and the bags at the same paths)

Each task replays one bag exactly as a single `replay` does (one torch thread) and writes
that bag's report; it returns a small summary, from which the fleet summary is made
(fleet_summary.py). A task never raises: a bag that cannot be read, or whose replay fails,
fails its own summary only; a worker that dies takes only its own bag down (Ray:
max_retries=0, its ref raises; local processes: the unfinished bags are rerun one per
fresh process so only the culprit fails).

When Ray is not installed, or the cluster named by --address does not answer a TCP connect
within CONNECT_TIMEOUT_S (ray.init itself waits for minutes on an unreachable address),
replay says so and runs the same tasks on local processes (concurrent.futures, spawn).
Ray is imported here only, in `start_ray`: a single-bag replay never pays for it.
"""

from __future__ import annotations

import socket
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from fault_monitor.bag import BagError
from fault_monitor.model_io import ModelLoadError, load_model
from fault_monitor.replay.fleet_summary import bag_summary, failed_summary
from fault_monitor.replay.offline import replay_offline
from fault_monitor.replay.options import ReplayOptions, UsageError

CONNECT_TIMEOUT_S = 5.0
EXPECTED_ERRORS = (BagError, ModelLoadError, UsageError, ValueError)
_MODELS: dict[str | None, object] = {}   # per worker process: a model is loaded once for all its bags


@dataclass(frozen=True)
class FleetJob:
    bag: str
    out: str                 # output .mcap path; reports beside it
    write_bag: bool          # False: reports only
    model_path: str | None
    options: ReplayOptions


def replay_job(job: FleetJob) -> dict:
    """One bag of a fleet; never raises (the summary says what failed)."""
    try:
        if job.model_path not in _MODELS:
            _MODELS[job.model_path] = load_model(job.model_path)
        out = Path(job.out)
        report, score = replay_offline(Path(job.bag), _MODELS[job.model_path], job.options, out,
                                       write_bag=job.write_bag)
        return bag_summary(job.bag, report, score, out.with_suffix(""))
    except EXPECTED_ERRORS as exc:   # bad input: its own message says it all
        return failed_summary(job.bag, str(exc)[:400])
    except Exception as exc:  # noqa: BLE001 - one bag's failure is its own summary, never the fleet's
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return failed_summary(job.bag, f"{type(exc).__name__}: {str(exc)[:300]} ({Path(where.filename).name}:"
                                       f"{where.lineno})")


def _reachable(address: str) -> str:
    """'' when HOST:PORT accepts a TCP connection, else why not."""
    target = address.split("://", 1)[-1]
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        return f"--address {address!r}: expected HOST:PORT (or ray://HOST:PORT)"
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S):
            return ""
    except OSError as exc:
        return f"the Ray cluster at {address} does not answer ({exc.strerror or exc})"


def start_ray(workers: int, address: str | None) -> tuple[object | None, str]:
    """(ray, 'Ray ...') when Ray runs, else (None, why not)."""
    try:
        import ray  # only the fleet path imports Ray (seconds of start-up, a cluster runtime)
    except ImportError:
        return None, "Ray is not installed (pip install -r requirements.txt)"
    if address and address != "auto":
        problem = _reachable(address)
        if problem:
            return None, problem
    try:
        if address:
            ray.init(address=address, logging_level="ERROR", log_to_driver=False)
            return ray, f"Ray cluster {address}"
        ray.init(num_cpus=workers, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
        return ray, f"Ray (local, {workers} worker(s))"
    except Exception as exc:  # noqa: BLE001 - ray.init raises ConnectionError, RuntimeError, ValueError, ...
        return None, f"Ray would not start ({type(exc).__name__}: {str(exc)[:200]})"


def run_on_ray(ray, jobs: list[FleetJob], on_done: Callable[[dict], None]) -> list[dict]:
    task = ray.remote(num_cpus=1, max_retries=0)(replay_job)
    refs = {task.remote(job): i for i, job in enumerate(jobs)}
    results: dict[int, dict] = {}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            i = refs[ref]
            try:
                results[i] = ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - a dead worker or lost node fails that bag only
                results[i] = failed_summary(jobs[i].bag, f"the Ray task failed ({type(exc).__name__}: "
                                                         f"{str(exc).splitlines()[0][:200]})")
            on_done(results[i])
    return [results[i] for i in range(len(jobs))]


def run_locally(jobs: list[FleetJob], workers: int, on_done: Callable[[dict], None]) -> list[dict]:
    results: dict[int, dict] = {}
    orphans: list[int] = []
    context = get_context("spawn")   # no fork of a process that may hold torch threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(replay_job, job): i for i, job in enumerate(jobs)}
        for future in as_completed(futures):
            try:
                results[futures[future]] = future.result()
            except BrokenProcessPool:
                orphans.append(futures[future])
                continue
            on_done(results[futures[future]])
    for i in sorted(orphans):   # a worker died: each unfinished bag alone, so only the culprit fails
        with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
            try:
                results[i] = pool.submit(replay_job, jobs[i]).result()
            except BrokenProcessPool:
                results[i] = failed_summary(jobs[i].bag, "the replay process died (killed or crashed)")
        on_done(results[i])
    return [results[i] for i in range(len(jobs))]


def run_fleet(jobs: list[FleetJob], workers: int, address: str | None, use_ray: bool,
              on_done: Callable[[dict], None], say: Callable[[str], None]) -> tuple[list[dict], str]:
    """Every job, on Ray when it runs (else local processes); returns (summaries in job order, backend)."""
    ray, backend = start_ray(workers, address) if use_ray else (None, "local processes requested (--no-ray)")
    if ray is not None:
        try:
            return run_on_ray(ray, jobs, on_done), backend
        finally:
            ray.shutdown()
    if use_ray:
        say(f"{backend}: running the fleet on {workers} local process(es) instead")
    return run_locally(jobs, workers, on_done), f"{workers} local process(es)"
