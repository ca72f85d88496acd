"""The classifier stage: every complete window of every due hop in one batched forward pass.

For each hop boundary b the window is samples [b - N1 + 1, b]. It is complete when every
monitored joint's /joint_states samples (and, for the residual input, the residual
outputs) are present in all of it: the residual input reads every joint. The window has a
command stream when /joint_commands covers it too (position and commanded torque, every
joint); without, the residual input is classified sensor-side only (its command channels
blank, the model trained for it), and the seed paper's Eq. 12 inputs, which need the
reference, are not classified at all. The windows' signals come from
`InputSpec.signals`, their classifier input from `InputSpec.classifier_input`, the
functions training used; each window's hidden modes from observability.py.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from fault_monitor.model_io import LoadedModel, probabilities
from fault_monitor.model_input import InputSpec
from fault_monitor.observability import HIDDEN_MODES, hidden_modes
from fault_monitor.pipeline.features import FeatureStage
from fault_monitor.pipeline.streams import StreamBuffer
from fault_monitor.residuals import RESIDUAL_FIELDS

BATCH = 512
TIMINGS_KEPT = 2000


@dataclass
class HopWindows:
    """What the classifier made of one hop boundary, per joint (None: window incomplete)."""

    boundary: int
    probabilities: list[np.ndarray | None]
    hidden: list[np.ndarray | None]
    commands: bool                      # the window had the command stream
    classified: bool                    # any joint was classified


class ClassifierStage:
    def __init__(self, model: LoadedModel, spec: InputSpec) -> None:
        self.model = model
        self.spec = spec
        self.window = model.window
        self.offsets = np.arange(-self.window + 1, 1)
        self.inference_ms: deque[float] = deque(maxlen=TIMINGS_KEPT)
        self.windows_classified = 0
        self.windows_incomplete = 0
        self.windows_sensor_only = 0

    def classify(self, boundaries: list[int], states: StreamBuffer, commands: StreamBuffer,
                 features: FeatureStage, clock_ns) -> list[HopWindows]:
        joints = self.spec.joints
        index = np.asarray(boundaries, dtype=np.int64)[:, None] + self.offsets[None, :]         # (B, N1)
        complete = states.present(index).all(axis=(1, 2)) & features.valid(index).all(axis=1)  # (B,)
        with_commands = commands.present(index).all(axis=(1, 2))
        with_commands &= np.isfinite(commands.gather("effort", index)).all(axis=(1, 2))
        if self.spec.kind != "residual":
            complete &= with_commands
        due = np.flatnonzero(complete)
        self.windows_incomplete += int((~complete).sum()) * joints
        results = [HopWindows(int(b), [None] * joints, [None] * joints, bool(with_commands[i]), False)
                   for i, b in enumerate(boundaries)]
        if not due.size:
            return results
        signals = self.spec.signals(self._streams(index[due], states, commands, features))          # (D, J, C, N1)
        target = np.tile(np.arange(joints), due.size)
        rows = np.repeat(np.arange(due.size), joints)
        flags = with_commands[due][rows]
        x = self.spec.classifier_input(signals[rows], target, flags)
        start = clock_ns()
        logits = np.concatenate([self.model.logits(x[s: s + BATCH]) for s in range(0, len(x), BATCH)])
        self.inference_ms.append((clock_ns() - start) / 1e6)
        p = probabilities(logits, self.model.log_prior)
        hidden = (hidden_modes(signals[rows, target], target, flags, self.model.observability)
                  if self.spec.kind == "residual" else np.zeros((len(x), len(HIDDEN_MODES)), dtype=bool))
        self.windows_classified += len(x)
        self.windows_sensor_only += int((~flags).sum())
        for k, (d, j) in enumerate(zip(rows, target)):
            hop = results[due[d]]
            hop.probabilities[j], hop.hidden[j], hop.classified = p[k], hidden[k], True
        return results

    def _streams(self, index: np.ndarray, states: StreamBuffer, commands: StreamBuffer,
                 features: FeatureStage) -> dict[str, np.ndarray]:
        """(D, J, N1) arrays of every stream the input reads, for windows at sample indices (D, N1)."""
        def joint_first(a: np.ndarray) -> np.ndarray:
            return a.transpose(0, 2, 1)

        out = {"q_sensor": joint_first(states.gather("position", index)),
               "v_sensor": joint_first(states.gather("velocity", index)),
               "tau_meas": joint_first(states.gather("effort", index)),
               "q_ref": joint_first(commands.gather("position", index)),
               "tau_cmd": joint_first(commands.gather("effort", index))}
        if self.spec.kind == "residual":
            out |= {name: joint_first(features.gather(name, index)) for name in RESIDUAL_FIELDS}
            for name in ("q_ref", "tau_cmd"):  # blanked by classifier_input when absent; keep them finite
                out[name] = np.nan_to_num(out[name], nan=0.0)
        return out

    def inference_percentiles(self) -> tuple[float, float]:
        from fault_monitor.stats import percentile

        recent = list(self.inference_ms)
        return percentile(recent, 50), percentile(recent, 99)


def wall_clock_ns() -> int:
    return time.perf_counter_ns()
