"""Real bags for the replay tests: simulator streams written through the project's BagWriter."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from fault_monitor.bag import BagWriter, open_bag
from fault_monitor.labels import HEALTHY
from fault_monitor.ros.fault_label import TruthEntry, fault_truth_message
from sim_joint.messages import joint_state
from sim_joint.robot import JOINT_NAMES

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def write_bag(path: Path, streams, n: int = 2000, names=JOINT_NAMES, states: str = "/joint_states",
              commands: str = "/joint_commands", with_commands: bool = True, chunk_s: float = 0.2,
              period_ns: int = MS, truth: bool = False, effort_scale: float = 1.0,
              custom_data: dict[str, str] | None = None) -> Path:
    """Write n samples of `streams` (an ArmSimulator run) stamped T0 + k * period_ns; log time = stamp."""
    with BagWriter(path, chunk_duration_s=chunk_s, custom_data=custom_data) as bag:
        for k in range(n):
            stamp = T0 + k * period_ns
            bag.write(states, joint_state(list(names), stamp, streams["q_sensor"][k], streams["v_sensor"][k],
                                          effort_scale * np.asarray(streams["tau_meas"][k])), stamp)
            if with_commands:
                bag.write(commands, joint_state(list(names), stamp, streams["q_ref"][k], streams["qd_ref"][k],
                                                streams["tau_cmd"][k]), stamp)
            if truth and k % 1000 == 0:
                entries = [TruthEntry(j, HEALTHY, since_ns=T0) for j in names]
                bag.write("/fault_truth", fault_truth_message(entries, "aubo_i3", stamp), stamp)
    return path


def copy_bag(source: Path, target: Path, keep: Callable = lambda m: True, edit: Callable = lambda m: m,
             chunk_s: float = 1.0) -> Path:
    """`source` rewritten message by message: those `keep` accepts, as `edit` returns them (BagMessage)."""
    with open_bag(source) as reader, BagWriter(target, chunk_duration_s=chunk_s) as out:
        for topic, info in reader.topics().items():
            out.add_topic(topic, info.type_name, info.qos or None)
        for m in reader:
            if keep(m):
                m = edit(m)
                out.write_raw(m.topic, m.type_name, m.data, m.log_time_ns, m.publish_time_ns)
    return target


def replay_in_process(capsys) -> Callable:
    """Return a call of replay's main() in this process on its arguments: (exit status, stdout, stderr)."""
    from fault_monitor.replay import main

    def call(*args):
        capsys.readouterr()
        code = main([str(a) for a in args])
        out = capsys.readouterr()
        return code, out.out, out.err
    return call


def rosbags_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Read a bag with rosbags (an independent reader): per topic, (log time, message) in order."""
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append((timestamp, reader.deserialize(raw, connection.msgtype)))
    return out


def restamp(data: bytes, stamp_ns: int) -> bytes:
    """Return the CDR bytes of a JointState with header.stamp replaced (little-endian CDR)."""
    raw = bytearray(data)
    raw[4:8] = int(stamp_ns // 1_000_000_000).to_bytes(4, "little", signed=True)
    raw[8:12] = int(stamp_ns % 1_000_000_000).to_bytes(4, "little")
    return bytes(raw)


def stamp_of(data: bytes) -> int:
    return int.from_bytes(data[4:8], "little", signed=True) * 1_000_000_000 + int.from_bytes(data[8:12], "little")
