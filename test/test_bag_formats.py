"""Every rosbag format users have, through open_bag and replay.

rosbag2 directories (mcap, sqlite3, split, compressed), a single .mcap, a single .db3 and ROS 1 bags;
other writers' definitions; bad input.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import yaml

os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parent.parent / ".venv"))

from model_fixtures import write_untrained_model  # noqa: E402
from replay_bags import replay_in_process  # noqa: E402

from fault_monitor.bag import BagError, open_bag, read_bag, samples  # noqa: E402
from fault_monitor.labels import HEALTHY  # noqa: E402
from fault_monitor.ros.fault_label import TruthEntry, fault_truth_message  # noqa: E402
from fault_monitor.ros.msg_types import SEPARATOR, message_definition, type_name_of  # noqa: E402
from sim_joint.messages import joint_state  # noqa: E402
from sim_joint.robot import JOINT_NAMES  # noqa: E402
from sim_joint.simulator import ArmSimulator, SimConfig  # noqa: E402

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
N = 600
FORMATS = ["mcap", "mcap directory", "split mcap directory", "sqlite3 directory", "split sqlite3 directory",
           "db3", "ros1", "ros1 bz2", "sqlite3 directory, file compression", "sqlite3 directory, message compression"]


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return write_untrained_model(tmp_path_factory.mktemp("m") / "m.pt")


@pytest.fixture(scope="module")
def messages():
    """N ms of the simulated arm: sensor and reference streams and the truth, as the scenario bags hold them."""
    streams = ArmSimulator(SimConfig(seed=3)).run(N)
    names = list(JOINT_NAMES)
    truth = fault_truth_message([TruthEntry(joint=j, label=HEALTHY, since_ns=T0) for j in names], "aubo_i3", T0)
    out = [("/fault_truth", truth, T0)]
    for k in range(N):
        stamp = T0 + k * MS
        out.append(("/joint_states", joint_state(names, stamp, streams["q_sensor"][k], streams["v_sensor"][k],
                                                 streams["tau_meas"][k]), stamp))
        out.append(("/joint_commands", joint_state(names, stamp, streams["q_ref"][k], streams["qd_ref"][k],
                                                   streams["tau_cmd"][k]), stamp))
    return out


def _split_sqlite3(path: Path, messages) -> Path:
    """Write a rosbag2 sqlite3 directory split into two .db3 files (each written by rosbags) under one metadata.yaml."""
    half = len(messages) // 2
    parts = [(f"{path.name}_{i}.db3", chunk) for i, chunk in enumerate((messages[:half], messages[half:]))]
    path.mkdir()
    for i, (name, chunk) in enumerate(parts):
        single = samples.write_rosbags_directory(path.parent / f"{path.name}_part{i}", chunk)
        next(single.glob("*.db3")).rename(path / name)
    return samples.write_metadata(path, "sqlite3", parts)


@pytest.fixture(scope="module")
def bags(tmp_path_factory, messages) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bags")
    db3 = root / "alone" / "run.db3"
    db3.parent.mkdir()
    shutil.copy(next(samples.write_rosbags_directory(root / "sq_for_db3", messages).glob("*.db3")), db3)
    return {
        "mcap": samples.write_mcap(root / "run.mcap", messages, chunk_duration_s=0.2),
        "mcap directory": samples.write_mcap_directory(root / "mcap_dir", messages),
        "split mcap directory": samples.write_mcap_directory(root / "split_mcap", messages, parts=2),
        "sqlite3 directory": samples.write_rosbags_directory(root / "sqlite3_dir", messages),
        "split sqlite3 directory": _split_sqlite3(root / "split_sqlite3", messages),
        "db3": db3,
        "ros1": samples.write_ros1(root / "run.bag", messages),
        "ros1 bz2": samples.write_ros1(root / "run_bz2.bag", messages, compression="bz2"),
        "sqlite3 directory, file compression":
            samples.write_rosbags_directory(root / "sq_file", messages, compression="file"),
        "sqlite3 directory, message compression":
            samples.write_rosbags_directory(root / "sq_msg", messages, compression="message"),
    }


@pytest.fixture
def run(capsys, tmp_path, monkeypatch):
    """Run replay's main() in this process, in a scratch directory: (exit status, stdout, stderr)."""
    monkeypatch.chdir(tmp_path)  # whatever replay writes by default lands there
    return replay_in_process(capsys)


def _stored(messages) -> list[tuple]:
    return [(m.topic, m.type_name, m.log_time_ns, m.data) for m in messages]


