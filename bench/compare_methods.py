"""SVM / ANN / LeNet-5 / LSTM / DCNN on both protocols, the DCNN's inputs and seeds, and noise.

    .venv/bin/python bench/compare_methods.py --stage all          # everything, resumable
    .venv/bin/python bench/compare_methods.py --stage paper        # one stage
    .venv/bin/python bench/compare_methods.py --stage all --quick  # smoke run, minutes

Stages (each writes results/<stage files>.csv and .md; the combined results/compare_methods.*
is refreshed from the cached runs after every stage):

  paper           every method on the paper protocol (60 conditions, windows split at random)
  generalization  every method on the generalization protocol (split by episode)
  seeds           the DCNN from 10 random initialisations (min / mean / max, and the physical ceiling)
  variants        the DCNN's inputs (a) fused, (b) two_channel, (c) + context, (d) residual, (e) + context
  noise           balanced accuracy at SNR 30 / 20 / 10 dB: on the classifier input, and on the raw streams
  timing          re-time the comparison's models side by side (methods take turns)
  lr              Adam at the seed paper's lr 0.2, decay 0.99, next to the project's (not in `all`)

The library is fault_monitor.comparison (what every stage does, the cache under
data/bench_cache/, the fixed choices); the N1 sweep is bench/sweep_window.py.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

from fault_monitor.comparison.noise import stage_noise
from fault_monitor.comparison.settings import BASELINE_RECIPE, PROTOCOL_HOP, THREADS, default_settings, load_average
from fault_monitor.comparison.stages import (combined_report, stage_lr, stage_methods, stage_seeds, stage_timing,
                                             stage_variants)
from fault_monitor.comparison.store import WindowStore

REPO = Path(__file__).resolve().parent.parent
STAGES = ("paper", "generalization", "variants", "seeds", "noise", "timing")
EXTRA_STAGES = ("lr",)   # not part of --stage all


def parse(argv: list[str] | None) -> argparse.Namespace:
    from fault_monitor.classifiers import METHODS

    parser = argparse.ArgumentParser(prog="compare_methods", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stage", choices=(*STAGES, *EXTRA_STAGES, "all"), default="all")
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 epochs, subsampled; under data/bench_quick")
    parser.add_argument("--paper-data", type=Path, default=REPO / "data/paper")
    parser.add_argument("--generalization-data", type=Path, default=REPO / "data/generalization")
    parser.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
    parser.add_argument("--seed-protocols", nargs="+", choices=list(PROTOCOL_HOP), default=["paper"])
    parser.add_argument("--seeds", type=int, default=10,
                        help="the seeds stage trains seeds 0 .. SEEDS-1 (default 10, the seed paper's count)")
    parser.add_argument("--variant-protocols", nargs="+", choices=list(PROTOCOL_HOP), default=list(PROTOCOL_HOP))
    parser.add_argument("--noise-protocols", nargs="+", choices=list(PROTOCOL_HOP), default=list(PROTOCOL_HOP))
    parser.add_argument("--baseline-epochs", type=int, default=None,
                        help=f"epochs of ANN, LeNet-5 and LSTM (default {BASELINE_RECIPE['epochs']})")
    parser.add_argument("--baseline-max-per-class", type=int, default=None,
                        help="windows per class and epoch of ANN, LeNet-5, LSTM "
                             f"(default {BASELINE_RECIPE['max_per_class']})")
    parser.add_argument("--results", type=Path, default=None, help="default results/ (quick: data/bench_quick/results)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="default data/bench_cache (quick: data/bench_quick/cache)")
    parser.add_argument("--workers", type=int, default=2, help="processes building the windows' signals")
    parser.add_argument("--restart-jump-deg", type=float, default=0.0,
                        help="the residual input's sensor fit restarts at a position step above this (degrees; "
                        "default 0, never: the recipe of the tables before 2026-12-25; `make model` ships 0.1)")
    parser.add_argument("--ema-decay", type=float, default=0.0,
                        help="the DCNN validates and keeps a moving average of its weights, this decay per step "
                        "(default 0, none: every table before 2026-12-25's seeds_ema; training.TrainConfig)")
    args = parser.parse_args(argv)
    if not 0 <= args.ema_decay < 1:
        parser.error(f"--ema-decay must lie in [0, 1), got {args.ema_decay}")
    if not (math.isfinite(args.restart_jump_deg) and args.restart_jump_deg >= 0):
        parser.error(f"--restart-jump-deg must be a finite angle >= 0 degrees, got {args.restart_jump_deg}")
    for flag, value in (("--seeds", args.seeds), ("--baseline-epochs", args.baseline_epochs),
                        ("--baseline-max-per-class", args.baseline_max_per_class), ("--workers", args.workers)):
        if value is not None and value < 1:   # the baselines' were a TrainConfigError traceback mid-run
            parser.error(f"{flag} must be at least 1, got {value}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    baseline = BASELINE_RECIPE | {k: v for k, v in (("epochs", args.baseline_epochs),
                                                    ("max_per_class", args.baseline_max_per_class)) if v is not None}
    settings = default_settings(REPO, args.quick, paper_data=args.paper_data,
                                generalization_data=args.generalization_data, methods=tuple(args.methods),
                                seed_protocols=tuple(args.seed_protocols), seeds=args.seeds,
                                variant_protocols=tuple(args.variant_protocols),
                                noise_protocols=tuple(args.noise_protocols), baseline=baseline,
                                workers=args.workers, restart_jump_deg=args.restart_jump_deg,
                                ema_decay=args.ema_decay)
    settings = replace(settings, **{k: v for k, v in (("results", args.results), ("cache", args.cache)) if v})
    settings.results.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(THREADS)
    store = WindowStore(settings)
    for stage in STAGES if args.stage == "all" else (args.stage,):
        started, load = time.perf_counter(), load_average()
        print(f"== stage {stage} (load average {load})", flush=True)
        if stage in PROTOCOL_HOP:
            stage_methods(settings, store, stage, started, load)
        else:
            {"variants": stage_variants, "seeds": stage_seeds, "noise": stage_noise, "timing": stage_timing,
             "lr": stage_lr}[stage](settings, store, started, load)
        combined_report(settings, store, started, load)
        print(f"== stage {stage} done in {(time.perf_counter() - started) / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
