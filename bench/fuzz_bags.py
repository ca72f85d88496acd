"""The long fuzz run of the bag readers and the JointState decoders (test/test_bag_fuzz.py runs a short one).

Random mutations (bit flips, bytes, spans, truncation, insertion, deletion, duplication,
extreme length fields) of one small valid bag per format — the project's MCAP (zstd
chunks), an uncompressed MCAP from the mcap package's writer, ROS 1 plain and bz2 (rosbags'
writer), a rosbag2 sqlite3 file, a rosbag2 directory split into two MCAP files with its
metadata.yaml — and of JointState CDR messages. Each case is checked against the contract
in fault_monitor/bag/fuzz.py: no exception but BagError naming the file, no hang (CPU
deadline per case), no message missing unreported. Prints and writes results/fuzz_bags.csv
and .json: cases run, contract failures (exceptions, hangs, silent losses), max and p99 CPU
time per case, per format.

    .venv/bin/python bench/fuzz_bags.py [--cases 20000] [--seed 7] [--deadline 10]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import numpy as np

from common import print_table, write_results

from fault_monitor.bag import fuzz


def summarise(fmt: str, results: list[fuzz.CaseResult], wall_s: float) -> dict:
    seconds = np.array([r.seconds for r in results])
    failures = [r for r in results if r.problem]
    return {"format": fmt, "cases": len(results), "failures": len(failures),
            "exceptions": sum(1 for r in failures if r.messages == -1 and "CaseTimeout" not in r.problem),
            "hangs": sum(1 for r in failures if "CaseTimeout" in r.problem),
            "refused_with_bag_error": sum(1 for r in results if not r.opened),
            "max_case_ms": round(1000 * float(seconds.max()), 2),
            "p99_case_ms": round(1000 * float(np.percentile(seconds, 99)), 2),
            "wall_s": round(wall_s, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=20000, help="mutations per bag format")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--deadline", type=float, default=10.0, help="CPU seconds after which a case is a hang")
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # the readers warn about every damage they meet: millions of lines
    rows, failures = [], []
    with tempfile.TemporaryDirectory(prefix="fuzz_bags_") as tmp:
        originals = fuzz.write_originals(Path(tmp) / "originals")
        for i, (fmt, path) in enumerate(originals.items()):
            start = time.perf_counter()
            results = fuzz.fuzz_format(fmt, path, args.cases, args.seed + i, Path(tmp) / "cases", args.deadline)
            rows.append(summarise(fmt, results, time.perf_counter() - start))
            failures += [r for r in results if r.problem]
            print(f"{fmt}: {rows[-1]['cases']} cases, {rows[-1]['failures']} failures", flush=True)
    start = time.perf_counter()
    results = fuzz.fuzz_joint_states(args.cases * 5, args.seed)
    rows.append(summarise("joint_state_cdr", results, time.perf_counter() - start))
    failures += [r for r in results if r.problem]
    total = {"format": "all", "cases": sum(r["cases"] for r in rows),
             **{k: sum(r[k] for r in rows) for k in ("failures", "exceptions", "hangs", "refused_with_bag_error")},
             "max_case_ms": max(r["max_case_ms"] for r in rows), "p99_case_ms": max(r["p99_case_ms"] for r in rows),
             "wall_s": round(sum(r["wall_s"] for r in rows), 1)}
    rows.append(total)
    print_table(rows)
    print(f"cases run: {total['cases']}, exceptions: {total['exceptions']}, hangs: {total['hangs']}, "
          f"contract failures: {total['failures']}, max time per case: {total['max_case_ms']} ms CPU")
    for r in failures[:20]:
        print(f"  FAILED {r.fmt} case {r.case} (seed {args.seed}): {r.mutation}: {r.problem}")
    write_results("fuzz_bags", rows, {"cases_per_format": args.cases, "seed": args.seed,
                                      "deadline_cpu_s": args.deadline,
                                      "failures": [r.__dict__ for r in failures[:100]]})


if __name__ == "__main__":
    main()