def test_the_split_bags_really_are_split(bags):
    assert len(list(bags["split mcap directory"].glob("*.mcap"))) == 2
    assert len(list(bags["split sqlite3 directory"].glob("*.db3"))) == 2
    assert any(p.name.endswith(".db3.zstd") for p in bags["sqlite3 directory, file compression"].iterdir())


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_gives_the_project_writers_messages(bags, messages, fmt):
    reference, _ = read_bag(bags["mcap"])
    got, report = read_bag(bags[fmt])
    assert _stored(got) == _stored(reference)  # ROS 1 included: converted to exactly rclpy's CDR
    assert report.complete and report.ok and not report.warnings, report.describe()
    assert report.messages == {"/fault_truth": 1, "/joint_states": N, "/joint_commands": N}
    with open_bag(bags[fmt]) as reader:
        topics = reader.topics()
    assert topics["/joint_states"].type_name == "sensor_msgs/msg/JointState" and topics["/joint_states"].decodable
    assert topics["/fault_truth"].type_name == "diagnostic_msgs/msg/DiagnosticArray"


@pytest.mark.parametrize("fmt", FORMATS)
def test_replay_reads_every_format(bags, model_path, run, fmt):
    code, out, err = run(bags[fmt], "--model", model_path, "--no-output")
    assert code == 0, err
    assert f"read {2 * N + 1} messages, bag complete" in out
    assert "Traceback" not in err and "nothing usable" not in err


def test_a_ros1_joint_state_becomes_the_ros2_type(bags):
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(bags["ros1"]) as ros1:
        sequence = [store.deserialize_ros1(raw, c.msgtype).header.seq for c, _, raw in ros1.messages()
                    if c.topic == "/joint_states"]
        ros1_types = {c.topic: c.msgtype for c in ros1.connections}
    assert sequence == list(range(1, 2 * N, 2))  # the ROS 1 file has Header.seq (1 truth message first) ...
    messages, _ = read_bag(bags["ros1"], topics=["/joint_states"])
    msg = messages[5].decode()  # ... the ROS 2 message has none, and everything else
    assert type(msg).__module__.startswith("sensor_msgs.msg") and not hasattr(msg.header, "seq")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (T0 // 10**9, 5 * MS)
    assert list(msg.name) == list(JOINT_NAMES) and len(msg.effort) == 6
    assert ros1_types["/joint_states"] == "sensor_msgs/msg/JointState"


def _joint_state_definition(**swap: str) -> str:
    """Build JointState's definition as another writer might spell it: comments, blank lines, bounds, deps reordered."""
    fields = {"header": "std_msgs/Header  header   # when", "name": "string[] name", "position": "float64[] position",
              "velocity": "float64[<=64] velocity", "effort": "float64[] effort"}
    fields.update(swap)
    return ("# JointState, written by hand\n\n" + "\n".join(fields.values()) + "\n"
            f"{SEPARATOR}\nMSG: builtin_interfaces/Time\n# seconds\nint32 sec\nuint32 nanosec\n"
            f"{SEPARATOR}\nMSG: std_msgs/msg/Header\nbuiltin_interfaces/Time stamp\nstring<=256 frame_id\n")


def _installed_idl(type_name: str) -> str:
    """rosbag2's ros2idl schema text: the installed .idl of the type and of every dependency."""
    prefix = Path(os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0]) / "share"
    names = [type_name, "std_msgs/msg/Header", "builtin_interfaces/msg/Time"]
    return "".join(f"{SEPARATOR}\nIDL: {n}\n{(prefix / (n + '.idl')).read_text()}" for n in names)


def _single_schema_bag(path: Path, messages, text: str, encoding: str = "ros2msg") -> Path:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="another writer")
        channel = writer.register_channel("/joint_states", "cdr", writer.register_schema(
            "sensor_msgs/msg/JointState", encoding, text.encode()))
        for topic, msg, log_time in messages[:50]:
            if topic == "/joint_states":
                writer.add_message(channel, log_time, samples.cdr_bytes(msg), log_time)
        writer.finish()
    return path


