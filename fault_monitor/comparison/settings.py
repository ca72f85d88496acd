"""The comparison's fixed choices and where its data, cache and results live.

- Inputs: (e) the residual front end with context (the shipped input, model_input.py) for every
  method; the seed paper's Eq. 12 inputs (a) fused, (b) two_channel, (c) two_channel + context
  (the previous shipped input) and (d) the residual input without context for the variants.
- Windows: N1 = train.DEFAULT_WINDOW unless a stage varies it; paper protocol hop 29, split
  70/20/10 at random over windows (split seed 0, the seed's protocol: it leaks);
  generalization hop 64, split by episode (the dataset's 70/15/15). The residual input is
  calibrated exactly as `train` does (train.input_spec, train.calibrate_observability) and its
  training windows drop the command stream with train's share (DEFAULT_COMMAND_DROPOUT); its
  sensor fit restarts at an onset step when `restart_jump_deg` says so (the shipped recipe's 0.1°).
- Training: training.fit with the shipped model's recipe (`make model`: 30 epochs, 2000
  windows per class and epoch, patience 8), one torch thread (two OpenMP threads spin-wait
  on a shared two-core machine). The torch methods other than the DCNN get a smaller budget
  (BASELINE_RECIPE, `baseline`); every table says what each run used.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from fault_monitor.classifiers import METHODS
from fault_monitor.host import cpu_description
from fault_monitor.train import DEFAULT_COMMAND_DROPOUT
from fault_monitor.training import TrainConfig

PROTOCOL_HOP = {"paper": 29, "generalization": 64}
PROTOCOL_TEXT = {"paper": "paper protocol (random window split)", "generalization": "generalization (episode split)"}
PAPER_SPLIT_SEED = 0
THREADS = 1
SHIPPED_RECIPE = {"epochs": 30, "max_per_class": 2000, "patience": 8}   # Makefile `make model`
# ANN, LeNet-5, LSTM: fewer epochs and windows, so the whole comparison fits a few hours of a shared 2-core machine.
BASELINE_RECIPE = {"epochs": 20, "max_per_class": 1000}
QUICK_RECIPE = {"epochs": 2, "patience": 2, "max_per_class": 150}
QUICK_EPISODES = 100             # quick runs: the first 100 generalization episodes
QUICK_TEST_WINDOWS = 3000


@dataclass(frozen=True)
class InputVariant:
    key: str
    kind: str          # model_input.KINDS
    context: bool
    text: str


INPUTS = {v.key: v for v in (
    InputVariant("a", "fused", False, "(a) fused scalar of Eq. 12, target joint only (the seed paper)"),
    InputVariant("b", "two_channel", False, "(b) two_channel: a·ΔSensor and b·τ of the target joint"),
    InputVariant("c", "two_channel", True, "(c) two_channel + context (the previous shipped input)"),
    InputVariant("d", "residual", False, "(d) residual front end, target joint only"),
    InputVariant("e", "residual", True, "(e) residual + context (shipped)"),
)}
NEW_INPUT, OLD_INPUT = "e", "c"


@dataclass(frozen=True)
class Settings:
    """Where data, cache and results live, and how big the runs are."""

    paper_data: Path
    generalization_data: Path
    results: Path
    cache: Path
    quick: bool = False
    methods: tuple[str, ...] = tuple(METHODS)
    seed_protocols: tuple[str, ...] = ("paper",)
    seeds: int = 10                                    # the seeds stage's training seeds: 0 .. seeds - 1
    variant_protocols: tuple[str, ...] = tuple(PROTOCOL_HOP)
    noise_protocols: tuple[str, ...] = tuple(PROTOCOL_HOP)
    baseline: dict = field(default_factory=lambda: dict(BASELINE_RECIPE))   # TrainConfig overrides: ANN, LeNet-5, LSTM
    workers: int = 2                                   # processes building the windows' signals
    # The residual input's sensor fit restarts at a position step above this (degrees; 0: never, the
    # recipe every table before 2026-12-25 was made with; `make model` ships 0.1 since 2026-12-24).
    restart_jump_deg: float = 0.0
    # The DCNN's weights averaged over its training steps (TrainConfig.ema_decay; 0: the raw weights,
    # every table before 2026-12-25's seeds_ema). Its runs get their own cache directories (run_tag).
    ema_decay: float = 0.0

    @property
    def run_tag(self) -> str:
        """What the cache directory of a DCNN run of this recipe adds to its name ("" for the default)."""
        return f"ema{self.ema_decay:g}" if self.ema_decay else ""

    def data(self, protocol: str) -> Path:
        return self.paper_data if protocol == "paper" else self.generalization_data

    def train_config(self, method: str, **overrides) -> TrainConfig:
        recipe = dict(QUICK_RECIPE if self.quick else SHIPPED_RECIPE)
        if method != "DCNN" and not self.quick:
            recipe |= self.baseline
        if method == "DCNN" and self.ema_decay:
            recipe["ema_decay"] = self.ema_decay
        return replace(TrainConfig(threads=THREADS, progress=False), **(recipe | overrides))

    def command_dropout(self, variant: str) -> float:
        return DEFAULT_COMMAND_DROPOUT if INPUTS[variant].kind == "residual" else 0.0


def default_settings(repo: Path, quick: bool = False, **changes) -> Settings:
    """Return the repository's layout: data/, data/bench_cache/, results/ (quick: all under data/bench_quick/)."""
    quick_root = repo / "data/bench_quick"
    base = Settings(paper_data=repo / "data/paper", generalization_data=repo / "data/generalization",
                    results=quick_root / "results" if quick else repo / "results",
                    cache=quick_root / "cache" if quick else repo / "data/bench_cache", quick=quick)
    return replace(base, **changes)


def command_line() -> str:
    """How this process was started, relative to the working directory where possible."""
    def short(path: str) -> str:
        try:
            return str(Path(os.path.abspath(path)).relative_to(Path.cwd()))
        except ValueError:
            return path
    return " ".join([short(sys.executable), short(sys.argv[0]), *sys.argv[1:]])


def machine() -> str:
    import torch

    return f"{cpu_description()}, torch {torch.__version__}, Python {platform.python_version()}"


def load_average() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} / {five:.2f} / {fifteen:.2f}"


def utc_now() -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
