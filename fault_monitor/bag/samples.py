"""Bags of every format the readers accept, written from rclpy messages (tests, fuzzing, benches).

    messages = [(topic, rclpy_msg, log_time_ns), ...]
    write_mcap(path, messages)                       # the project's writer (BagWriter)
    write_mcap_library(path, messages)               # the mcap package's writer, rosbags-style definitions
    write_mcap_directory(path, messages, parts=2)    # rosbag2 directory of project-written MCAP files + metadata.yaml
    write_rosbags_directory(path, messages, "sqlite3", compression="file")   # rosbags' rosbag2 writer
    write_ros1(path, messages)                       # rosbags' ROS 1 writer (Header.seq filled in)

Each writer is the real one of its format: the project's BagWriter, or rosbags' rosbag2 and
ROS 1 writers with their own definition text, so a reader is tested against the bytes
other tools write.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import yaml
from rclpy.serialization import serialize_message

from fault_monitor.bag import cdr, rosbag2
from fault_monitor.bag.writer import BagWriter
from fault_monitor.ros.msg_types import type_name_of

Messages = Sequence[tuple[str, object, int]]
HEADER = "std_msgs/msg/Header"


def cdr_bytes(msg) -> bytes:
    """Return rclpy's CDR of a message, padding zeroed and trailing slack cut (what the project's writer stores)."""
    return cdr.normalize(type_name_of(msg), serialize_message(msg))


def write_mcap(path: Path, messages: Messages, chunk_duration_s: float = 1.0) -> Path:
    with BagWriter(path, chunk_duration_s=chunk_duration_s) as bag:
        for topic, msg, log_time in messages:
            bag.write(topic, msg, log_time)
    return path


def write_mcap_library(path: Path, messages: Messages, definitions: str = "rosbags", compression: str = "zstd",
                       chunk_size: int = 4096) -> Path:
    """Write an MCAP file with the `mcap` package's writer, as other tools write them.

    definitions "rosbags": schema text in rosbags' style (no comments, `std_msgs/Header`); "installed": the
    installed .msg text; or any other text, used for every schema (a really different definition).
    """
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    from fault_monitor.ros.msg_types import message_definition

    store = get_typestore(Stores.ROS2_JAZZY)
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
        writer.start(profile=rosbag2.PROFILE, library="mcap-python sample")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, msg, log_time in messages:
            type_name = type_name_of(msg)
            if type_name not in schemas:
                text = (store.generate_msgdef(type_name)[0] if definitions == "rosbags"
                        else message_definition(type_name) if definitions == "installed" else definitions)
                schemas[type_name] = writer.register_schema(type_name, rosbag2.SCHEMA_ENCODING, text.encode())
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, rosbag2.MESSAGE_ENCODING, schemas[type_name],
                                                          {rosbag2.QOS_KEY: rosbag2.qos_yaml(rosbag2.default_qos())})
            writer.add_message(channels[topic], log_time, cdr_bytes(msg), log_time)
        writer.finish()
    return path


def write_mcap_directory(path: Path, messages: Messages, parts: int = 1) -> Path:
    """Write a rosbag2 directory: `parts` MCAP files and metadata.yaml.

    The files are split by message count, as rosbag2 splits by size.
    """
    path.mkdir(parents=True)
    bounds = np.linspace(0, len(messages), parts + 1).astype(int)
    files = []
    for i in range(parts):
        name = f"{path.name}_{i}.mcap"
        write_mcap(path / name, messages[bounds[i]:bounds[i + 1]])
        files.append((name, messages[bounds[i]:bounds[i + 1]]))
    write_metadata(path, "mcap", files)
    return path


def write_metadata(path: Path, storage: str, files: Iterable[tuple[str, Messages]]) -> Path:
    """metadata.yaml (rosbag2 v9) for storage files holding these messages, in this order."""
    files = list(files)
    everything = [m for _, part in files for m in part]
    topics: dict[str, dict] = {}
    for topic, msg, _ in everything:
        entry = topics.setdefault(topic, {"name": topic, "type": type_name_of(msg), "qos": rosbag2.default_qos(),
                                          "type_hash": rosbag2.type_hash(type_name_of(msg)), "count": 0})
        entry["count"] += 1
    times = [t for _, _, t in everything] or [0]
    info = rosbag2.bag_metadata(files[0][0], list(topics.values()), min(times), max(times))
    info["storage_identifier"] = storage
    info["relative_file_paths"] = [name for name, _ in files]
    info["files"] = [{"path": name, "starting_time": {"nanoseconds_since_epoch": min(t for _, _, t in part)},
                      "duration": {"nanoseconds": max(t for _, _, t in part) - min(t for _, _, t in part)},
                      "message_count": len(part)} for name, part in files if part]
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
    return path


def write_rosbags_directory(path: Path, messages: Messages, storage: str = "sqlite3",
                            compression: str | None = None) -> Path:
    """Write a rosbag2 directory with rosbags (storage sqlite3 or mcap; compression None, 'file' or 'message')."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
    if compression:
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    writer.open()
    connections: dict[str, object] = {}
    try:
        for topic, msg, log_time in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, type_name_of(msg), typestore=store)
            writer.write(connections[topic], log_time, cdr_bytes(msg))
    finally:
        writer.close()
    return path


def write_ros1(path: Path, messages: Messages, foreign: Iterable[tuple[str, str, str, bytes, int]] = (),
               compression: str | None = None) -> Path:
    """Write a ROS 1 bag of the same messages (ROS 1 definitions, Header.seq counting up per topic).

    foreign: (topic, ROS 1 type as pkg/msg/Type, its definition, ROS 1 bytes, log time) of types unknown to ROS 2.
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    writer = Writer(path)
    if compression:
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    writer.open()
    connections: dict[str, object] = {}
    try:
        for topic, type_name, definition, data, log_time in foreign:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, type_name, msgdef=definition, md5sum="0" * 32)
            writer.write(connections[topic], log_time, data)
        for seq, (topic, msg, log_time) in enumerate(messages):
            type_name = type_name_of(msg)
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, type_name, typestore=store)
            writer.write(connections[topic], log_time,
                         store.serialize_ros1(_ros1_object(store, type_name, msg, seq), type_name))
    finally:
        writer.close()
    return path


def _ros1_object(store, type_name: str, msg, seq: int):
    """Return the rosbags ROS 1 message with the fields of an rclpy message (Header.seq = seq)."""
    from rosbags.typesys.base import Nodetype

    values = {}
    for name, desc in store.fielddefs[type_name][1]:
        if type_name == HEADER and name == "seq":
            values[name] = seq
            continue
        value = getattr(msg, name)
        kind, detail = desc
        if kind == Nodetype.NAME:
            value = _ros1_object(store, detail, value, seq)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            element = detail[0]
            if element[0] == Nodetype.NAME:
                value = [_ros1_object(store, element[1], v, seq) for v in value]
            elif element[1][0] != "string":
                value = np.asarray(value, dtype="uint8" if element[1][0] in ("byte", "char") else element[1][0])
        elif isinstance(value, bytes):  # rclpy's byte fields (DiagnosticStatus.level)
            value = value[0]
        values[name] = value
    return store.types[type_name](**values)
