"""On-disk datasets of simulated episodes: one compressed .npz per episode plus an index.

Layout of a dataset directory:
  dataset.json       protocol, seed, joint names, label set, streams, code version
  episodes.jsonl     one line per episode: its EpisodeSpec (every parameter) and file name
  episodes/NNNNNN.npz  float32 arrays (T, 6) of every stream in sim_joint.simulator.STREAMS
                     and int8 `label` (T, 6): the per-sample, per-joint class_id (1..10)
Writers append episode by episode, so generating a large dataset holds one episode in
memory per worker; readers load episodes lazily.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fault_monitor.labels import label_set_signature

FORMAT = "fault_monitor.dataset/1"
SAMPLE_RATE_HZ = 1000


class DatasetError(ValueError):
    pass


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode's index entry: its parameters (the EpisodeSpec as a dict) and file."""

    spec: dict
    file: str

    @property
    def episode_id(self) -> int:
        return int(self.spec["episode_id"])

    @property
    def split(self) -> str | None:
        return self.spec.get("split")

    @property
    def window_joints(self) -> tuple[int, ...]:
        return tuple(self.spec["window_joints"])


def write_header(root: Path, protocol: str, seed: int, joint_names: tuple[str, ...], streams: tuple[str, ...],
                 extra: dict | None = None) -> None:
    from fault_monitor.version import code_version

    root.mkdir(parents=True, exist_ok=True)
    (root / "episodes").mkdir(exist_ok=True)
    header = {"format": FORMAT, "protocol": protocol, "seed": seed, "sample_rate_hz": SAMPLE_RATE_HZ,
              "joint_names": list(joint_names), "labels": label_set_signature(), "streams": list(streams),
              "code_version": code_version()} | (extra or {})
    (root / "dataset.json").write_text(json.dumps(header, indent=2) + "\n")
    (root / "episodes.jsonl").write_text("")


def write_episode(root: Path, spec: dict, arrays: dict[str, np.ndarray]) -> EpisodeRecord:
    """Write one episode's arrays (float streams stored as float32, `label` as int8)."""
    name = f"episodes/{int(spec['episode_id']):06d}.npz"
    stored = {k: (v.astype(np.int8) if k == "label" else v if k == "calibration" else v.astype(np.float32))
              for k, v in arrays.items()}
    np.savez_compressed(root / name, **stored)
    return EpisodeRecord(spec=spec, file=name)


def append_index(root: Path, record: EpisodeRecord) -> None:
    with open(root / "episodes.jsonl", "a") as f:
        f.write(json.dumps({"file": record.file, "spec": record.spec}) + "\n")


class Dataset:
    """A dataset directory opened for reading."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        header_path = self.root / "dataset.json"
        if not header_path.is_file():
            raise DatasetError(f"{self.root}: not a dataset (no dataset.json); make one with generate_dataset")
        try:
            self.header = json.loads(header_path.read_text())
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{header_path}: unreadable JSON ({exc})") from None
        if self.header.get("format") != FORMAT:
            raise DatasetError(f"{header_path}: format {self.header.get('format')!r}, expected {FORMAT!r}")
        if self.header.get("labels") != label_set_signature():
            raise DatasetError(f"{header_path}: made with another label set {self.header.get('labels')}")
        self.records: list[EpisodeRecord] = []
        for n, line in enumerate((self.root / "episodes.jsonl").read_text().splitlines(), 1):
            if line.strip():
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    raise DatasetError(f"{self.root / 'episodes.jsonl'}:{n}: unreadable line") from None
                self.records.append(EpisodeRecord(spec=entry["spec"], file=entry["file"]))
        self.records.sort(key=lambda r: r.episode_id)

    @property
    def protocol(self) -> str:
        return self.header["protocol"]

    @property
    def seed(self) -> int:
        return int(self.header["seed"])

    @property
    def torque_lead(self) -> int | None:
        """The residual pairing its calibrations were identified with (residuals.py; 0 before the option), or None."""
        calibration = self.header.get("calibration")
        if not calibration:
            return None
        from fault_monitor.residuals import is_torque_lead   # here: reading a dataset needs no Pinocchio

        lead = calibration.get("torque_lead", 0)
        if not is_torque_lead(lead):
            raise DatasetError(f"{self.root / 'dataset.json'}: calibration torque_lead must be 0 or 1, got {lead!r}")
        return lead

    def __len__(self) -> int:
        return len(self.records)

    def load(self, record: EpisodeRecord) -> dict[str, np.ndarray]:
        with np.load(self.root / record.file) as z:
            return {k: z[k] for k in z.files}

    def load_labels(self, record: EpisodeRecord) -> np.ndarray:
        """Only the (T, J) per-sample class ids of an episode."""
        with np.load(self.root / record.file) as z:
            return z["label"]

    def episodes(self) -> Iterator[tuple[EpisodeRecord, dict[str, np.ndarray]]]:
        for record in self.records:
            yield record, self.load(record)
