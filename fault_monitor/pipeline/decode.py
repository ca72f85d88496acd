"""Serialized sensor_msgs/JointState messages to rows of numbers, checked and counted.

The monitor subscribes raw (CDR bytes) and replay reads CDR bytes from bags: both hand the
same bytes to `decode_joint_states`. Runs of messages with one byte layout (a 1 kHz robot
sends the same names every time) are decoded together with one numpy view
(fault_monitor.bag.joint_states); anything else goes through the checked general decoder
(fault_monitor.bag.decode). Each message is accepted or counted under one reason:
undecodable bytes, a missing or wrong-length position or effort array. Velocity may be
absent (the residual front end then differentiates position); on /joint_commands effort
(the commanded torque) may be absent (then no actuator residual: sensor-side only).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from fault_monitor.bag.decode import decode_checked
from fault_monitor.bag.joint_states import decode_run, parse_layout

JOINT_STATE = "sensor_msgs/msg/JointState"
FIELDS = ("position", "velocity", "effort")
REQUIRED = {"joint_states": ("position", "effort"), "joint_commands": ("position",)}


@dataclass
class Rows:
    """Consecutive accepted messages sharing one joint-name list."""

    stamps_ns: np.ndarray                         # (N,) int64
    names: tuple[str, ...]
    columns: dict[str, np.ndarray | None]         # field -> (N, M) float64, None when absent
    order: np.ndarray                             # (N,) position of each message in the input list


def _check(stream: str, names: tuple[str, ...], counts: dict[str, int]) -> str | None:
    """Why a message with these array lengths is rejected, or None."""
    m = len(names)
    for name in REQUIRED[stream]:
        if counts[name] == 0:
            return f"missing_{name}"
    for name in FIELDS:
        if counts[name] not in (0, m):
            return "length_mismatch"
    return None


def decode_joint_states(stream: str, datas: list[bytes], rejected: Counter) -> list[Rows]:
    """Rows of the accepted messages, in input order; counts every rejected one in `rejected`."""
    out: list[Rows] = []
    i = 0
    while i < len(datas):
        layout = parse_layout(datas[i])
        if layout is not None:
            block, n = decode_run(datas[i:], layout)
            if n:
                counts = dict(zip(FIELDS, layout.counts))
                problem = _check(stream, block.names, counts)
                if problem:
                    rejected[problem] += n
                else:
                    columns = {f: (getattr(block, f) if counts[f] else None) for f in FIELDS}
                    out.append(Rows(block.stamps_ns, block.names, columns, np.arange(i, i + n)))
                i += n
                continue
        row = _general(stream, datas[i], i, rejected)
        if row is not None:
            out.append(row)
        i += 1
    return out


def _general(stream: str, data: bytes, position: int, rejected: Counter) -> Rows | None:
    msg, why = decode_checked(data, JOINT_STATE)
    if msg is None:
        rejected["undecodable"] += 1
        return None
    names = tuple(msg.name)
    arrays = {f: np.asarray(getattr(msg, f), dtype=np.float64) for f in FIELDS}
    problem = _check(stream, names, {f: a.size for f, a in arrays.items()})
    if problem:
        rejected[problem] += 1
        return None
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    columns = {f: (a[None, :] if a.size else None) for f, a in arrays.items()}
    return Rows(np.array([stamp], dtype=np.int64), names, columns, np.array([position]))


def peek_stamp_ns(data: bytes) -> int | None:
    """header.stamp of a little-endian CDR JointState without decoding it (None: not readable)."""
    if len(data) < 12 or data[1] != 0x01:
        return None
    sec = int.from_bytes(data[4:8], "little", signed=True)
    nsec = int.from_bytes(data[8:12], "little")
    return sec * 1_000_000_000 + nsec
