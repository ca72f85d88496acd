"""Sliding windows over episodes: per-joint signals, labels, visibility and the protocol splits.

Each episode's streams go through the same stages as the monitor's: the residual front end
(residuals.py, with the episode's own robot model: the payload the controller was told)
and `InputSpec.signals` (model_input.py). `signals` holds every episode's per-joint
signals once; `WindowSet.batch` cuts the classifier input of a batch with
`InputSpec.classifier_input`, so nothing is copied until a batch is asked for.

A window of N1 samples ends at sample e; its truth is the target joint's label at e - 1. A
window that straddles a change of label is kept only if the final label covers at least
`min_label_fraction` of it (default 0.25). Every window also carries its hidden modes
(observability.py): `truth` is what was injected, `label` the canonical twin the classifier
is trained to say (F2 on shoulder_joint after its onset is F10: nothing shows it).
Training windows can drop the command stream (`command_dropout`): for those, r_a, tau_cmd
and dSensor are blanked, and their label keeps only the sensor side.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fault_monitor.dataset import Dataset, DatasetError, EpisodeRecord
from fault_monitor.identification import Calibration, calibrated
from fault_monitor.labels import HEALTHY
from fault_monitor.model_input import InputSpec
from fault_monitor.observability import HIDDEN_MODES, SIGNAL, ObservabilityConfig, canonical_labels, hidden_modes
from fault_monitor.residuals import RESIDUAL_FIELDS, WARM_UP_SAMPLES, ResidualFilter
from fault_monitor.robot_model import RobotParameters, build_robot_model
from fault_monitor.worker_pool import map_jobs

SPLIT_CODES = {"train": 0, "val": 1, "test": 2}
PAPER_SPLIT = (0.7, 0.2, 0.1)


@dataclass
class WindowSet:
    """Windows as indices into shared per-joint signals."""

    signals: np.ndarray          # (E, J, C, T) float32: every episode's per-joint signals
    stream: np.ndarray           # (N,) which episode row of `signals` each window is cut from
    start: np.ndarray            # (N,) first sample of each window
    truth: np.ndarray            # (N,) injected class index 0..9 (class_id - 1)
    label: np.ndarray            # (N,) canonical class index: the training target
    hidden: np.ndarray           # (N, len(HIDDEN_MODES)) bool: observability.HIDDEN_MODES of the window
    commands: np.ndarray         # (N,) bool: the command stream is part of the input
    episode: np.ndarray          # (N,) episode id
    joint: np.ndarray            # (N,) joint index
    split: np.ndarray            # (N,) 0 train, 1 val, 2 test
    fault_age: np.ndarray        # (N,) samples since the window's truth began, at its end (-1 healthy)
    sizes: np.ndarray            # (N, 3) the truth's |f_b| (rad), kappa = 1/lambda - 1, 1 - rho (0: none)
    window: int
    spec: InputSpec = field(default_factory=InputSpec)
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stream.shape[0])

    @property
    def channels(self) -> int:
        return self.spec.channels

    @property
    def context(self) -> bool:
        return self.spec.context

    def subset(self, pick: np.ndarray) -> "WindowSet":
        return WindowSet(self.signals, self.stream[pick], self.start[pick], self.truth[pick], self.label[pick],
                         self.hidden[pick], self.commands[pick], self.episode[pick], self.joint[pick],
                         self.split[pick], self.fault_age[pick], self.sizes[pick], self.window, self.spec,
                         dict(self.info))

    def of_split(self, name: str) -> "WindowSet":
        return self.subset(self.split == SPLIT_CODES[name])

    def batch(self, index: np.ndarray | slice | None = None) -> np.ndarray:
        """Materialise the classifier input of windows: (B, C_in, N1) float32."""
        pick = (lambda a: a) if index is None else (lambda a: a[index])  # noqa: E731
        stream, start, joint = pick(self.stream), pick(self.start), pick(self.joint).astype(np.int64)
        offsets = start[:, None] + np.arange(self.window)[None, :]
        signals = self.signals[stream[:, None], :, :, offsets].transpose(0, 2, 3, 1)  # (B, J, C, N1)
        return self.spec.classifier_input(signals, joint, pick(self.commands))

    def joint_signals(self, index: np.ndarray) -> np.ndarray:
        """(B, C, N1) per-joint signals of each window's own joint (observability, features)."""
        offsets = self.start[index][:, None] + np.arange(self.window)[None, :]
        return self.signals[self.stream[index][:, None], self.joint[index][:, None], :, offsets].transpose(0, 2, 1)


def window_starts(num_samples: int, window: int, hop: int, first: int = 0) -> np.ndarray:
    """Start indices of every complete window beginning at or after `first`."""
    if first + window > num_samples:
        return np.zeros(0, dtype=np.int64)
    return np.arange(first, num_samples - window + 1, hop, dtype=np.int64)


