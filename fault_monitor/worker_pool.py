"""The multiprocessing context of the package's worker pools: fork only a process that is safe to fork.

A forked child gets a copy of every lock of its parent but only the thread that forked. A lock
that another thread held at the fork is never released in the child, and the worker hangs
(seen in `build_windows` after `load_model`: torch's and ONNX Runtime's intra-op thread
pools, and rclpy's DDS threads, install no fork handlers). OpenBLAS, which numpy starts at
import, does: a process with only numpy and Pinocchio (the dataset and bag generators from
their command line) forks safely and cheaply. Any process that loaded one of
`FORK_UNSAFE_MODULES` gets "spawn": fresh workers that pay their own imports (about 1.5 s for
the residual front end) and share no lock.
"""

from __future__ import annotations

import sys
from multiprocessing import get_context
from multiprocessing.context import BaseContext

FORK_UNSAFE_MODULES = ("torch", "onnxruntime", "rclpy")


def fork_unsafe_modules() -> list[str]:
    """List the modules of FORK_UNSAFE_MODULES this process has imported."""
    return [name for name in FORK_UNSAFE_MODULES if name in sys.modules]


def pool_context() -> BaseContext:
    """Choose fork while no fork-unsafe module is loaded, spawn after."""
    return get_context("spawn" if fork_unsafe_modules() else "fork")


__all__ = ["FORK_UNSAFE_MODULES", "fork_unsafe_modules", "pool_context"]
