"""`python -m fault_monitor.bag BAG...`: what `ros2 bag info` would say of each bag, plus any damage."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from fault_monitor.bag.errors import BagError
from fault_monitor.bag.formats import read_bag


def main(argv: list[str] | None = None) -> int:
    """`python -m fault_monitor.bag BAG...` (directories, .mcap, .db3, ROS 1 .bag).

    Exit status 0: every bag complete and undamaged; 2: some bag incomplete, damaged or
    with skipped topics; 1: some path is no bag at all.
    """
    parser = argparse.ArgumentParser(prog="python -m fault_monitor.bag", description=main.__doc__)
    parser.add_argument("bags", nargs="+", type=Path)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    status = 0
    for path in args.bags:
        try:
            _, report = read_bag(path)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
            continue
        print(report.describe())
        status = status or (0 if report.ok else 2)
    return status
