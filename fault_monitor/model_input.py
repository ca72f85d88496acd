"""What the classifier sees: per-joint signals from the streams, and one target joint's input.

Two stages, used by dataset windows, training, the monitor and replay alike:
1. `InputSpec.signals` turns a stretch of raw streams (and the residual front end's outputs)
   into per-joint signal channels (..., J, C, T);
2. `InputSpec.classifier_input` turns those signals into the input of ONE target joint's
   window, (B, C_in, T).

Input kinds, recorded in the model's metadata ("input"):
- "residual" (shipped): per joint the actuator residual r_a = tau_meas - tau_cmd, the
  commanded torque, dSensor = y - q_ref, the position jump, the model residual r_m and the
  sensor-fault estimates with their standard errors (residuals.py). With context, the target
  joint's own channels come first, then every joint's offset and gain estimates rotated so
  the target leads (a neighbour's sensor fault leaks into this joint's estimates through the
  coupling; seeing them all tells the source from the bystander), a one-hot of the target,
  and a flag saying whether /joint_commands was there. Without commands r_a, tau_cmd and
  dSensor are undefined: they are zero and the flag is 0 (the model is trained with such
  windows too, to give the sensor-side diagnosis alone). One more per-joint signal,
  `offset_gain_corr` (the correlation of the joint's offset and gain estimates), and `fit_age`
  (seconds of samples in the sensor fit since it last forgot its past) are there for
  observability.py and never enter the classifier: models before them keep their input.
- "fused" and "two_channel": Eq. 12 of the seed paper (fusion.py), kept for the comparison;
  with context, every joint's channels rotated and a one-hot, as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from collections.abc import Mapping

import numpy as np

from fault_monitor.fusion import Fusion, fuse
from fault_monitor.residuals import ResidualConfig

KINDS = ("residual", "fused", "two_channel")
# Per-joint signals of the residual input (stage 1), from the streams and residuals.py.
RESIDUAL_SIGNALS = ("r_a", "tau_cmd", "delta_sensor", "jump", "r_m", "offset_std", "gain_std", "offset_z", "gain_z",
                    "offset_single", "gain_single", "frozen", "offset_gain_corr", "fit_age")
# Read by observability.py only, never by the classifier (models before them keep their input).
OBSERVABILITY_SIGNALS = ("offset_gain_corr", "fit_age")
_SIGNAL_AT = {name: i for i, name in enumerate(RESIDUAL_SIGNALS)}
CLASSIFIER_SIGNALS = tuple(name for name in RESIDUAL_SIGNALS if name not in OBSERVABILITY_SIGNALS)
COMMAND_SIGNALS = ("r_a", "tau_cmd", "delta_sensor")       # undefined without /joint_commands
TARGET_SIGNALS = ("r_a", "tau_cmd", "delta_sensor", "jump", "r_m", "offset_std", "gain_std", "offset_z", "gain_z")
CONTEXT_SIGNALS = ("offset_single", "gain_single", "frozen")   # every joint's, rotated so the target leads
WINDOW_FEATURES = ("actuator_gain", "actuator_gain_z", "actuator_offset_z")   # per window, actuator_fit()
STREAMS_NEEDED = {"residual": ("q_sensor", "v_sensor", "tau_meas", "q_ref", "tau_cmd", "r_m", "jump", "offset",
                               "offset_std", "gain", "gain_std", "offset_single", "gain_single", "misfit",
                               "offset_gain_corr", "fit_age"),
                  "fused": ("q_sensor", "q_ref", "tau_meas"), "two_channel": ("q_sensor", "q_ref", "tau_meas")}


@dataclass(frozen=True)
class InputSpec:
    kind: str = "residual"
    context: bool = True
    joints: int = 6
    fusion: Fusion = field(default_factory=lambda: Fusion(mode="two_channel"))
    residual: ResidualConfig = field(default_factory=ResidualConfig)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"input kind {self.kind!r}; expected one of {KINDS}")
        if self.joints < 1:
            raise ValueError("input needs at least one joint")
        if self.kind != "residual" and self.fusion.mode != self.kind:
            raise ValueError(f"input kind {self.kind!r} with fusion mode {self.fusion.mode!r}")

    @property
    def signal_names(self) -> tuple[str, ...]:
        """Per-joint channels of `signals`."""
        if self.kind == "residual":
            return RESIDUAL_SIGNALS
        return ("fused",) if self.kind == "fused" else ("position_term", "torque_term")

    @property
    def channels(self) -> int:
        """Input channels of the classifier for one target joint."""
        j, c = self.joints, len(self.signal_names)
        if self.kind == "residual":
            own = len(TARGET_SIGNALS) if self.context else len(CLASSIFIER_SIGNALS)
            return own + (len(CONTEXT_SIGNALS) * j + j if self.context else 0) + len(WINDOW_FEATURES) + 1
        return j * c + j if self.context else c

    @property
    def indicator_channels(self) -> list[int]:
        """Input channels that are 0/1 indicators (frozen, one-hot, command flag): never normalised."""
        if self.kind != "residual":
            return list(range(self.channels - self.joints, self.channels)) if self.context else []
        if not self.context:
            return [CLASSIFIER_SIGNALS.index("frozen"), self.channels - 1]
        frozen = len(TARGET_SIGNALS) + CONTEXT_SIGNALS.index("frozen") * self.joints
        onehot = self.channels - 1 - self.joints
        return list(range(frozen, frozen + self.joints)) + list(range(onehot, onehot + self.joints)) + \
            [self.channels - 1]

    def to_dict(self) -> dict:
        return {"kind": self.kind, "context": self.context, "joints": self.joints, "fusion": self.fusion.to_dict(),
                "residual": self.residual.to_dict(), "channels": self.channels}

    @classmethod
    def from_dict(cls, d: Mapping) -> "InputSpec":
        return cls(kind=str(d["kind"]), context=bool(d["context"]), joints=int(d["joints"]),
                   fusion=Fusion.from_dict(d["fusion"]), residual=ResidualConfig.from_dict(d["residual"]))

    def select_fusion(self, order: list[int]) -> "InputSpec":
        """Return the same input for monitored joints taken from the model's joints in `order`."""
        return InputSpec(self.kind, self.context, len(order), self.fusion.select(order), self.residual)

    # -- stage 1 ------------------------------------------------------------------------
    def signals(self, streams: Mapping[str, np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
        """Return the per-joint signals as (..., J, C, T) float32, from streams given as (..., J, T) arrays."""
        if self.kind != "residual":
            return fuse(streams["q_sensor"], streams["q_ref"], streams["tau_meas"], self.fusion, out=out)
        shape = streams["q_sensor"].shape
        if out is None:
            out = np.empty(shape[:-1] + (len(RESIDUAL_SIGNALS), shape[-1]), dtype=np.float32)
        at = _SIGNAL_AT
        out[..., at["r_a"], :] = streams["tau_meas"] - streams["tau_cmd"]
        out[..., at["delta_sensor"], :] = streams["q_sensor"] - streams["q_ref"]
        for name in ("tau_cmd", "jump", "r_m", "offset_std", "gain_std", "offset_single", "gain_single",
                     "offset_gain_corr", "fit_age"):
            out[..., at[name], :] = streams[name]
        out[..., at["offset_z"], :] = streams["offset"] / (streams["offset_std"] * streams["misfit"])
        out[..., at["gain_z"], :] = streams["gain"] / (streams["gain_std"] * streams["misfit"])
        out[..., at["frozen"], :] = streams["v_sensor"] == 0.0   # a frozen encoder's velocity is exactly zero
        return out

    # -- stage 2 ------------------------------------------------------------------------
    def classifier_input(self, signals: np.ndarray, target: np.ndarray, commands: np.ndarray | bool = True
                         ) -> np.ndarray:
        """Map signals (B, J, C, T), target (B,) joint index, commands (B,) or scalar to (B, C_in, T) float32."""
        batch, joints, _, length = signals.shape
        target = np.asarray(target, dtype=np.int64)
        if self.kind != "residual":
            return _context_layout(signals, target) if self.context else np.ascontiguousarray(
                signals[np.arange(batch), target], dtype=np.float32)
        present = np.broadcast_to(np.asarray(commands, dtype=bool), (batch,))
        own = signals[np.arange(batch), target]                                  # (B, C, T)
        out = np.zeros((batch, self.channels, length), dtype=np.float32)
        names = TARGET_SIGNALS if self.context else CLASSIFIER_SIGNALS
        out[:, : len(names)] = own[:, [RESIDUAL_SIGNALS.index(n) for n in names]]
        at = len(names)
        if self.context:
            order = (target[:, None] + np.arange(joints)[None, :]) % joints
            context = np.array([RESIDUAL_SIGNALS.index(name) for name in CONTEXT_SIGNALS])
            # Plain indexing gathers whole rows of T samples; take_along_axis builds an index per
            # sample and cost the live monitor 2 ms a hop.
            rotated = signals[np.arange(batch)[:, None, None], order[:, :, None], context[None, None, :]]   # B, J, K, T
            for k in range(len(CONTEXT_SIGNALS)):
                out[:, at: at + joints] = rotated[:, :, k]
                at += joints
        fit = actuator_fit(own[:, RESIDUAL_SIGNALS.index("r_a")], own[:, RESIDUAL_SIGNALS.index("tau_cmd")])
        out[:, at: at + len(WINDOW_FEATURES)] = np.where(present[:, None], fit, 0.0)[:, :, None]
        at += len(WINDOW_FEATURES)
        if self.context:
            out[np.arange(batch), at + target] = 1.0
        for name in COMMAND_SIGNALS:  # undefined without the command stream
            out[~present, names.index(name)] = 0.0
        out[:, -1] = present[:, None]
        return out


def actuator_fit(r_a: np.ndarray, tau_cmd: np.ndarray) -> np.ndarray:
    """Per window, r_a ~ kappa tau_cmd + f by least squares: (B, 3) kappa, kappa / se, f / se.

    kappa = rho - 1 (0 healthy, -1 a limp actuator); the standard errors come from the fit's
    own residual, so a constant tau_cmd (gain and offset confounded) gives small z-scores.
    """
    r = r_a.astype(np.float64)
    tau = tau_cmd.astype(np.float64)
    n = r.shape[-1]
    tau_mean, r_mean = tau.mean(axis=-1), r.mean(axis=-1)
    dt, dr = tau - tau_mean[:, None], r - r_mean[:, None]
    var = np.maximum((dt * dt).mean(axis=-1), 1e-12)
    kappa = (dt * dr).mean(axis=-1) / var
    offset = r_mean - kappa * tau_mean
    sigma = np.sqrt(np.maximum(((dr - kappa[:, None] * dt) ** 2).mean(axis=-1), 1e-8))
    se_kappa = sigma / np.sqrt(n * var)
    se_offset = sigma * np.sqrt(1.0 / n + tau_mean ** 2 / (n * var))
    return np.stack([kappa, kappa / se_kappa, offset / se_offset], axis=1).clip(-1e4, 1e4).astype(np.float32)


def _context_layout(signals: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Eq. 12 kinds: every joint's channels, rotated so the target comes first, plus a one-hot."""
    batch, joints, channels, length = signals.shape
    order = (target[:, None] + np.arange(joints)[None, :]) % joints
    rotated = signals[np.arange(batch)[:, None], order]   # (B, J, C, T): whole rows, not an index per sample
    out = np.zeros((batch, joints * channels + joints, length), dtype=np.float32)
    out[:, : joints * channels] = rotated.reshape(batch, joints * channels, length)
    out[np.arange(batch), joints * channels + target] = 1.0
    return out


def spec_from_metadata(meta: Mapping) -> InputSpec:
    """Return the InputSpec of a model's metadata (models before the residual front end: fusion + context)."""
    if "input" in meta:
        return InputSpec.from_dict(meta["input"])
    fusion = Fusion.from_dict(meta["fusion"])
    joints = len(meta.get("joint_names") or fusion.a)
    return InputSpec(kind=fusion.mode, context=bool(meta.get("context", False)), joints=joints, fusion=fusion)
