"""The package's worker pools: forked processes where forking is safe, this process where it is not.

A forked child gets a copy of every lock of its parent but only the thread that forked. A lock
that another thread held at the fork is never released in the child, and the worker hangs
(seen in `build_windows` after `load_model`, intermittently). torch's intra-op pool (GNU
OpenMP), ONNX Runtime's and rclpy's DDS threads are not documented as safe to fork under;
OpenBLAS, which numpy starts at import, registers fork handlers, so a process with only
numpy and Pinocchio (the dataset and bag generators from their command line) forks safely. A
process that loaded one of `FORK_UNSAFE_MODULES` runs its jobs itself instead. Not "spawn":
a spawned worker re-runs the caller's main script, so a script without an `if __name__ ==
"__main__"` guard respawned failing workers forever. The price, measured by
bench/bench_windows.py on the 100 unseen episodes: build_windows takes 1.05x its one-process
time once torch is loaded, against 0.63x on two forked workers (two spawned workers would
have made the episodes' signals 0.74x as long as in one process).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Iterator
from multiprocessing import get_context
from typing import TypeVar

FORK_UNSAFE_MODULES = ("torch", "onnxruntime", "rclpy")

Job = TypeVar("Job")
Result = TypeVar("Result")


def fork_unsafe_modules() -> list[str]:
    """List the modules of FORK_UNSAFE_MODULES this process has imported."""
    return [name for name in FORK_UNSAFE_MODULES if name in sys.modules]


def worker_count(requested: int) -> int:
    """How many processes `map_jobs` runs for `requested`: 1 (this one) once a fork-unsafe module is loaded."""
    return 1 if fork_unsafe_modules() else max(1, requested)


def map_jobs(function: Callable[[Job], Result], jobs: Iterable[Job], workers: int, ordered: bool = True,
             chunksize: int = 1) -> Iterator[Result]:
    """Yield `function(job)` for every job: on up to `workers` forked processes, or here (see the module doc).

    `ordered` False yields each result as it is done. `function` must be a module-level callable.
    """
    jobs = list(jobs)
    workers = min(worker_count(workers), len(jobs))
    if workers <= 1:
        yield from map(function, jobs)
        return
    with get_context("fork").Pool(workers) as pool:
        yield from (pool.imap if ordered else pool.imap_unordered)(function, jobs, chunksize)


__all__ = ["FORK_UNSAFE_MODULES", "fork_unsafe_modules", "map_jobs", "worker_count"]
