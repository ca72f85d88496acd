"""`train`: train the DCNN on a generated dataset and write models/dcnn.pt + dcnn.json.

    train --data data/generalization --out models/dcnn.pt

The input is the residual front end (model_input.py, kind "residual") unless --kind picks
one of the seed paper's Eq. 12 variants. Before the windows are cut, the model residual's
noise is measured on healthy training episodes (it whitens the sensor-fault estimator, so
its standard errors are in radians, which is what observability.py compares with the
smallest fault). Adam with a per-epoch exponential learning-rate decay, L2 regularisation,
early stopping on the validation split, fixed seeds, CPU only. The normalisation statistics
come from the training split alone and are stored with the model. The test split is scored
once, at the end; the figures go into the metadata. Training curves: <out>_training.png.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from fault_monitor.classifiers.dcnn import DCNN
from fault_monitor.dataset import Dataset, DatasetError
from fault_monitor.fusion import Fusion
from fault_monitor.labels import NUM_CLASSES
from fault_monitor.metrics import per_class_table
from fault_monitor.model_metadata import describe_and_save
from fault_monitor.model_input import KINDS, InputSpec
from fault_monitor.observability import ObservabilityConfig
from fault_monitor.output_paths import prepare_file
from fault_monitor.residuals import TORQUE_LEADS, WARM_UP_SAMPLES, ResidualConfig, ResidualFilter
from fault_monitor.sensor_estimator import EstimatorConfig
from fault_monitor.training import TrainConfig, TrainConfigError, fit, untrained_network
from fault_monitor.windows import SIGNAL, build_windows, episode_robot, episode_signals

DEFAULT_WINDOW = 512
DEFAULT_HOP = 64
DEFAULT_COMMAND_DROPOUT = 0.2
CALIBRATION_EPISODES = 24
# The offset rule-out waits this many estimator time constants after the fit forgot its past
# (observability.py `offset_rule_out_settle_s`; 3 s at 0.5 s, chosen on validation episodes among
# 0-6 s, README "An offset ruled out too early"): the onset's settling then weighs e^-6 in the fit.
RULE_OUT_SETTLE_TIME_CONSTANTS = 6.0


def calibrate_residual_noise(dataset: Dataset, config: ResidualConfig = ResidualConfig(),
                             episodes: int = CALIBRATION_EPISODES) -> ResidualConfig:
    """Calibrate the residual noise: the median, over healthy training episodes, of each joint's r_m std."""
    names = tuple(dataset.header.get("joint_names", ()))
    healthy = [r for r in dataset.records if r.spec.get("label") == "F10" and r.split in ("train", None)][:episodes]
    if not healthy:
        return config
    stds = []
    for record in healthy:
        arrays = dataset.load(record)
        robot = episode_robot(record, arrays, names)
        block = ResidualFilter(robot, config).process(arrays["q_sensor"], arrays["v_sensor"], arrays["tau_meas"])
        stds.append(block.r_m[WARM_UP_SAMPLES:].std(axis=0))
    noise = np.maximum(np.median(np.asarray(stds), axis=0), 1e-4)
    return replace(config, noise=tuple(float(round(x, 6)) for x in noise))


