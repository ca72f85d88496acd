"""Building a dataset's windows: one process, two forked workers, two spawned ones (worker_pool.py).

`build_windows` runs every episode through the residual front end (the step that costs) on
`worker_pool.map_jobs`: forked workers while the process holds no fork-unsafe module, the
calling process itself once torch, ONNX Runtime or rclpy is loaded (a forked worker had hung
there). This bench measures, in one run on the same episodes, what that costs and what the
alternative ("spawn" workers, which re-import the front end) would have given:

    .venv/bin/python bench/bench_windows.py [--data data/unseen] [--hop 64]

Each figure is the median of `--repeats` builds; the ratios are against one process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from multiprocessing import get_context
from pathlib import Path

from common import REPO, print_table, write_results

from fault_monitor import windows as windows_module
from fault_monitor.dataset import Dataset
from fault_monitor.model_input import spec_from_metadata
from fault_monitor.observability import ObservabilityConfig
from fault_monitor.windows import build_windows
from fault_monitor.worker_pool import fork_unsafe_modules


def timed(build, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        build()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def spawned_signals(dataset: Dataset, spec, workers: int) -> dict:
    """Compute the signals on `workers` spawned processes: the route build_windows does not take."""
    names = tuple(dataset.header.get("joint_names", ()))
    jobs = [(dataset.root, i, spec, names) for i in range(len(dataset.records))]
    with get_context("spawn").Pool(workers) as pool:
        return dict(pool.imap_unordered(windows_module._episode_job, jobs, chunksize=4))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=REPO / "data/unseen")
    parser.add_argument("--hop", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if not (args.data / "dataset.json").is_file():
        print(f"bench_windows: {args.data} has no dataset (make evaluate generates data/unseen)", file=sys.stderr)
        return 2
    if args.hop < 1 or args.repeats < 1:
        parser.error("--hop and --repeats must be >= 1")
    if fork_unsafe_modules():
        print(f"bench_windows: {fork_unsafe_modules()} already loaded: the forked row cannot be measured",
              file=sys.stderr)
        return 2
    shipped = json.loads((REPO / "models/dcnn.json").read_text())
    spec = spec_from_metadata(shipped)
    observability = ObservabilityConfig.from_dict(shipped["observability"])
    dataset = Dataset(args.data)

    def build(workers: int):
        return build_windows(dataset, shipped["window"], args.hop, spec, observability=observability, workers=workers)

    one = timed(lambda: build(1), args.repeats)
    forked = timed(lambda: build(2), args.repeats)
    spawned = timed(lambda: spawned_signals(dataset, spec, 2), args.repeats)
    signals_one = timed(lambda: windows_module._all_signals(dataset, spec, list(range(len(dataset.records))), 1),
                        args.repeats)
    import torch  # noqa: F401  (now build_windows runs its jobs in this process)
    after_torch = timed(lambda: build(2), args.repeats)
    episodes = len(dataset.records)
    rows = [
        {"figure": "build_windows, one process", "s": round(one, 2), "vs one process": 1.0},
        {"figure": "build_windows, 2 forked workers (no torch loaded)", "s": round(forked, 2),
         "vs one process": round(forked / one, 2)},
        {"figure": "build_windows, workers=2 after import torch (runs in this process)", "s": round(after_torch, 2),
         "vs one process": round(after_torch / one, 2)},
        {"figure": "the episodes' signals alone, one process", "s": round(signals_one, 2),
         "vs one process": round(signals_one / one, 2)},
        {"figure": "the episodes' signals alone, 2 spawned workers (not used)", "s": round(spawned, 2),
         "vs one process": round(spawned / one, 2)},
    ]
    print(f"{episodes} episodes of {args.data}, hop {args.hop}, median of {args.repeats}")
    print_table(rows)
    write_results("bench_windows", rows, {"data": str(args.data), "episodes": episodes, "hop": args.hop,
                                          "repeats": args.repeats})
    return 0


if __name__ == "__main__":
    sys.exit(main())
