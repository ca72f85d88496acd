"""BagReader: complete, truncated and damaged bags are read as far as they go.

The report says where they break, how much was lost and what was skipped.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parent.parent / ".venv"))

from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer as McapWriter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from fault_monitor.bag import BagError, BagMessage, BagReader, BagWriter, read_bag  # noqa: E402
from fault_monitor.ros.msg_types import message_definition  # noqa: E402
from sim_joint.messages import joint_state  # noqa: E402
from sim_joint.robot import JOINT_NAMES  # noqa: E402

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
N = 500  # 0.5 s per topic, chunks of 0.1 s -> 5 chunks of 200 messages


def _state(k: int):
    rng = np.random.default_rng(k)
    return joint_state(list(JOINT_NAMES), T0 + k * MS, rng.normal(size=6), rng.normal(size=6), rng.normal(size=6))


@pytest.fixture
def bag(tmp_path) -> Path:
    path = tmp_path / "five_chunks.mcap"
    with BagWriter(path, chunk_duration_s=0.1) as writer:
        for k in range(N):
            writer.write("/joint_states", _state(k), T0 + k * MS)
            writer.write("/joint_commands", _state(k + N), T0 + k * MS)
    return path


def _chunks(path: Path):
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def _times(messages: list[BagMessage], topic: str) -> list[int]:
    return [(m.log_time_ns - T0) // MS for m in messages if m.topic == topic]


def test_complete_bag(bag):
    messages, report = read_bag(bag)
    assert report.complete and report.ok and report.finished
    assert report.messages == {"/joint_states": N, "/joint_commands": N}
    assert not report.skipped and not report.lost and not report.damage and report.bytes_lost == 0
    assert report.non_monotonic == 0 and report.error is None
    assert (report.start_ns, report.end_ns) == (T0, T0 + (N - 1) * MS)
    assert _times(messages, "/joint_states") == list(range(N))
    decoded = messages[2].decode()
    assert list(decoded.position) == list(_state(1).position)
    assert messages[2].data == messages[2].data and messages[2].type_name == "sensor_msgs/msg/JointState"
    assert report.rosbag2_metadata()["message_count"] == 2 * N
    with BagReader(bag) as reader:
        topics = reader.topics()  # from the summary, before iterating
        assert topics["/joint_states"].decodable and topics["/joint_states"].qos[0]["reliability"] == "reliable"


def test_topic_filter(bag):
    messages, report = read_bag(bag, topics=["/joint_commands"])
    assert {m.topic for m in messages} == {"/joint_commands"} and report.messages == {"/joint_commands": N}
    assert not report.lost


def test_truncated_inside_a_chunk(bag, tmp_path):
    chunks = _chunks(bag)
    cut = chunks[2].chunk_start_offset + chunks[2].chunk_length // 2
    path = tmp_path / "cut.mcap"
    path.write_bytes(bag.read_bytes()[:cut])
    messages, report = read_bag(path)
    assert not report.complete
    expected = [k for k in range(N) if T0 + k * MS < chunks[2].message_start_time]
    assert _times(messages, "/joint_states") == expected and len(expected) == 200
    assert report.messages == {"/joint_states": 200, "/joint_commands": 200}
    assert len(report.damage) == 1
    damage = report.damage[0]
    assert damage.offset == chunks[2].chunk_start_offset
    assert damage.length == report.bytes_lost == cut - chunks[2].chunk_start_offset
    assert "truncated" in report.error and "chunk" in report.error
    assert "INCOMPLETE" in report.describe() and f"damage at byte {damage.offset}" in report.describe()


def test_truncated_at_a_chunk_boundary_loses_nothing_written(bag, tmp_path):
    """What a killed writer leaves: complete chunks and their indexes, no summary."""
    chunks = _chunks(bag)
    cut = chunks[3].chunk_start_offset + chunks[3].chunk_length + chunks[3].message_index_length
    path = tmp_path / "killed.mcap"
    path.write_bytes(bag.read_bytes()[:cut])
    messages, report = read_bag(path)
    assert not report.complete and report.bytes_lost == 0
    assert _times(messages, "/joint_commands") == list(range(400))
    assert len(report.damage) == 1 and report.damage[0].offset == cut
    assert "did not finish" in report.error


def test_corrupted_chunk_is_skipped_and_counted(bag, tmp_path):
    chunks = _chunks(bag)
    data = bytearray(bag.read_bytes())
    target = chunks[1]
    middle = target.chunk_start_offset + target.chunk_length // 2
    data[middle:middle + 16] = bytes(16)  # zeros over compressed data
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    messages, report = read_bag(path)
    in_chunk = [k for k in range(N) if target.message_start_time <= T0 + k * MS <= target.message_end_time]
    assert len(in_chunk) == 100
    assert _times(messages, "/joint_states") == [k for k in range(N) if k not in in_chunk]  # read past the damage
    assert report.lost == {"/joint_states": 100, "/joint_commands": 100}
    assert len(report.damage) == 1 and report.damage[0].offset == target.chunk_start_offset
    assert report.damage[0].length == target.chunk_length and "damaged" in report.error
    assert not report.complete


def test_corrupted_chunk_in_a_file_without_summary(bag, tmp_path):
    """No summary to compare with: the message indexes after the chunk give the count lost."""
    chunks = _chunks(bag)
    data = bytearray(bag.read_bytes()[:chunks[4].chunk_start_offset])
    crc_at = chunks[2].chunk_start_offset + 9 + 24  # the chunk's uncompressed CRC field
    data[crc_at:crc_at + 4] = bytes(a ^ 0xFF for a in data[crc_at:crc_at + 4])
    path = tmp_path / "damaged_cut.mcap"
    path.write_bytes(bytes(data))
    messages, report = read_bag(path)
    assert report.lost == {"/joint_states": 100, "/joint_commands": 100}
    assert "fails its CRC" in report.damage[0].what
    assert len(_times(messages, "/joint_states")) == 300  # chunks 0, 1 and 3
    assert "did not finish" in report.damage[-1].what


def test_lost_record_framing_resumes_at_the_next_indexed_chunk(bag, tmp_path):
    chunks = _chunks(bag)
    data = bytearray(bag.read_bytes())
    data[chunks[2].chunk_start_offset] = 0x7F  # no such opcode
    path = tmp_path / "framing.mcap"
    path.write_bytes(bytes(data))
    messages, report = read_bag(path)
    assert "framing lost" in report.error
    assert report.damage[0].offset == chunks[2].chunk_start_offset
    assert report.damage[0].length == chunks[3].chunk_start_offset - chunks[2].chunk_start_offset
    assert report.lost == {"/joint_states": 100, "/joint_commands": 100}
    assert len(_times(messages, "/joint_states")) == 400


def test_unknown_schemas_are_skipped_with_a_warning_naming_them(tmp_path, caplog):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2", library="test")
        js = w.register_schema("sensor_msgs/msg/JointState", "ros2msg",
                               message_definition("sensor_msgs/msg/JointState").encode())
        thing = w.register_schema("my_robot_msgs/msg/Thing", "ros2msg", b"int32 x\n")
        states = w.register_channel("/joint_states", "cdr", js)
        things = w.register_channel("/thing", "cdr", thing)
        as_json = w.register_channel("/json_states", "json", js)
        for k in range(10):
            w.add_message(states, T0 + k, serialize_message(_state(k)), T0 + k)
            w.add_message(things, T0 + k, b"\x00\x01\x00\x00\x05\x00\x00\x00", T0 + k)
            w.add_message(as_json, T0 + k, b"{}", T0 + k)
        w.finish()
    with caplog.at_level(logging.WARNING, logger="fault_monitor.bag.reader"):
        messages, report = read_bag(path)
    assert report.messages == {"/joint_states": 10}
    assert report.skipped == {"/thing": 10, "/json_states": 10}
    assert not report.lost and not report.damage and report.complete and not report.ok
    assert any("my_robot_msgs/msg/Thing is not installed" in r.getMessage() for r in caplog.records)
    assert any("/json_states" in w and "not CDR" in w for w in report.warnings)
    assert "10 skipped" in report.describe()


def test_non_monotonic_log_times_are_counted(tmp_path):
    path = tmp_path / "backwards.mcap"
    times = [0, 1, 2, 1, 3, 0, 4]
    with BagWriter(path) as writer:
        for t in times:
            writer.write("/joint_states", _state(t), T0 + t * MS)
    messages, report = read_bag(path)
    assert _times(messages, "/joint_states") == times
    assert report.non_monotonic == 2 and report.complete


def test_schema_text_that_differs_from_the_installed_one_is_reported(tmp_path):
    path = tmp_path / "old_definition.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2", library="test")
        schema = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"std_msgs/Header header\nstring[] name\n")
        channel = w.register_channel("/joint_states", "cdr", schema)
        w.add_message(channel, T0, serialize_message(_state(0)), T0)
        w.finish()
    messages, report = read_bag(path)
    assert len(messages) == 1 and any("differs from the installed one" in w for w in report.warnings)


def test_undecodable_bytes_raise_a_clear_error():
    message = BagMessage("/joint_states", "sensor_msgs/msg/JointState", T0, T0, 1, b"\x00\x01\x00\x00\xff", 123)
    with pytest.raises(BagError, match="offset 123: cannot decode as sensor_msgs/msg/JointState"):
        message.decode()


@pytest.mark.parametrize("content, match", [
    (b"", "empty file"),
    (b"not a bag at all\n", "not an MCAP file"),
    (b"\x89MCAP0", "not an MCAP file"),
])
def test_files_that_are_no_bag(tmp_path, content, match):
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(BagError, match=match):
        BagReader(path)


def test_missing_file_and_second_iteration(tmp_path, bag):
    with pytest.raises(BagError, match="cannot read"):
        BagReader(tmp_path / "missing.mcap")
    with BagReader(bag) as reader:
        assert sum(1 for _ in reader) == 2 * N
        with pytest.raises(BagError, match="iterates once"):
            next(iter(reader))


def test_info_command(bag, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello")
    run = [sys.executable, "-m", "fault_monitor.bag"]
    ok = subprocess.run([*run, str(bag)], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "complete, 1000 messages read" in ok.stdout
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:-100])
    damaged = subprocess.run([*run, str(cut)], capture_output=True, text=True, timeout=60)
    assert damaged.returncode == 2 and "INCOMPLETE" in damaged.stdout
    broken = subprocess.run([*run, str(bad)], capture_output=True, text=True, timeout=60)
    assert broken.returncode == 1 and broken.stderr.strip().endswith("expected b'\\x89MCAP0\\r\\n')")
    assert "Traceback" not in broken.stderr


def test_info_command_reads_every_format(tmp_path):
    from fault_monitor.bag import samples

    messages = [("/joint_states", _state(k), T0 + k * MS) for k in range(20)]
    bags = [samples.write_mcap_directory(tmp_path / "split", messages, parts=2), samples.write_ros1(tmp_path / "r.bag",
            messages), next(samples.write_rosbags_directory(tmp_path / "sq", messages).glob("*.db3"))]
    result = subprocess.run([sys.executable, "-m", "fault_monitor.bag", *map(str, bags)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("complete, 20 messages read") == 3 and "/joint_states: 20 read" in result.stdout
    empty = tmp_path / "empty"
    empty.mkdir()
    refused = subprocess.run([sys.executable, "-m", "fault_monitor.bag", str(empty)], capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 1 and refused.stderr.strip() == (
        f"error: {empty}: no metadata.yaml and no .mcap or .db3 files: not a rosbag2 bag directory")


def test_chunks_and_records_of_other_compressions_are_read(tmp_path):
    """The mcap package's writer with lz4 and uncompressed chunks (the project's writer uses zstd)."""
    from fault_monitor.bag import samples

    messages = [("/joint_states", _state(k), T0 + k * MS) for k in range(50)]
    for compression in ("lz4", "none"):
        got, report = read_bag(samples.write_mcap_library(tmp_path / f"{compression}.mcap", messages,
                                                          compression=compression, chunk_size=1024))
        assert report.complete and not report.warnings and len(got) == 50
        assert [m.data for m in got] == [samples.cdr_bytes(msg) for _, msg, _ in messages]


def test_a_per_message_transform_that_fails_counts_the_message_lost(bag):
    def inflate(data: bytes) -> bytes:
        if data[-1] % 2:
            raise ValueError("not zstd")
        return data

    with BagReader(bag, transform=inflate) as reader:
        got = list(reader)
        report = reader.report
    assert len(got) + sum(report.lost.values()) == 2 * N and report.lost
    assert any("a message's bytes are unusable (not zstd): counted lost" in w for w in report.warnings)
