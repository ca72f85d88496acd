"""BagWriter: files that rosbags (an independent reader) and the mcap package read back exactly.

The files carry rosbag2's schemas, QoS metadata and metadata record (fault_monitor/bag/rosbag2.py).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml

os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parent.parent / ".venv"))

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore, get_types_from_msg  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from replay_bags import rosbags_messages  # noqa: E402

from fault_monitor.bag import BagError, BagWriter  # noqa: E402
from fault_monitor.bag import cdr, rosbag2  # noqa: E402
from fault_monitor.ros.fault_label import TruthEntry, fault_truth_message, status_values  # noqa: E402
from fault_monitor.ros.stamps import level_int  # noqa: E402
from fault_monitor.labels import HEALTHY, get_label  # noqa: E402
from fault_monitor.ros.msg_types import SEPARATOR, message_definition  # noqa: E402
from sim_joint.messages import joint_state  # noqa: E402
from sim_joint.robot import JOINT_NAMES  # noqa: E402

JS = "sensor_msgs/msg/JointState"
DA = "diagnostic_msgs/msg/DiagnosticArray"
T0 = 1_700_000_000_000_000_000
NAMES = list(JOINT_NAMES)


def _joint_states(n: int, seed: int = 3) -> list[JointState]:
    rng = np.random.default_rng(seed)
    return [joint_state(NAMES, T0 + k * 1_000_000, rng.normal(size=6), rng.normal(size=6), rng.normal(size=6))
            for k in range(n)]


def _truth(stamp: int, faulty_joint: int | None):
    entries = [TruthEntry(joint=name, label=get_label("F6") if j == faulty_joint else HEALTHY,
                          actuator_offset=1.5 if j == faulty_joint else 0.0, since_ns=stamp)
               for j, name in enumerate(NAMES)]
    return fault_truth_message(entries, "aubo_i3", stamp)


@pytest.fixture
def bag_path(tmp_path) -> Path:
    """Write a bag with JointStates on two topics, truth messages and raw writes."""
    path = tmp_path / "written.mcap"
    states = _joint_states(300)
    with BagWriter(path, chunk_duration_s=0.1) as bag:
        bag.add_topic("/fault_truth", DA, [QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                                      durability=DurabilityPolicy.TRANSIENT_LOCAL)])
        for k, msg in enumerate(states):
            stamp = T0 + k * 1_000_000
            bag.write("/joint_states", msg, stamp)
            bag.write_raw("/joint_commands", JS, serialize_message(msg), stamp)
            if k % 100 == 0:
                bag.write("/fault_truth", _truth(stamp, None if k == 0 else k // 100), stamp)
    return path


def test_rosbags_reads_back_identical_field_values(bag_path):
    states = _joint_states(300)
    got = rosbags_messages(bag_path)
    assert {t: len(v) for t, v in got.items()} == {"/joint_states": 300, "/joint_commands": 300, "/fault_truth": 3}
    for topic in ("/joint_states", "/joint_commands"):
        for (timestamp, m), sent in zip(got[topic], states):
            stamp = sent.header.stamp.sec * 1_000_000_000 + sent.header.stamp.nanosec
            assert timestamp == stamp
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (sent.header.stamp.sec, sent.header.stamp.nanosec)
            assert list(m.name) == list(sent.name)
            for field in ("position", "velocity", "effort"):
                assert np.array_equal(np.asarray(getattr(m, field)), np.asarray(getattr(sent, field)))
    for (timestamp, m), k in zip(got["/fault_truth"], (0, 100, 200)):
        sent = _truth(T0 + k * 1_000_000, None if k == 0 else k // 100)
        assert [s.name for s in m.status] == [s.name for s in sent.status]
        assert [level_int(s.level) for s in m.status] == [level_int(s.level) for s in sent.status]
        assert [s.message for s in m.status] == [s.message for s in sent.status]
        assert [status_values(s) for s in m.status] == [status_values(s) for s in sent.status]


def test_mcap_package_reads_it_through_the_indexes_with_crcs(bag_path):
    """The seeking reader follows the summary's chunk and message indexes.

    mcap_ros2 decodes from the schema text alone (what Foxglove does).
    """
    states = _joint_states(300)
    with open(bag_path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        decoded = [(channel.topic, message.log_time, ros) for _, channel, message, ros
                   in reader.iter_decoded_messages(topics=["/joint_states"], log_time_order=True)]
        reversed_times = [m.log_time for _, _, m in reader.iter_messages(topics=["/fault_truth"], reverse=True)]
    assert len(decoded) == 300 and reversed_times == [T0 + k * 1_000_000 for k in (200, 100, 0)]
    for (_, log_time, ros), sent in zip(decoded, states):
        assert list(ros.position) == list(sent.position) and list(ros.name) == NAMES


def test_schemas_are_the_installed_definitions_and_parse(bag_path):
    with open(bag_path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {JS, DA}
    typestore = get_typestore(Stores.EMPTY)
    prefix = Path(os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0])
    for name, schema in schemas.items():
        assert schema.encoding == "ros2msg"
        text = schema.data.decode()
        assert text == message_definition(name)
        sections = text.split("\n" + SEPARATOR + "\n")
        package, _, type_ = name.split("/")
        assert sections[0] == (prefix / "share" / package / "msg" / f"{type_}.msg").read_text().rstrip("\n")
        for section in sections[1:]:
            header, _, body = section.partition("\n")
            dep_package, dep_type = header.removeprefix("MSG: ").split("/")
            installed = (prefix / "share" / dep_package / "msg" / f"{dep_type}.msg").read_text()
            assert body.rstrip("\n") == installed.rstrip("\n"), header
        typestore.register(get_types_from_msg(text, name))
        # rosbags hashes the parsed text; it must be the hash of the installed type
        assert typestore.hash_rihs01(name) == rosbag2.type_hash(name)


def test_channels_carry_rosbag2_qos_and_type_hash(bag_path):
    with open(bag_path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == "ros2"
    channels = {c.topic: c for c in summary.channels.values()}
    for topic, channel in channels.items():
        assert channel.message_encoding == "cdr"
        profiles = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert isinstance(profiles, list) and len(profiles) == 1
        assert list(profiles[0]) == list(rosbag2.QOS_FIELDS)
        assert profiles[0]["reliability"] == "reliable"
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
    truth = yaml.safe_load(channels["/fault_truth"].metadata["offered_qos_profiles"])[0]
    assert (truth["durability"], truth["depth"], truth["history"]) == ("transient_local", 1, "keep_last")
    assert yaml.safe_load(channels["/joint_states"].metadata["offered_qos_profiles"])[0]["depth"] == 10
    assert truth["deadline"] == {"sec": 0, "nsec": 0}
    # rosbags parses the same QoS (independent of our YAML helper)
    with AnyReader([bag_path]) as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert qos["/fault_truth"][0].durability.name == "TRANSIENT_LOCAL"


def test_rosbag2_metadata_record_and_summary(bag_path):
    with open(bag_path, "rb") as f:
        reader = make_reader(f)
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        summary = reader.get_summary()
    assert len(records) == 2  # at open (empty) and at close, as rosbag2 writes; readers take the last
    meta = yaml.safe_load(records[-1].metadata["serialized_metadata"])
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"]
    assert meta["message_count"] == 603
    assert meta["starting_time"] == {"nanoseconds_since_epoch": T0}
    assert meta["duration"] == {"nanoseconds": 299 * 1_000_000}
    assert meta["relative_file_paths"] == [bag_path.name]
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert {k: t["message_count"] for k, t in topics.items()} == {
        "/joint_states": 300, "/joint_commands": 300, "/fault_truth": 3}
    js = topics["/joint_states"]["topic_metadata"]
    assert (js["type"], js["serialization_format"]) == (JS, "cdr")
    assert js["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert js["type_description_hash"] == rosbag2.type_hash(JS)
    assert yaml.safe_load(records[0].metadata["serialized_metadata"])["message_count"] == 0
    stats = summary.statistics
    assert stats.message_count == 603 and stats.chunk_count == len(summary.chunk_indexes) >= 3
    assert stats.message_start_time == T0 and stats.message_end_time == T0 + 299 * 1_000_000
    assert {summary.channels[c].topic: n for c, n in stats.channel_message_counts.items()} == {
        "/joint_states": 300, "/joint_commands": 300, "/fault_truth": 3}
    assert all(ci.compression == "zstd" and ci.message_index_length > 0 for ci in summary.chunk_indexes)
    # chunks close on 0.1 s of log time: 300 ms of messages -> 3 chunks
    assert len(summary.chunk_indexes) == 3


def test_rclpy_bytes_normalised_to_exact_cdr():
    """Empty arrays made rclpy return 8 bytes past the content, and its padding is heap garbage."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    empty = JointState(name=["a"], position=[1.0])  # ends with two empty double sequences
    full = _joint_states(1)[0]
    for msg in (empty, full, JointState(), _truth(T0, 2)):
        type_name = JS if isinstance(msg, JointState) else DA
        exact = cdr.normalize(type_name, serialize_message(msg))
        assert bytes(typestore.serialize_cdr(typestore.deserialize_cdr(exact, type_name), type_name)) == exact
    assert len(cdr.normalize(JS, serialize_message(empty))) == len(serialize_message(empty)) - 8