def calibrate_observability(dataset: Dataset, spec: InputSpec, window: int,
                            episodes: int = CALIBRATION_EPISODES, gain_vs_offset: bool = False) -> ObservabilityConfig:
    """Calibrate, per joint, the 99th percentile of |window-mean z-score| of the offset and gain estimates.

    On healthy training episodes: what a healthy arm shows beyond white noise (observability.py).
    """
    if spec.kind != "residual":
        return ObservabilityConfig(gain_vs_offset=gain_vs_offset)
    rule_out = spec.residual.estimator.estimate_is_the_offset
    settle = RULE_OUT_SETTLE_TIME_CONSTANTS * spec.residual.estimator.time_constant_s if rule_out else 0.0
    config = ObservabilityConfig(gain_vs_offset=gain_vs_offset, offset_rule_out=rule_out,
                                 offset_rule_out_settle_s=settle)
    names = tuple(dataset.header.get("joint_names", ()))
    healthy = [r for r in dataset.records if r.spec.get("label") == "F10" and r.split in ("train", None)][:episodes]
    offsets, gains = [], []
    for record in healthy:
        signals = episode_signals(record, dataset.load(record), spec, names)          # (J, C, T)
        for start in range(WARM_UP_SAMPLES, signals.shape[-1] - window + 1, window // 2):
            part = signals[:, :, start: start + window]
            offsets.append(np.abs(part[:, SIGNAL["offset_z"]].mean(axis=-1)))
            gains.append(np.abs(part[:, SIGNAL["gain_z"]].mean(axis=-1)))
    if not offsets:
        return config
    return replace(config, offset_floor=tuple(float(x) for x in np.percentile(offsets, 99, axis=0).round(3)),
                   gain_floor=tuple(float(x) for x in np.percentile(gains, 99, axis=0).round(3)))


def input_spec(dataset: Dataset, kind: str, context: bool, misfit_scaling: bool = False,
               torque_lead: int | None = None, restart_jump_deg: float = 0.0) -> InputSpec:
    joints = len(dataset.header.get("joint_names", ())) or 6
    if kind == "residual":
        torque_lead = (dataset.torque_lead or 0) if torque_lead is None else torque_lead
        estimator = EstimatorConfig(misfit_scaling=misfit_scaling, restart_jump=math.radians(restart_jump_deg))
        residual = ResidualConfig(estimator=estimator, torque_lead=torque_lead)
        return InputSpec(kind="residual", context=context, joints=joints,
                         residual=calibrate_residual_noise(dataset, residual))
    return InputSpec(kind=kind, context=context, joints=joints, fusion=Fusion(mode=kind))


def train_dcnn(data: Path, out: Path, window: int = DEFAULT_WINDOW, hop: int = DEFAULT_HOP, kind: str = "residual",
               context: bool = True, config: TrainConfig = TrainConfig(),
               command_dropout: float = DEFAULT_COMMAND_DROPOUT, command: str = "", misfit_scaling: bool = False,
               torque_lead: int | None = None, restart_jump_deg: float = 0.0, gain_vs_offset: bool = False) -> dict:
    """Train, score on the test split, save; returns the metadata written."""
    dataset = Dataset(data)
    spec = input_spec(dataset, kind, context, misfit_scaling, torque_lead, restart_jump_deg)
    observability = calibrate_observability(dataset, spec, window, gain_vs_offset=gain_vs_offset)
    windows = build_windows(dataset, window, hop, spec, split_seed=config.seed,
                            command_dropout=command_dropout if kind == "residual" else 0.0,
                            observability=observability)
    train, val = windows.of_split("train"), windows.of_split("val")
    if not len(train) or not len(val):
        raise DatasetError(f"{data}: needs training and validation windows (have {len(train)} and {len(val)})")
    model = untrained_network(lambda: DCNN(window, spec.channels, NUM_CLASSES), train, config.seed)
    history = fit(model, train, val, config)
    return describe_and_save(model, dataset, windows, history, config, hop, out, command)


# The training recipe's flags (TrainConfig's fields) that need more than their name.
RECIPE_HELP = {
    "lr_decay": "multiplied into the learning rate after every epoch, in (0, 1]",
    "patience": "epochs without a better validation loss before stopping",
    "max_per_class": "training windows per class and epoch",
    "ema_decay": "validate and keep a moving average of the weights, this decay per optimiser step, in [0, 1) "
                 "(default 0: the trained weights themselves; README, \"The same seeds with the weights' moving "
                 "average\")",
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="dataset directory (generate_dataset --out)")
    parser.add_argument("--out", type=Path, default=Path("models/dcnn.pt"))
    parser.add_argument("--window", type=int, default=DEFAULT_WINDOW, help="N1, a multiple of 256")
    parser.add_argument("--hop", type=int, default=DEFAULT_HOP, help="samples between training windows")
    parser.add_argument("--kind", choices=KINDS, default="residual", help="classifier input (model_input.py)")
    parser.add_argument("--context", action=argparse.BooleanOptionalAction, default=True,
                        help="classify each joint with every joint's signals in view (model_input.py)")
    parser.add_argument("--command-dropout", type=float, default=DEFAULT_COMMAND_DROPOUT,
                        help="share of training windows without /joint_commands (residual input)")
    parser.add_argument("--misfit-scaling", action=argparse.BooleanOptionalAction, default=False,
                        help="deflate the sensor estimator's z-scores by its fit's misfit (sensor_estimator.py)")
    parser.add_argument("--torque-lead", type=int, choices=TORQUE_LEADS, default=None,
                        help="samples by which the effort stream leads the state it drives (residuals.py; default: "
                        "what the dataset's calibrations were identified with)")
    parser.add_argument("--restart-jump-deg", type=float, default=0.0,
                        help="the sensor estimator forgets its past at a position step above this (degrees; 0: "
                        "never; sensor_estimator.py)")
    parser.add_argument("--gain-vs-offset", action=argparse.BooleanOptionalAction, default=False,
                        help="observability: sensor offset and gain each against healthy and against each other "
                        "(default off: the marginal rule, the shipped model's; observability.py)")
    defaults = TrainConfig()
    for name, value in asdict(defaults).items():   # every field, ema_decay too (to_dict drops it at 0)
        if name == "progress":
            continue
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(value), default=value, help=RECIPE_HELP.get(name))
    args = parser.parse_args(argv)
    if args.window < 256 or args.window % 256:
        parser.error(f"--window must be a positive multiple of 256, got {args.window}")
    if not 0.0 <= args.command_dropout < 1.0:
        parser.error("--command-dropout must lie in [0, 1)")
    if not (math.isfinite(args.restart_jump_deg) and args.restart_jump_deg >= 0):
        parser.error(f"--restart-jump-deg must be a finite angle >= 0, got {args.restart_jump_deg}")
    try:
        config = TrainConfig(**{k: getattr(args, k) for k in asdict(defaults) if k != "progress"})
    except TrainConfigError as exc:
        parser.error(f"--{exc.setting.replace('_', '-')} {exc.requirement}")
    try:
        prepare_file(args.out, "--out")   # before the training, not after it
        meta = train_dcnn(args.data, args.out, args.window, args.hop, args.kind, args.context, config,
                          args.command_dropout, command="train " + " ".join(sys.argv[1:] if argv is None else argv),
                          misfit_scaling=args.misfit_scaling, torque_lead=args.torque_lead,
                          restart_jump_deg=args.restart_jump_deg, gain_vs_offset=args.gain_vs_offset)
    except (DatasetError, FloatingPointError, ValueError) as exc:   # OutputPathError is a ValueError
        print(f"train: {exc}", file=sys.stderr)
        return 2
    test = meta["metrics"]["test"]
    print(f"wrote {args.out} ({meta['model_id']}) after {meta['training']['epochs_run']} epochs, "
          f"{meta['training']['seconds']:.0f} s")
    if test:
        print(per_class_table(test))
    return 0


if __name__ == "__main__":
    sys.exit(main())