def _label_runs(labels: np.ndarray) -> np.ndarray:
    """For each sample, how many samples (itself included) its label has lasted."""
    change = np.flatnonzero(np.diff(labels) != 0) + 1
    starts = np.zeros(labels.shape[0], dtype=np.int64)
    starts[change] = change
    return np.arange(labels.shape[0]) - np.maximum.accumulate(starts) + 1


def episode_robot(record: EpisodeRecord, arrays: dict[str, np.ndarray], joint_names: tuple[str, ...]):
    """Return the episode's robot model as its monitor knows it.

    The payload the controller was told, and the arm's identified dynamics when the dataset
    carries them.
    """
    robot = build_robot_model(None, joint_names, RobotParameters(payload_kg=float(record.spec.get("payload_kg", 0.0))))
    if "calibration" in arrays:
        robot = calibrated(robot, Calibration.from_array(arrays["calibration"], joint_names,
                                                         f"episode {record.episode_id}"))
    return robot


def episode_signals(record: EpisodeRecord, arrays: dict[str, np.ndarray], spec: InputSpec,
                    joint_names: tuple[str, ...]) -> np.ndarray:
    """(J, C, T) per-joint signals of one episode, through the monitor's own stages."""
    streams = {name: arrays[name].T.astype(np.float64)
               for name in ("q_sensor", "v_sensor", "q_ref", "tau_meas", "tau_cmd")}
    if spec.kind == "residual":
        robot = episode_robot(record, arrays, joint_names)
        block = ResidualFilter(robot, spec.residual).process(arrays["q_sensor"], arrays["v_sensor"],
                                                             arrays["tau_meas"])
        streams |= {name: getattr(block, name).T for name in RESIDUAL_FIELDS}
    return spec.signals(streams)


def fault_sizes(spec: dict, joint: int) -> np.ndarray:
    """(3,) the injected fault's |f_b| (rad), kappa = 1/lambda - 1 and 1 - rho on `joint` (0: none)."""
    if int(spec.get("fault_joint", -1)) != joint:
        return np.zeros(3)
    fault = spec.get("fault", {})
    gain = float(fault.get("sensor_gain", 1.0))
    kappa = 1.0 / gain - 1.0 if 0.0 < gain < 1.0 else 0.0
    return np.array([abs(float(fault.get("sensor_offset", 0.0))), kappa, 1.0 - float(fault.get("actuator_gain", 1.0))])


def _episode_job(args) -> tuple[int, np.ndarray]:
    root, index, spec, joint_names = args
    dataset = Dataset(root)
    record = dataset.records[index]
    return index, episode_signals(record, dataset.load(record), spec, joint_names)


def _all_signals(dataset: Dataset, spec: InputSpec, wanted: list[int], workers: int) -> dict[int, np.ndarray]:
    names = tuple(dataset.header.get("joint_names", ()))
    jobs = [(dataset.root, i, spec, names) for i in wanted]
    return dict(map_jobs(_episode_job, jobs, workers if len(jobs) >= 4 else 1, ordered=False, chunksize=4))


def check_torque_lead(dataset: Dataset, spec: InputSpec) -> None:
    """Refuse residuals paired one way with calibrations identified the other way: a model error of its own."""
    lead = dataset.torque_lead
    if spec.kind == "residual" and lead is not None and lead != spec.residual.torque_lead:
        raise DatasetError(f"{dataset.root}: its calibrations were identified with torque_lead {lead}, the model's "
                           f"residuals pair with torque_lead {spec.residual.torque_lead} (residuals.py; "
                           "generate_dataset --torque-lead)")