def test_no_warning_when_the_definitions_match_field_for_field(tmp_path, messages):
    bags = [samples.write_mcap_library(tmp_path / "rosbags_style.mcap", messages[:200], definitions="rosbags"),
            samples.write_mcap_library(tmp_path / "installed_text.mcap", messages[:200], definitions="installed"),
            samples.write_rosbags_directory(tmp_path / "rosbags_mcap", messages[:200], storage="mcap"),
            _single_schema_bag(tmp_path / "by_hand.mcap", messages, _joint_state_definition()),
            _single_schema_bag(tmp_path / "idl.mcap", messages, _installed_idl("sensor_msgs/msg/JointState"),
                               "ros2idl")]
    with open_bag(bags[0]) as reader:  # the false warning's cause: another writer's text for the same fields
        assert reader._schemas[1][2].decode() != message_definition("sensor_msgs/msg/JointState")
    for bag in bags:
        got, report = read_bag(bag)
        assert got and report.complete and report.warnings == [], (bag, report.warnings)
        assert got[-1].decode().header.stamp.sec == T0 // 10**9


@pytest.mark.parametrize("swap, where", [
    ({"position": "float32[] position"}, "field 3: 'float32[] position' in the bag, 'float64[] position' installed"),
    ({"effort": "float64[] torque"}, "field 5: 'float64[] torque' in the bag, 'float64[] effort' installed"),
    ({"effort": ""}, "field 5: 'nothing' in the bag, 'float64[] effort' installed"),
    ({"name": "string[6] name"}, "field 2: 'string[6] name' in the bag, 'string[] name' installed"),
    ({"header": "Header header\nuint8 extra"}, "field 2: 'uint8 extra' in the bag, 'string[] name' installed"),
])
def test_a_really_different_definition_still_warns(tmp_path, messages, swap, where):
    _, report = read_bag(_single_schema_bag(tmp_path / "different.mcap", messages, _joint_state_definition(**swap)))
    assert len(report.warnings) == 1
    assert "differs from the installed one" in report.warnings[0] and where in report.warnings[0]


def test_a_different_nested_definition_warns_naming_the_nested_type(tmp_path, messages):
    text = _joint_state_definition().replace("builtin_interfaces/Time stamp\n",
                                             "builtin_interfaces/Time stamp\nuint32 seq\n")
    _, report = read_bag(_single_schema_bag(tmp_path / "nested.mcap", messages, text))
    assert len(report.warnings) == 1 and "std_msgs/msg/Header field 2: 'uint32 seq' in the bag" in report.warnings[0]


def test_an_unparseable_definition_warns_and_still_decodes(tmp_path, messages):
    got, report = read_bag(_single_schema_bag(tmp_path / "garbled.mcap", messages, "float64[ position\n%%%"))
    assert got and got[0].decode().name and len(report.warnings) == 1
    assert "cannot be parsed" in report.warnings[0]


# -- bad input: one line naming the file and the problem, the documented exit status, nothing readable lost --------
def _refused(run, model_path, path, *problem: str) -> str:
    code, out, err = run(path, "--model", model_path, "--no-output")
    assert code == 1 and "Traceback" not in err
    line = err.strip()
    assert "\n" not in line and line.startswith(f"replay: {path}"), err
    for text in problem:
        assert text in line, line
    return line


def test_a_directory_without_metadata_or_storage_files_is_refused(tmp_path, model_path, run):
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="empty: no metadata.yaml and no .mcap or .db3 files: not a rosbag2 bag"):
        open_bag(tmp_path / "empty")
    _refused(run, model_path, tmp_path / "empty")  # replay's own words for a directory without bags
    (tmp_path / "compressed").mkdir()
    (tmp_path / "compressed" / "run_0.db3.zstd").write_bytes(b"\x28\xb5\x2f\xfd")
    with pytest.raises(BagError, match="compressed storage files \\(run_0.db3.zstd\\) but no metadata.yaml to say how"):
        open_bag(tmp_path / "compressed")
    _refused(run, model_path, tmp_path / "compressed")


def test_a_directory_without_metadata_is_read_from_its_storage_files(bags, tmp_path):
    """Note: replay itself takes such a directory for a fleet of bags, one per file."""
    directory = shutil.copytree(bags["split mcap directory"], tmp_path / "no_metadata")
    (directory / "metadata.yaml").unlink()
    got, report = read_bag(directory)
    assert len(got) == 2 * N + 1 and report.complete
    assert any("no metadata.yaml: reading the storage files found, in name order: split_mcap_0.mcap, "
               "split_mcap_1.mcap" in w for w in report.warnings)


