"""Offline: simulated (T, J) arrays through MonitorPipeline as the bytes a robot would send.

Benches, the window sweep and tests feed the pipeline exactly as the node and replay do:
serialized sensor_msgs/JointState messages, /joint_states and /joint_commands interleaved
sample by sample. `encode_joint_states` builds the CDR bytes of many messages at once from
one template message (rclpy's serializer) with the stamps and doubles patched in.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from fault_monitor.bag.joint_states import parse_layout
from fault_monitor.pipeline.monitor import MonitorPipeline, PipelineOutput


def encode_joint_states(names: Sequence[str], stamps_ns: np.ndarray, position: np.ndarray,
                        velocity: np.ndarray | None, effort: np.ndarray | None) -> list[bytes]:
    """CDR bytes of JointState messages, one per row of the (N, J) arrays."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from fault_monitor.bag.cdr import normalize

    n, j = position.shape
    template = JointState()
    template.name = list(names)
    template.position = [0.0] * j
    template.velocity = [0.0] * j if velocity is not None else []
    template.effort = [0.0] * j if effort is not None else []
    raw = normalize("sensor_msgs/msg/JointState", serialize_message(template))
    layout = parse_layout(raw)
    if layout is None:
        raise ValueError("cannot build a JointState template for these names")
    out = np.tile(np.frombuffer(raw, dtype=np.uint8), (n, 1))
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    out[:, 4:8] = (stamps // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    out[:, 8:12] = (stamps % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)
    for offset, values in zip(layout.arrays, (position, velocity, effort)):
        if values is not None and offset >= 0:
            out[:, offset: offset + 8 * j] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, -1)
    return [row.tobytes() for row in out]


def feed_arrays(pipeline: MonitorPipeline, stamps_ns: np.ndarray, names: Sequence[str], streams: dict[str, np.ndarray],
                commands: bool = True, block: int = 2000,
                arrival_ns: Callable[[], int] = lambda: 0) -> PipelineOutput:
    """Feed an episode's streams (q_sensor, v_sensor, tau_meas; q_ref, qd_ref, tau_cmd: (T, J))."""
    out = PipelineOutput()
    for s in range(0, len(stamps_ns), block):
        part = slice(s, s + block)
        states = encode_joint_states(names, stamps_ns[part], streams["q_sensor"][part], streams["v_sensor"][part],
                                     streams["tau_meas"][part])
        refs = encode_joint_states(names, stamps_ns[part], streams["q_ref"][part], streams["qd_ref"][part],
                                   streams["tau_cmd"][part]) if commands else [None] * len(states)
        for state, ref in zip(states, refs):
            now = arrival_ns()
            out.extend(pipeline.add("joint_states", state, now))
            if ref is not None:
                out.extend(pipeline.add("joint_commands", ref, now))
    out.extend(pipeline.flush())
    return out
