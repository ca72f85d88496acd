"""The classifier input's context layout, written out joint by joint.

Every joint's channels rotated so the target joint comes first (InputSpec.classifier_input gathers them
at once; this says what it must give).
"""

import numpy as np
import pytest

from fault_monitor.fusion import Fusion
from fault_monitor.model_input import CONTEXT_SIGNALS, RESIDUAL_SIGNALS, TARGET_SIGNALS, InputSpec

JOINTS = 6


def signals_for(spec: InputSpec, batch: int, length: int = 64) -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.standard_normal((batch, JOINTS, len(spec.signal_names), length)).astype(np.float32)


def test_residual_context_channels_are_each_joint_rotated_to_the_target():
    spec = InputSpec(kind="residual", context=True)
    signals = signals_for(spec, 9)
    target = np.array([0, 1, 2, 3, 4, 5, 5, 2, 0])
    x = spec.classifier_input(signals, target, np.ones(9, dtype=bool))
    for b, t in enumerate(target):
        at = len(TARGET_SIGNALS)
        for name in CONTEXT_SIGNALS:
            for i in range(JOINTS):
                expected = signals[b, (t + i) % JOINTS, RESIDUAL_SIGNALS.index(name)]
                assert np.array_equal(x[b, at + i], expected), (b, name, i)
            at += JOINTS


@pytest.mark.parametrize("kind", ["two_channel", "fused"])
def test_eq12_context_is_every_joint_rotated_to_the_target_then_a_one_hot(kind):
    spec = InputSpec(kind=kind, context=True, fusion=Fusion(mode=kind))
    signals = signals_for(spec, 7)
    target = np.array([3, 0, 5, 1, 1, 4, 2])
    x = spec.classifier_input(signals, target)
    channels = signals.shape[2]
    for b, t in enumerate(target):
        for i in range(JOINTS):
            assert np.array_equal(x[b, i * channels:(i + 1) * channels], signals[b, (t + i) % JOINTS])
        one_hot = x[b, JOINTS * channels:, 0]
        assert one_hot.tolist() == [1.0 if j == t else 0.0 for j in range(JOINTS)]
