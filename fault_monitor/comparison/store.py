"""Window sets built once per (protocol, N1, input) and kept on disk, with the calibrations.

Building the residual input's windows runs the residual front end over every episode (about
half a second per 8 s episode on this machine): the 800 generalization episodes take minutes.
So every WindowSet is written to the cache the first time it is built (its per-episode signals
as one .npy shared by every window set with the same signals, its per-window arrays as .npz)
and read back by later stages and processes. The context flag changes only how a batch is cut
(model_input stage 2), so (d) and (e), (b) and (c) share one window set.

The calibrations are train's own (train.input_spec: the model residual's noise;
train.calibrate_observability: the healthy arm's floors), cached as JSON per protocol and N1.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fault_monitor.comparison.settings import (INPUTS, NEW_INPUT, PAPER_SPLIT_SEED, PROTOCOL_HOP, QUICK_EPISODES,
                                               Settings)
from fault_monitor.dataset import Dataset
from fault_monitor.model_input import InputSpec
from fault_monitor.observability import ObservabilityConfig
from fault_monitor.residuals import ResidualConfig
from fault_monitor.train import calibrate_observability, input_spec
from fault_monitor.windows import WindowSet, assign_visibility, build_windows

ARRAYS = ("stream", "start", "truth", "label", "hidden", "commands", "episode", "joint", "split", "fault_age", "sizes")
KEPT_IN_MEMORY = 3


def digest(value: object) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:12]


class WindowStore:
    """WindowSets and calibrations of one Settings; a few kept in memory, all on disk."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.root = settings.cache
        self._sets: dict[str, WindowSet] = {}
        self._signals: dict[str, np.ndarray] = {}    # by file name: window sets of several N1 share one array
        self._datasets: dict[str, Dataset] = {}

    # -- datasets and calibrations -----------------------------------------------------
    def dataset(self, protocol: str) -> Dataset:
        if protocol not in self._datasets:
            path = self.settings.data(protocol)
            if not (path / "dataset.json").is_file():
                args = "--protocol paper" if protocol == "paper" else \
                    "--protocol generalization --episodes 800 --mismatch 0.1"
                raise SystemExit(f"{path}: no dataset; make it with "
                                 f"`.venv/bin/generate_dataset {args} --seed 1 --out {path}`")
            dataset = Dataset(path)
            if dataset.protocol != protocol:
                raise SystemExit(f"{path}: a {dataset.protocol} dataset, expected {protocol}")
            expected = dataset.header.get("num_episodes")
            if expected is not None and len(dataset) != int(expected):
                raise SystemExit(f"{path}: {len(dataset)} of its {expected} episodes are written: incomplete "
                                 "(still being generated?); nothing is built from a partial dataset")
            self._datasets[protocol] = dataset
        return self._datasets[protocol]

    def available(self, protocol: str) -> bool:
        """Return whether the protocol's dataset exists and is complete."""
        try:
            self.dataset(protocol)
        except SystemExit:
            return False
        return True

    def identity(self, protocol: str) -> dict:
        """Return what the cached figures depend on in the data."""
        d = self.dataset(protocol)
        return {"path": str(d.root.resolve()), "seed": d.seed, "episodes": len(d),
                "code_version": d.header.get("code_version"), "mismatch": d.header.get("mismatch"),
                "subset": self.episodes(protocol) is not None}

    def episodes(self, protocol: str) -> list[int] | None:
        if self.settings.quick and protocol == "generalization":
            return [r.episode_id for r in self.dataset(protocol).records[:QUICK_EPISODES]]
        return None

    def spec(self, protocol: str, variant: str) -> InputSpec:
        """Return the input of a variant, calibrated on this protocol's healthy training episodes (residual)."""
        v = INPUTS[variant]
        if v.kind != "residual":
            return input_spec(self.dataset(protocol), v.kind, v.context)
        restart = self.settings.restart_jump_deg
        # Without a restart the file keeps its name from before the setting: the cached tables still match.
        tag = digest(self.identity(protocol)) + (f"_restart{restart:g}" if restart else "")
        path = self.root / "calibration" / f"{protocol}_residual_{tag}.json"
        if path.is_file():
            residual = ResidualConfig.from_dict(json.loads(path.read_text()))
        else:
            residual = input_spec(self.dataset(protocol), "residual", True, restart_jump_deg=restart).residual
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(residual.to_dict(), indent=1) + "\n")
        joints = len(self.dataset(protocol).header.get("joint_names", ())) or 6
        return InputSpec(kind="residual", context=v.context, joints=joints, residual=residual)

    def observability(self, protocol: str, window: int) -> ObservabilityConfig:
        spec = self.spec(protocol, NEW_INPUT)
        key = digest([self.identity(protocol), spec.to_dict(), window])
        path = self.root / "calibration" / f"{protocol}_observability_N{window}_{key}.json"
        if path.is_file():
            return ObservabilityConfig.from_dict(json.loads(path.read_text()))
        config = calibrate_observability(self.dataset(protocol), spec, window)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(config.to_dict(), indent=1) + "\n")
        return config

    # -- window sets --------------------------------------------------------------------
    def key(self, protocol: str, window: int, variant: str) -> dict:
        spec = replace(self.spec(protocol, variant), context=True)
        residual = spec.kind == "residual"
        return {"data": self.identity(protocol), "window": window, "hop": PROTOCOL_HOP[protocol],
                "spec": spec.to_dict(), "split_seed": PAPER_SPLIT_SEED,
                "command_dropout": self.settings.command_dropout(variant),
                "observability": self.observability(protocol, window).to_dict() if residual else None}

    def get(self, protocol: str, window: int, variant: str) -> WindowSet:
        """Return the windows of (protocol, N1, input), from memory, disk, or built (and written)."""
        key = self.key(protocol, window, variant)
        name = f"{protocol}_N{window}_{key['spec']['kind']}_{digest(key)}"
        if name not in self._sets:
            while len(self._sets) >= KEPT_IN_MEMORY:
                self._sets.pop(next(iter(self._sets)))
            self._sets[name] = self._load(name) or self._build(name, key, protocol, window, variant)
        return replace(self._sets[name], spec=self.spec(protocol, variant))

    def _signals_path(self, key: dict, shape: tuple[int, ...]) -> Path:
        """One file per (data, per-joint signals, shape): window sets of other N1 reuse it."""
        signal_key = {k: key[k] for k in ("data", "spec")}
        return self.root / "signals" / f"{key['spec']['kind']}_{digest(signal_key)}_{'x'.join(map(str, shape))}.npy"

    def _build(self, name: str, key: dict, protocol: str, window: int, variant: str) -> WindowSet:
        started = time.perf_counter()
        residual = INPUTS[variant].kind == "residual"
        observability = self.observability(protocol, window) if residual else ObservabilityConfig()
        ws = build_windows(self.dataset(protocol), window, PROTOCOL_HOP[protocol], self.spec(protocol, variant),
                           split_seed=PAPER_SPLIT_SEED, episodes=self.episodes(protocol),
                           command_dropout=key["command_dropout"], observability=observability,
                           workers=self.settings.workers)
        ws.info["dataset"] = key["data"]
        directory = self.root / "windows" / name
        directory.mkdir(parents=True, exist_ok=True)
        signals = self._signals_path(key, ws.signals.shape)
        if not signals.is_file():
            signals.parent.mkdir(parents=True, exist_ok=True)
            np.save(signals.with_suffix(".part.npy"), ws.signals)
            signals.with_suffix(".part.npy").rename(signals)
        ws.signals = self._signals.setdefault(signals.name, ws.signals)
        np.savez(directory / "index.npz", **{a: getattr(ws, a) for a in ARRAYS})
        meta = {"key": key, "window": window, "signals": signals.name, "info": ws.info}
        (directory / "meta.json").write_text(json.dumps(meta, indent=1, default=str) + "\n")
        print(f"  windows {name}: {len(ws)} (train {int((ws.split == 0).sum())}, val {int((ws.split == 1).sum())}, "
              f"test {int((ws.split == 2).sum())}) built in {time.perf_counter() - started:.0f} s", flush=True)
        return ws

    def _load(self, name: str) -> WindowSet | None:
        directory = self.root / "windows" / name
        if not (directory / "meta.json").is_file():
            return None
        meta = json.loads((directory / "meta.json").read_text())
        if meta["signals"] not in self._signals:
            self._signals[meta["signals"]] = np.load(self.root / "signals" / meta["signals"])
        signals = self._signals[meta["signals"]]
        with np.load(directory / "index.npz") as z:
            arrays = {a: z[a] for a in ARRAYS}
        return WindowSet(signals=signals, window=int(meta["window"]), info=meta["info"], **arrays)

    def evaluation_hidden(self, protocol: str, windows: WindowSet) -> np.ndarray:
        """Hidden modes of any input's windows, from the residual front end at the same samples.

        The Eq. 12 inputs carry no observability of their own; their windows are scored against
        what the physics shows in exactly their samples (the residual signals of the same
        episodes), so their observable figures compare with the residual input's.
        """
        if windows.spec.kind == "residual":
            return windows.hidden
        residual = self.get(protocol, windows.window, NEW_INPUT)
        if residual.signals.shape[0] != windows.signals.shape[0] or not _same_episodes(residual, windows):
            raise RuntimeError(f"{protocol}: the residual and the {windows.spec.kind} windows index different episodes")
        twin = replace(windows, signals=residual.signals, spec=residual.spec, label=windows.truth.copy(),
                       hidden=np.zeros_like(windows.hidden))
        assign_visibility(twin, self.observability(protocol, windows.window))
        return twin.hidden


def _same_episodes(a: WindowSet, b: WindowSet) -> bool:
    """Every stream row holds the same episode in both window sets."""
    rows_a = dict(zip(a.stream.tolist(), a.episode.tolist()))
    rows_b = dict(zip(b.stream.tolist(), b.episode.tolist()))
    return all(rows_a.get(s, e) == e for s, e in rows_b.items())
