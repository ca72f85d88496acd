"""The two data protocols: which episodes to simulate and how they are split.

paper           The seed's protocol: 8 s per condition at 1 kHz on the default sinusoid,
                no payload, nominal noise, the fault active from t = 0 at the fixed
                severity of the paper table. One condition = one label on one joint:
                10 labels x 6 joints = 60 episodes. Windows (h = 29) come from the
                faulted joint only and are split 70/20/10 AT RANDOM, as the seed did:
                overlapping windows land on both sides of the split, which leaks.
generalization  Randomised trajectories (amplitude, frequency, phase, offset), payload
                0-3 kg, noise x0.5-2, random label, joint, severity and onset time.
                Windows come from every joint. The split is by EPISODE (70/15/15,
                stratified by label), so no test window overlaps a training window.
                Optionally with plant-versus-model mismatch (sim_joint/mismatch.py):
                `mismatch_max` m draws each episode's magnitude uniform in [0, m];
                `mismatch_fixed` gives every episode the same magnitude (benches). The
                magnitude is drawn from its own random stream, so the rest of every
                episode (trajectory, payload, fault, seed, split) is the same with and
                without it; its perturbation is seeded by the episode's seed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fault_monitor.labels import HEALTHY, LABELS, get_label
from sim_joint.faults import HEALTHY_JOINT, JointFault, nominal_fault, sample_fault
from sim_joint.mismatch import MAX_MISMATCH, ModelMismatch
from sim_joint.robot import ACCELERATION_LIMIT, HOME, NUM_JOINTS, load_robot
from sim_joint.simulator import NoiseConfig, ScheduledFault, SimConfig
from sim_joint.trajectory import SineTrajectory

PROTOCOLS = ("paper", "generalization")
PAPER_DURATION_S = 8.0
PAPER_HOP = 29
PAPER_SPLIT = (0.7, 0.2, 0.1)
GENERALIZATION_DURATION_S = 8.0
GENERALIZATION_ONSET_S = (1.5, 4.0)
GENERALIZATION_SPLIT = (0.7, 0.15, 0.15)
SPLITS = ("train", "val", "test")
_MISMATCH_STREAM = 0x6D6D  # the magnitudes' own random stream (module doc)

_TORQUE_LIMIT = load_robot().torque_limit
_VELOCITY_LIMIT = load_robot().velocity_limit


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything needed to reproduce one simulated episode, and what it is for."""

    episode_id: int
    protocol: str
    seed: int
    duration_s: float
    trajectory: SineTrajectory
    payload_kg: float
    noise_scale: float
    label: str                 # "F1".."F10": the fault injected (F10: none)
    fault_joint: int           # joint the fault is on (-1: none)
    fault: JointFault
    onset_s: float
    window_joints: tuple[int, ...]  # joints whose windows the dataset uses
    split: str | None          # train/val/test, or None when windows are split (paper)
    # Relative plant-versus-model mismatch (0: the plant is the nominal model). payload_kg is
    # then the payload ESTIMATE the controller and the monitor are told; the plant's true
    # payload and inertias differ, seeded by `seed` (sim_joint/mismatch.py).
    mismatch: float = 0.0

    def sim_config(self) -> SimConfig:
        return SimConfig(trajectory=self.trajectory, payload_kg=self.payload_kg,
                         noise=NoiseConfig(scale=self.noise_scale), seed=self.seed,
                         mismatch=ModelMismatch(self.mismatch, self.seed))

    def schedule(self) -> list[ScheduledFault]:
        if self.fault_joint < 0:
            return []
        return [ScheduledFault(self.onset_s, self.fault_joint, self.fault)]

    @property
    def num_samples(self) -> int:
        return int(round(self.duration_s * 1000))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["window_joints"] = list(self.window_joints)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EpisodeSpec":
        d = dict(d)
        d["trajectory"] = SineTrajectory(**{k: tuple(v) for k, v in d["trajectory"].items()})
        d["fault"] = JointFault(**d["fault"])
        d["window_joints"] = tuple(d["window_joints"])
        return cls(**d)


def _episode_seed(dataset_seed: int, episode_id: int) -> int:
    return int(np.random.SeedSequence([dataset_seed, episode_id]).generate_state(1)[0])


def paper_episodes(seed: int) -> list[EpisodeSpec]:
    """10 labels x 6 joints, 8 s each, fault from t = 0 (see module doc)."""
    specs = []
    for label in LABELS:
        for joint in range(NUM_JOINTS):
            eid = len(specs)
            faulty = label is not HEALTHY
            specs.append(EpisodeSpec(
                episode_id=eid, protocol="paper", seed=_episode_seed(seed, eid),
                duration_s=PAPER_DURATION_S, trajectory=SineTrajectory(), payload_kg=0.0, noise_scale=1.0,
                label=label.code, fault_joint=joint if faulty else -1,
                fault=nominal_fault(label, float(_TORQUE_LIMIT[joint])) if faulty else HEALTHY_JOINT,
                onset_s=0.0, window_joints=(joint,), split=None))
    return specs


