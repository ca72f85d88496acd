"""From fused streams of all joints to the classifier's input for one target joint.

Two layouts, recorded in the model's metadata (`context`):
- per joint (context = False): the target joint's C fused channels alone, as the seed paper;
- context (context = True): every joint's C channels, rotated so the target comes first
  and the others follow in robot order, plus J one-hot channels naming the target. In a
  closed loop a fault on one joint disturbs its neighbours through the inertia matrix
  (a healthy joint next to a faulty actuator shows a smaller copy of its tracking error);
  seeing all joints lets the classifier tell the source from the bystanders.
Training windows, the online pipeline and replay all call `classifier_input`.
"""

from __future__ import annotations

import numpy as np


def input_channels(fused_channels: int, joints: int, context: bool) -> int:
    return joints * fused_channels + joints if context else fused_channels


def classifier_input(fused: np.ndarray, target: np.ndarray, context: bool) -> np.ndarray:
    """fused (B, J, C, T) streams of all joints, target (B,) joint index -> (B, C_in, T) float32."""
    batch, joints, channels, length = fused.shape
    target = np.asarray(target, dtype=np.int64)
    if not context:
        return np.ascontiguousarray(fused[np.arange(batch), target], dtype=np.float32)
    order = (target[:, None] + np.arange(joints)[None, :]) % joints                  # (B, J)
    rotated = np.take_along_axis(fused, order[:, :, None, None], axis=1)             # (B, J, C, T)
    out = np.zeros((batch, joints * channels + joints, length), dtype=np.float32)
    out[:, : joints * channels] = rotated.reshape(batch, joints * channels, length)
    out[np.arange(batch), joints * channels + target] = 1.0
    return out