def test_empty_arrays_bag_readable_by_strict_reader(tmp_path):
    path = tmp_path / "empty_arrays.mcap"
    with BagWriter(path) as bag:
        for k in range(5):
            bag.write("/joint_states", JointState(name=["a"], position=[float(k)]), T0 + k)
    got = rosbags_messages(path)["/joint_states"]
    assert [list(m.position) for _, m in got] == [[float(k)] for k in range(5)]
    assert all(len(m.effort) == 0 for _, m in got)


def test_same_messages_give_byte_identical_files(tmp_path):
    paths = [tmp_path / "a" / "same.mcap", tmp_path / "b" / "same.mcap"]  # the name is in the metadata
    for path in paths:
        path.parent.mkdir()
        with BagWriter(path) as bag:
            for k, msg in enumerate(_joint_states(50)):
                bag.write("/joint_states", msg, T0 + k * 1_000_000)
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_refuses_to_replace_an_existing_file(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(BagError, match="exists"):
        BagWriter(path)
    assert path.read_bytes() == b"keep me"
    with BagWriter(path, overwrite=True):
        pass
    assert path.read_bytes().startswith(b"\x89MCAP0\r\n")


def test_missing_directory_is_a_clear_error(tmp_path):
    with pytest.raises(BagError, match="cannot create the bag"):
        BagWriter(tmp_path / "no" / "such" / "dir.mcap")


@pytest.mark.parametrize("kwargs, match", [
    ({"chunk_duration_s": 0}, "chunk_duration_s"),
    ({"chunk_bytes": 10}, "chunk_bytes"),
    ({"compression_level": 30}, "compression level"),
])
def test_bad_writer_options(tmp_path, kwargs, match):
    with pytest.raises(BagError, match=match):
        BagWriter(tmp_path / "x.mcap", **kwargs)
    assert not (tmp_path / "x.mcap").exists()


def test_bad_topics_and_times(tmp_path):
    with BagWriter(tmp_path / "x.mcap") as bag:
        msg = _joint_states(1)[0]
        with pytest.raises(BagError, match="must be absolute"):
            bag.write("joint_states", msg, T0)
        with pytest.raises(BagError, match="no interface file for no_such_pkg"):
            bag.write_raw("/thing", "no_such_pkg/msg/Thing", b"\x00\x01\x00\x00", T0)
        with pytest.raises(BagError, match="not a message type name"):
            bag.add_topic("/thing", "Thing")
        bag.write("/joint_states", msg, T0)
        with pytest.raises(BagError, match="already carries sensor_msgs/msg/JointState"):
            bag.write("/joint_states", _truth(T0, None), T0)
        with pytest.raises(BagError, match="log/publish time"):
            bag.write("/joint_states", msg, -1)
        with pytest.raises(BagError, match="QoS reliability"):
            bag.add_topic("/q", JS, [dict(rosbag2.default_qos()[0], reliability="sometimes")])
    with pytest.raises(BagError, match="closed"):
        bag.write("/joint_states", msg, T0)
    # what was accepted before the errors is a complete bag
    got = rosbags_messages(tmp_path / "x.mcap")
    assert list(got) == ["/joint_states"] and len(got["/joint_states"]) == 1


def test_exception_inside_with_still_leaves_a_complete_bag(tmp_path):
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError):
        with BagWriter(path) as bag:
            for k, msg in enumerate(_joint_states(10)):
                bag.write("/joint_states", msg, T0 + k)
            raise RuntimeError("caller failed")
    assert len(rosbags_messages(path)["/joint_states"]) == 10