def random_trajectory(rng: np.random.Generator) -> SineTrajectory:
    """Random sinusoid per joint within 80 % of the velocity and acceleration limits."""
    amplitude = rng.uniform(0.1, 0.5, NUM_JOINTS)
    frequency = rng.uniform(0.15, 0.6, NUM_JOINTS)
    w = 2 * np.pi * frequency
    amplitude = np.minimum(amplitude, 0.8 * _VELOCITY_LIMIT / w)
    amplitude = np.minimum(amplitude, 0.8 * ACCELERATION_LIMIT / w ** 2)
    offset = HOME + rng.uniform(-0.3, 0.3, NUM_JOINTS)
    phase = rng.uniform(0, 2 * np.pi, NUM_JOINTS)
    return SineTrajectory(tuple(map(float, amplitude)), tuple(map(float, frequency)),
                          tuple(map(float, phase)), tuple(map(float, offset)))


def _stratified_splits(labels: list[str], fractions: tuple[float, ...], rng: np.random.Generator) -> list[str]:
    """Split episodes per label; with >= 3 episodes of a label, val and test get at least one."""
    out = [""] * len(labels)
    for code in sorted(set(labels)):
        idx = [i for i, c in enumerate(labels) if c == code]
        rng.shuffle(idx)
        n = len(idx)
        n_val = max(1, round(fractions[1] * n)) if n >= 3 else 0
        n_test = max(1, round(fractions[2] * n)) if n >= 3 else 0
        n_train = n - n_val - n_test
        for rank, i in enumerate(idx):
            out[i] = "train" if rank < n_train else "val" if rank < n_train + n_val else "test"
    return out


def _mismatch_magnitudes(seed: int, num_episodes: int, mismatch_max: float,
                         mismatch_fixed: float | None) -> list[float]:
    """Per episode: uniform in [0, mismatch_max], or mismatch_fixed for all (see module doc)."""
    if mismatch_fixed is not None and mismatch_max:
        raise ValueError("give mismatch_max (drawn per episode) or mismatch_fixed, not both")
    for name, value in (("mismatch_max", mismatch_max), ("mismatch_fixed", mismatch_fixed)):
        if value is not None and not (math.isfinite(value) and 0.0 <= value <= MAX_MISMATCH):
            raise ValueError(f"{name} must lie in [0, {MAX_MISMATCH}], got {value}")
    if mismatch_fixed is not None:
        return [float(mismatch_fixed)] * num_episodes
    if not mismatch_max:
        return [0.0] * num_episodes
    rng = np.random.default_rng([seed, _MISMATCH_STREAM])
    return [float(x) for x in rng.uniform(0.0, mismatch_max, num_episodes)]


def generalization_episodes(seed: int, num_episodes: int, mismatch_max: float = 0.0,
                            mismatch_fixed: float | None = None) -> list[EpisodeSpec]:
    """Draw num_episodes random episodes, labels balanced F1..F10, split by episode.

    Optionally with plant-versus-model mismatch (module doc).
    """
    if num_episodes < 1:
        raise ValueError("num_episodes must be >= 1")
    mismatches = _mismatch_magnitudes(seed, num_episodes, mismatch_max, mismatch_fixed)
    rng = np.random.default_rng(seed)
    labels = [LABELS[i % len(LABELS)].code for i in range(num_episodes)]
    rng.shuffle(labels)
    splits = _stratified_splits(labels, GENERALIZATION_SPLIT, rng)
    specs = []
    for eid, (code, split) in enumerate(zip(labels, splits)):
        label = get_label(code)
        joint = int(rng.integers(NUM_JOINTS)) if label is not HEALTHY else -1
        fault = sample_fault(label, float(_TORQUE_LIMIT[joint]), rng) if joint >= 0 else HEALTHY_JOINT
        specs.append(EpisodeSpec(
            episode_id=eid, protocol="generalization", seed=_episode_seed(seed, eid),
            duration_s=GENERALIZATION_DURATION_S, trajectory=random_trajectory(rng),
            payload_kg=float(rng.uniform(0.0, 3.0)), noise_scale=float(rng.uniform(0.5, 2.0)),
            label=code, fault_joint=joint, fault=fault,
            onset_s=float(np.round(rng.uniform(*GENERALIZATION_ONSET_S), 3)),
            window_joints=tuple(range(NUM_JOINTS)), split=split, mismatch=mismatches[eid]))
    return specs


def episodes_for(protocol: str, seed: int, num_episodes: int | None = None, mismatch_max: float = 0.0,
                 mismatch_fixed: float | None = None) -> list[EpisodeSpec]:
    if protocol == "paper":
        if mismatch_max or mismatch_fixed is not None:
            raise ValueError("model mismatch is an option of the generalization protocol; the paper protocol has none")
        return paper_episodes(seed)
    if protocol == "generalization":
        return generalization_episodes(seed, num_episodes if num_episodes is not None else 400,
                                       mismatch_max, mismatch_fixed)
    raise ValueError(f"unknown protocol {protocol!r}; expected one of {PROTOCOLS}")


def paper_windows_per_condition(window: int, hop: int = PAPER_HOP) -> int:
    """Windows of one paper condition: 6 joints x (floor((8000 - N1) / h) + 1)."""
    n = int(PAPER_DURATION_S * 1000)
    return NUM_JOINTS * (math.floor((n - window) / hop) + 1)