def build_windows(dataset: Dataset, window: int, hop: int, spec: InputSpec, min_label_fraction: float = 0.25,
                  split_seed: int = 0, episodes: list[int] | None = None, command_dropout: float = 0.0,
                  observability: ObservabilityConfig = ObservabilityConfig(), workers: int = 2) -> WindowSet:
    """Every window of the dataset with its split, truth, visibility and training label.

    Generalization datasets carry a split per episode. Paper datasets are split per WINDOW
    at random (70/20/10, seeded by split_seed) exactly as the seed did. `command_dropout`
    is the fraction of TRAINING windows that see no command stream.
    """
    if window < 8 or hop < 1:
        raise ValueError(f"window {window} and hop {hop} must be >= 8 and >= 1")
    check_torque_lead(dataset, spec)
    wanted = [i for i, r in enumerate(dataset.records) if episodes is None or r.episode_id in set(episodes)]
    signals = _all_signals(dataset, spec, wanted, workers)
    first = WARM_UP_SAMPLES if spec.kind == "residual" else 0
    rows, cat = _cut_windows(dataset, signals, wanted, window, hop, first, min_label_fraction)
    n = cat["stream"].shape[0]
    ws = WindowSet(_stacked(rows), cat["stream"], cat["start"], cat["truth"], cat["truth"].copy(),
                   np.zeros((n, len(HIDDEN_MODES)), dtype=bool), np.ones(n, dtype=bool), cat["episode"], cat["joint"],
                   cat["split"], cat["age"], cat["sizes"], window, spec,
                   {"protocol": dataset.protocol, "hop": hop, "min_label_fraction": min_label_fraction})
    if dataset.protocol == "paper":
        _paper_split(ws, split_seed)
    else:
        ws.info["split"] = "by episode (dataset split)"
    if command_dropout > 0:
        rng = np.random.default_rng(split_seed + 7)
        ws.commands = ~((ws.split == SPLIT_CODES["train"]) & (rng.random(n) < command_dropout))
        ws.info["command_dropout"] = command_dropout
    assign_visibility(ws, observability)
    return ws


def _cut_windows(dataset: Dataset, signals: dict[int, np.ndarray], wanted: list[int], window: int, hop: int,
                 first: int, min_label_fraction: float) -> tuple[list[np.ndarray], dict[str, np.ndarray]]:
    """Cut the windows of the wanted episodes: their signals (one row each) and the per-window columns."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("stream", "start", "truth", "episode", "joint", "split",
                                                          "age", "sizes")}
    rows = []
    for index in wanted:
        record = dataset.records[index]
        labels = dataset.load_labels(record)
        begin = window_starts(labels.shape[0], window, hop, first)
        if begin.size == 0:
            continue
        end = begin + window - 1
        stream_id = len(rows)
        rows.append(signals[index])
        for j in record.window_joints:
            lab = labels[:, j].astype(np.int64)
            age = _label_runs(lab)
            keep = np.minimum(age[end], window) >= min_label_fraction * window
            k = int(keep.sum())
            parts["stream"].append(np.full(k, stream_id, dtype=np.int32))
            parts["start"].append(begin[keep].astype(np.int32))
            parts["truth"].append(lab[end[keep]] - 1)
            parts["episode"].append(np.full(k, record.episode_id, dtype=np.int32))
            parts["joint"].append(np.full(k, j, dtype=np.int8))
            parts["split"].append(np.full(k, SPLIT_CODES.get(record.split or "", -1), dtype=np.int8))
            fault = lab[end[keep]] != HEALTHY.class_id
            parts["age"].append(np.where(fault, age[end[keep]], -1).astype(np.int32))
            parts["sizes"].append(np.where(fault[:, None], fault_sizes(record.spec, j), 0.0).astype(np.float32))
    if not rows:
        raise ValueError(f"{dataset.root}: no complete window of {window} samples")
    return rows, {k: np.concatenate(v) for k, v in parts.items()}


def _stacked(rows: list[np.ndarray]) -> np.ndarray:
    """(E, J, C, T) float32: the episodes' signals, zero-padded to the longest."""
    length = max(s.shape[-1] for s in rows)
    stacked = np.zeros((len(rows), *rows[0].shape[:2], length), dtype=np.float32)
    for i, s in enumerate(rows):
        stacked[i, ..., : s.shape[-1]] = s
    return stacked


def _paper_split(ws: WindowSet, split_seed: int) -> None:
    rng = np.random.default_rng(split_seed)
    order = rng.permutation(len(ws))
    n_train = int(round(PAPER_SPLIT[0] * len(ws)))
    n_val = int(round(PAPER_SPLIT[1] * len(ws)))
    ws.split[order[:n_train]] = 0
    ws.split[order[n_train:n_train + n_val]] = 1
    ws.split[order[n_train + n_val:]] = 2
    ws.info["split"] = f"random over windows 70/20/10 (seed {split_seed})"


def assign_visibility(ws: WindowSet, config: ObservabilityConfig, chunk: int = 4096) -> None:
    """Hidden modes of every window (residual input) and the canonical training labels."""
    if ws.spec.kind != "residual":
        ws.label = ws.truth.copy()
        return
    for s in range(0, len(ws), chunk):
        idx = np.arange(s, min(s + chunk, len(ws)))
        ws.hidden[idx] = hidden_modes(ws.joint_signals(idx), ws.joint[idx], ws.commands[idx], config,
                                      ws.sizes[idx])
    ws.label = canonical_labels(ws.truth, ws.hidden)
    ws.info["observability"] = config.to_dict()


__all__ = ["SIGNAL", "SPLIT_CODES", "WindowSet", "build_windows", "episode_signals", "window_starts"]