def test_metadata_naming_missing_files(bags, tmp_path, model_path, run):
    directory = shutil.copytree(bags["split sqlite3 directory"], tmp_path / "missing_all")
    for part in directory.glob("*.db3"):
        part.unlink()
    _refused(run, model_path, directory, "none of its storage files can be read",
             "split_sqlite3_0.db3: missing (named in metadata.yaml)", "split_sqlite3_1.db3: missing")
    # one part of two missing: the other is read, the missing one reported with what metadata.yaml counts in it
    directory = shutil.copytree(bags["split mcap directory"], tmp_path / "missing_one")
    (directory / "split_mcap_1.mcap").unlink()
    files = yaml.safe_load((directory / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["files"]
    in_missing = next(f["message_count"] for f in files if f["path"] == "split_mcap_1.mcap")
    got, report = read_bag(directory)
    assert len(got) == 2 * N + 1 - in_missing and not report.complete
    assert report.lost == {"<file split_mcap_1.mcap>": in_missing}
    assert (f"split_mcap_1.mcap: missing (named in metadata.yaml); the {in_missing} messages metadata.yaml gives it "
            "are lost") in report.damage[0].what
    code, out, err = run(directory, "--model", model_path, "--no-output")
    assert code == 0 and "INCOMPLETE" in out and f"lost {in_missing} messages of <file split_mcap_1.mcap>" in out


def _edit_metadata(directory: Path, **changes) -> Path:
    path = directory / "metadata.yaml"
    data = yaml.safe_load(path.read_text())
    data["rosbag2_bagfile_information"].update(changes)
    path.write_text(yaml.safe_dump(data))
    return directory


def test_unknown_storage_plugin_and_compression_are_refused(bags, tmp_path, model_path, run):
    plugin = _edit_metadata(shutil.copytree(bags["sqlite3 directory"], tmp_path / "plugin"),
                            storage_identifier="rosbag_v2")
    _refused(run, model_path, plugin, "metadata.yaml: storage plugin 'rosbag_v2' is not supported (supported: mcap, "
                                      "sqlite3)")
    lz4 = _edit_metadata(shutil.copytree(bags["sqlite3 directory, file compression"], tmp_path / "lz4"),
                         compression_format="lz4")
    _refused(run, model_path, lz4, "compression format 'lz4' is not supported (rosbag2 compresses with zstd)")
    mode = _edit_metadata(shutil.copytree(bags["sqlite3 directory"], tmp_path / "mode"), compression_mode="storage",
                          compression_format="zstd")
    _refused(run, model_path, mode, "compression mode 'storage' is not supported")


def test_a_compressed_sqlite3_bag_is_read_and_a_lone_compressed_file_explained(bags, model_path, run):
    for fmt in ("sqlite3 directory, file compression", "sqlite3 directory, message compression"):
        code, out, err = run(bags[fmt], "--model", model_path, "--no-output")
        assert code == 0 and f"read {2 * N + 1} messages, bag complete" in out, err
    lone = next(bags["sqlite3 directory, file compression"].glob("*.db3.zstd"))
    _refused(run, model_path, lone, "a zstd-compressed file (rosbag2 file compression): open the bag directory")


def test_damaged_metadata_is_refused(bags, tmp_path, model_path, run):
    directory = shutil.copytree(bags["sqlite3 directory"], tmp_path / "bad_yaml")
    (directory / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    _refused(run, model_path, directory, "metadata.yaml: not YAML")
    (directory / "metadata.yaml").write_text("- just\n- a list\n")
    _refused(run, model_path, directory, "not rosbag2 metadata")
    outside = shutil.copytree(bags["mcap directory"], tmp_path / "escape")
    shutil.copy(next(outside.glob("*.mcap")), tmp_path / "elsewhere.mcap")
    for part in outside.glob("*.mcap"):
        part.unlink()
    _edit_metadata(outside, relative_file_paths=["../elsewhere.mcap"])
    _refused(run, model_path, outside, "elsewhere.mcap: missing")  # names resolve inside the directory only


def test_a_ros1_connection_of_an_unknown_type_is_skipped_and_counted(messages, tmp_path, model_path, run):
    thing = ("/thing", "my_robot_msgs/msg/Thing", "int32 x\n", (5).to_bytes(4, "little"), T0)
    bag = samples.write_ros1(tmp_path / "mixed.bag", messages, foreign=[thing, thing[:4] + (T0 + 1,)])
    got, report = read_bag(bag)
    assert report.skipped == {"/thing": 2} and len(got) == 2 * N + 1
    assert any("skipping /thing (my_robot_msgs/msg/Thing): type my_robot_msgs/msg/Thing is not installed" in w
               for w in report.warnings)
    code, out, err = run(bag, "--model", model_path, "--no-output")
    assert code == 0 and "skipped 2 messages of /thing" in out, err


def test_a_ros1_bag_without_index_and_files_that_are_no_bag(bags, tmp_path, model_path, run):
    data = bytearray(bags["ros1"].read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at:at + 8] = bytes(8)  # what a killed rosbag record leaves
    (tmp_path / "killed.bag").write_bytes(bytes(data))
    _refused(run, model_path, tmp_path / "killed.bag", "a ROS 1 bag without its index", "rosbag reindex")
    for name, content, problem in (("x.bag", b"#ROSBAG V1.2\n", "not a ROS 1 bag"),
                                   ("x.db3", b"not sqlite", "not an SQLite database"),
                                   ("x.txt", b"hello", "not a bag (starts with b'hello')")):
        (tmp_path / name).write_bytes(content)
        _refused(run, model_path, tmp_path / name, problem)
    with pytest.raises(BagError, match="no such file or directory"):
        open_bag(tmp_path / "nothing_here")


# -- corrupt message bytes in a well-framed bag ----------------------------------------------------------------------
def _corrupt_bag(path: Path, messages) -> Path:
    """Write a complete, CRC-correct bag whose /joint_states and /fault_truth carry bytes that are no such message."""
    from fault_monitor.bag import BagWriter

    garbage = [b"\x00\x01\x00\x00" + bytes(range(7)),                       # ends inside the stamp
               b"\x00\x01\x00\x00" + bytes(8) + b"\x00\x00\x00\xf0" + bytes(40),  # frame_id of 4 GB
               b"\x00\x07junk" + bytes(30)]                                   # no CDR encapsulation
    with BagWriter(path) as bag:
        for i, (topic, msg, log_time) in enumerate(messages):
            if i % 50 == 7 and topic != "/joint_commands":
                bag.write_raw(topic, type_name_of(msg), garbage[i % 3], log_time)
            else:
                bag.write(topic, msg, log_time)
        bag.write_raw("/fault_truth", "diagnostic_msgs/msg/DiagnosticArray", garbage[1], T0 + N * MS)
    return path


def test_corrupt_message_bytes_are_framed_fine_and_decode_to_none(tmp_path, messages):
    from collections import Counter

    from fault_monitor.bag import decode_message
    from fault_monitor.bag.joint_states import parse_layout

    got, report = read_bag(_corrupt_bag(tmp_path / "corrupt.mcap", messages))
    assert report.complete and len(got) == len(messages) + 1  # the framing is intact: every record is read
    decoded = [decode_message(m.data, m.type_name) for m in got]
    bad = [m for m, d in zip(got, decoded) if d is None]
    corrupted = [i for i, (topic, _, _) in enumerate(messages) if i % 50 == 7 and topic != "/joint_commands"]
    assert {m.topic for m in bad} == {"/joint_states", "/fault_truth"} and len(bad) == len(corrupted) + 1
    rejects = Counter()
    assert all(parse_layout(m.data, rejects) is None for m in bad if m.topic == "/joint_states")
    assert rejects == Counter({"shorter than any JointState": 8, "string length outside the message": 8,
                               "not little-endian CDR": 8})
    with pytest.raises(BagError, match="cannot decode as diagnostic_msgs/msg/DiagnosticArray"):
        bad[-1].decode()


def test_replay_counts_corrupt_messages_instead_of_a_traceback(tmp_path, messages, model_path, run):
    code, out, err = run(_corrupt_bag(tmp_path / "corrupt.mcap", messages), "--model", model_path, "--no-output")
    assert code == 0 and "Traceback" not in err and "RMWError" not in err


def test_a_bag_with_thousands_of_distinct_definitions_is_not_parsed_for_each(tmp_path, messages):
    """Each comparison parses text (milliseconds): a hostile bag may not make the reader parse without end."""
    from mcap.writer import Writer

    from fault_monitor.bag.schema import MAX_DISTINCT_DEFINITIONS

    state = samples.cdr_bytes(messages[1][1])
    with open(tmp_path / "many.mcap", "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="hostile")
        for i in range(2000):
            text = f"# variant {i}\n" + message_definition("sensor_msgs/msg/JointState")
            channel = writer.register_channel(f"/s{i}", "cdr", writer.register_schema("sensor_msgs/msg/JointState",
                                                                                      "ros2msg", text.encode()))
            writer.add_message(channel, T0 + i, state, T0 + i)
        writer.finish()
    got, report = read_bag(tmp_path / "many.mcap")
    assert len(got) == 2000 and report.complete
    assert len(report.warnings) == 2000 - MAX_DISTINCT_DEFINITIONS
    assert "holds more than 64 distinct definitions" in report.warnings[0]