def test_replay_offer_follows_the_recorded_offers(bag_path):
    from fault_monitor.bag import BagReader

    with BagReader(bag_path) as reader:
        topics = reader.topics()
    truth = rosbag2.replay_offer(topics["/fault_truth"].qos)
    assert truth.durability == DurabilityPolicy.TRANSIENT_LOCAL and truth.reliability == ReliabilityPolicy.RELIABLE
    assert truth.depth == 10  # at least the default depth
    mixed = [dict(rosbag2.default_qos()[0], reliability="best_effort", depth=100), rosbag2.default_qos()[0]]
    offer = rosbag2.replay_offer(mixed)
    assert offer.reliability == ReliabilityPolicy.RELIABLE and offer.depth == 100  # disagreement: default offer
    assert rosbag2.replay_offer([]).durability == DurabilityPolicy.VOLATILE


@pytest.mark.timeout(30)
def test_cdr_walker_rejects_hostile_counts_at_once():
    """The CDR walker rejects hostile counts at once.

    A sequence of messages without length fields (Point32: three floats) claiming 2^32 - 1 elements must not
    make the walker loop 4 billion times: every element takes at least a byte, so the count is checked first.
    """
    import struct

    from sensor_msgs.msg import PointCloud

    data = bytearray(cdr.normalize("sensor_msgs/msg/PointCloud", serialize_message(PointCloud())))
    at = 4 + 8 + 4 + 4  # encapsulation, stamp, frame_id "" (length + NUL, padded): the points count
    assert struct.unpack_from("<I", data, at)[0] == 0
    data[at:at + 4] = struct.pack("<I", 0xFFFFFFFF)
    with pytest.raises(cdr.CdrError, match="ends inside the encoded content"):
        cdr.content_end("sensor_msgs/msg/PointCloud", bytes(data))
