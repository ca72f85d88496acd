"""The window length N1 against the detection delay it implies, MEASURED online.

    .venv/bin/python bench/sweep_window.py                       # N1 = 256 512 1024 2048
    .venv/bin/python bench/sweep_window.py --windows 512 1024    # a subset (cached runs reused)
    .venv/bin/python bench/sweep_window.py --quick               # smoke run
    .venv/bin/python bench/sweep_window.py --variant d --windows 512   # input (d): the target joint alone

For each N1 the DCNN on the shipped input is trained like the shipped model on the
generalization protocol (cached with bench/compare_methods.py's runs under data/bench_cache/)
and every test episode is replayed through MonitorPipeline as CDR bytes; what is measured and
how: fault_monitor/comparison/sweep.py. Writes results/window_sweep.csv, .md and .png.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from fault_monitor.comparison.settings import INPUTS, NEW_INPUT, THREADS, default_settings
from fault_monitor.comparison.store import WindowStore
from fault_monitor.comparison.sweep import stage_sweep

REPO = Path(__file__).resolve().parent.parent
WINDOWS = (256, 512, 1024, 2048)
RESIDUAL_VARIANTS = tuple(key for key, v in INPUTS.items() if v.kind == "residual")
QUICK_EPISODES = 10


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sweep_window", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--windows", type=int, nargs="+", default=list(WINDOWS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", type=Path, default=REPO / "data/generalization")
    parser.add_argument("--max-episodes", type=int, default=None, help="replay only the first N test episodes")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 epochs, 10 episodes, under data/bench_quick")
    parser.add_argument("--workers", type=int, default=2, help="processes building the windows' signals")
    parser.add_argument("--variant", choices=RESIDUAL_VARIANTS, default=NEW_INPUT,
                        help="residual input: e (+ context, shipped; results/window_sweep.*) or d (target joint "
                             "only; results/window_sweep_d.*)")
    args = parser.parse_args(argv)
    if any(w < 256 or w % 256 for w in args.windows):
        parser.error(f"--windows must be positive multiples of 256, got {args.windows}")
    settings = default_settings(REPO, args.quick, generalization_data=args.data, workers=args.workers)
    settings.results.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(THREADS)
    max_episodes = QUICK_EPISODES if args.quick and args.max_episodes is None else args.max_episodes
    stage_sweep(settings, WindowStore(settings), args.windows, max_episodes, seed=args.seed, variant=args.variant)
    return 0


if __name__ == "__main__":
    sys.exit(main())
