"""The one MCAP bag writer: every tool that writes a bag (record, generate_bags, replay) uses it.

    with BagWriter("run.mcap") as bag:
        bag.write("/joint_states", msg, log_time_ns)             # rclpy message
        bag.write_raw("/fault_label", "diagnostic_msgs/msg/DiagnosticArray", cdr, log_time_ns)

The file follows rosbag2's MCAP conventions (see fault_monitor.bag.rosbag2), so `ros2 bag
info/play` and Foxglove open it with no metadata.yaml beside it. Layout:
  magic, header, rosbag2 metadata (empty), then per topic a schema and a channel record
  (outside chunks, so a damaged chunk cannot take a channel's definition with it), zstd
  chunks each followed by its message indexes, ..., the final rosbag2 metadata, data end,
  summary (schemas, channels, statistics, chunk and metadata indexes, summary offsets),
  footer, magic.
A chunk holds less than `chunk_duration_s` of log time and about `chunk_bytes` of records
(a message that does not fit starts the next one); each closed chunk goes to the OS at
once, and `flush()` closes the open one, so a writer killed (SIGKILL) leaves a file
readable up to its last closed chunk (fault_monitor.bag.reader). write() serializes with
rclpy and zeroes the padding (fault_monitor.bag.cdr): the same messages give the same
bytes. The message hot path packs the record header with one struct call; the rarer
records are built by the `mcap` package's record classes.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, McapRecord, MessageIndex, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC
from rclpy.serialization import serialize_message

from fault_monitor import __version__
from fault_monitor.bag import cdr, rosbag2
from fault_monitor.bag.errors import BagError
from fault_monitor.ros.msg_types import MessageTypeError, message_definition, split_type_name, type_name_of

LIBRARY = f"fault_monitor.bag/{__version__}"
DEFAULT_CHUNK_DURATION_S = 1.0
DEFAULT_CHUNK_BYTES = 4 * 1024 * 1024
DEFAULT_COMPRESSION_LEVEL = 3
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_MAX_TIME = 2 ** 64 - 1


@dataclass
class _Topic:
    channel_id: int
    name: str
    type_name: str
    schema_id: int
    qos: list[dict]
    type_hash: str
    normalize: bool
    count: int = 0
    index: list[tuple[int, int]] = field(default_factory=list)  # (log time, offset in the open chunk)


def normalize_type_name(type_name: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type' (the schema name rosbag2 writes)."""
    package, name = split_type_name(type_name)
    return f"{package}/msg/{name}"


class BagWriter:
    """Writes one MCAP file; see the module doc. Not thread-safe: call it from one thread."""

    def __init__(self, path: str | Path, *, chunk_duration_s: float = DEFAULT_CHUNK_DURATION_S,
                 chunk_bytes: int = DEFAULT_CHUNK_BYTES, compression_level: int = DEFAULT_COMPRESSION_LEVEL,
                 overwrite: bool = False, custom_data: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        if not chunk_duration_s > 0 or chunk_bytes < 1024:
            raise BagError(f"{self.path}: chunk_duration_s must be > 0 and chunk_bytes >= 1024, "
                           f"got {chunk_duration_s} and {chunk_bytes}")
        if not 1 <= compression_level <= 22:
            raise BagError(f"{self.path}: zstd compression level must lie in 1..22, got {compression_level}")
        try:
            self._file = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError:
            raise BagError(f"{self.path}: exists; choose another name or remove it") from None
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create the bag ({exc.strerror})") from None
        self._chunk_ns = int(chunk_duration_s * 1e9)
        self._chunk_bytes = int(chunk_bytes)
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._builder = RecordBuilder()
        self._offset = 0
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, Schema] = {}
        self._channels: list[Channel] = []
        self._chunk = bytearray()
        self._chunk_topics: set[int] = set()
        self._chunk_min = _MAX_TIME
        self._chunk_max = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_count = 0
        self._start = _MAX_TIME
        self._end = 0
        self._closed = False
        self._type_names: dict[type, str] = {}
        self._write_bytes(MCAP0_MAGIC)
        self._emit(Header(profile=rosbag2.PROFILE, library=LIBRARY))
        self._write_rosbag2_metadata()
        self._file.flush()

    # -- topics ------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, qos: Iterable | None = None, type_hash: str | None = None) -> None:
        """Declare a topic (schema + channel).

        `qos`: the publishers' offered profiles (rclpy QoSProfile or rosbag2 mappings; default: the
        offer of a depth-10 publisher). Writing to an undeclared topic declares it with the defaults.
        """
        self._check_open()
        try:
            type_name = normalize_type_name(type_name)
        except MessageTypeError as exc:
            raise BagError(f"{self.path}: {topic}: {exc}") from None
        known = self._topics.get(topic)
        if known is not None:
            if known.type_name != type_name:
                raise BagError(f"{self.path}: topic {topic} already carries {known.type_name}, not {type_name}")
            return
        if not isinstance(topic, str) or not topic.startswith("/") or len(topic) < 2:
            raise BagError(f"{self.path}: topic name {topic!r} must be absolute, e.g. /joint_states")
        try:
            profiles = rosbag2.default_qos() if qos is None else [rosbag2.qos_mapping(q) for q in qos]
        except rosbag2.Rosbag2FormatError as exc:
            raise BagError(f"{self.path}: {topic}: {exc}") from None
        schema = self._schemas.get(type_name)
        if schema is None:
            try:
                text = message_definition(type_name)
            except MessageTypeError as exc:
                raise BagError(f"{self.path}: cannot write {topic}: {exc}") from None
            schema = Schema(id=len(self._schemas) + 1, name=type_name, encoding=rosbag2.SCHEMA_ENCODING,
                            data=text.encode())
            self._schemas[type_name] = schema
            self._emit(schema)
        digest = rosbag2.type_hash(type_name) if type_hash is None else type_hash
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=rosbag2.MESSAGE_ENCODING,
                          schema_id=schema.id,
                          metadata={rosbag2.QOS_KEY: rosbag2.qos_yaml(profiles), rosbag2.TYPE_HASH_KEY: digest})
        self._channels.append(channel)
        self._emit(channel)
        self._topics[topic] = _Topic(channel.id, topic, type_name, schema.id, profiles, digest,
                                     normalize=cdr.supported(type_name))

    @property
    def topics(self) -> dict[str, str]:
        """Map every declared topic to its type name."""
        return {t.name: t.type_name for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return self._message_count

    def count(self, topic: str) -> int:
        t = self._topics.get(topic)
        return t.count if t is not None else 0

    # -- messages ----------------------------------------------------------------------
    def write(self, topic: str, msg, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Serialize an rclpy message (CDR by rclpy, padding zeroed: see bag.cdr) and write it."""
        cls = type(msg)
        type_name = self._type_names.get(cls)
        if type_name is None:
            type_name = self._type_names[cls] = type_name_of(cls)
        t = self._topics.get(topic)
        if t is None or t.type_name != type_name:
            self.add_topic(topic, type_name)
            t = self._topics[topic]
        data = serialize_message(msg)
        if t.normalize:
            try:
                data = cdr.normalize(type_name, data)
            except cdr.CdrError as exc:  # rclpy's bytes not what the type says: never write them silently
                raise BagError(f"{self.path}: {topic}: {exc}") from None
        self._append(t, data, log_time_ns, log_time_ns if publish_time_ns is None else publish_time_ns)

    def write_raw(self, topic: str, type_name: str, data: bytes, log_time_ns: int,
                  publish_time_ns: int | None = None) -> None:
        """Write already serialized CDR bytes as they are (a recorder's wire bytes)."""
        t = self._topics.get(topic)
        if t is None or t.type_name != type_name:
            self.add_topic(topic, type_name)  # declares, accepts 'pkg/Type' for 'pkg/msg/Type', or raises
            t = self._topics[topic]
        self._append(t, data, log_time_ns, log_time_ns if publish_time_ns is None else publish_time_ns)

    def _append(self, t: _Topic, data: bytes, log_time: int, publish_time: int) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")
        if self._chunk_topics and (log_time - self._chunk_min >= self._chunk_ns
                                   or self._chunk_max - log_time >= self._chunk_ns
                                   or len(self._chunk) >= self._chunk_bytes):
            self._close_chunk()  # a chunk holds less than chunk_duration_s of log time
        chunk = self._chunk
        offset = len(chunk)
        try:
            chunk += _MESSAGE_HEADER.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), t.channel_id, t.count + 1,
                                          log_time, publish_time)
        except struct.error:
            raise BagError(f"{self.path}: {t.name}: log/publish time must be integer ns in 0..2^64-1, "
                           f"got {log_time!r}/{publish_time!r}") from None
        chunk += data
        t.count += 1
        t.index.append((log_time, offset))
        self._chunk_topics.add(t.channel_id)
        self._message_count += 1
        if log_time < self._chunk_min:
            self._chunk_min = log_time
        if log_time > self._chunk_max:
            self._chunk_max = log_time

    # -- chunks and records ------------------------------------------------------------
    def _write_bytes(self, data: bytes) -> None:
        self._file.write(data)
        self._offset += len(data)

    def _emit(self, record: McapRecord) -> tuple[int, int]:
        """Write one record outside chunks; returns (offset, length)."""
        record.write(self._builder)
        data = self._builder.end()
        start = self._offset
        self._write_bytes(data)
        return start, len(data)

    def _close_chunk(self) -> None:
        if not self._chunk_topics:
            return
        raw = bytes(self._chunk)
        compressed = self._compressor.compress(raw)
        start, length = self._emit(Chunk(compression="zstd", data=compressed, message_start_time=self._chunk_min,
                                         message_end_time=self._chunk_max, uncompressed_crc=zlib.crc32(raw),
                                         uncompressed_size=len(raw)))
        index_start = self._offset
        offsets: dict[int, int] = {}
        for t in self._topics.values():
            if t.index:
                offsets[t.channel_id], _ = self._emit(MessageIndex(channel_id=t.channel_id, records=t.index))
                t.index = []
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_min, message_end_time=self._chunk_max, chunk_start_offset=start,
            chunk_length=length, message_index_offsets=offsets, message_index_length=self._offset - index_start,
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(raw)))
        self._start = min(self._start, self._chunk_min)
        self._end = max(self._end, self._chunk_max)
        self._chunk = bytearray()
        self._chunk_topics.clear()
        self._chunk_min, self._chunk_max = _MAX_TIME, 0
        self._file.flush()

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and hand everything to the OS."""
        self._check_open()
        self._close_chunk()
        self._file.flush()

    def _rosbag2_topics(self) -> list[dict]:
        return [{"name": t.name, "type": t.type_name, "qos": t.qos, "type_hash": t.type_hash, "count": t.count}
                for t in self._topics.values()]

    def _write_rosbag2_metadata(self) -> None:
        meta = rosbag2.bag_metadata(self.path.name, self._rosbag2_topics(), self._start, self._end, self._custom_data)
        offset, length = self._emit(Metadata(name=rosbag2.METADATA_NAME,
                                             metadata={rosbag2.METADATA_KEY: rosbag2.serialized_metadata(meta)}))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=rosbag2.METADATA_NAME))

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag is closed")

    def close(self) -> None:
        """Write the last chunk, the final rosbag2 metadata, the summary and the footer."""
        if self._closed:
            return
        self._close_chunk()
        self._write_rosbag2_metadata()
        self._emit(DataEnd(data_section_crc=0))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: Iterable[McapRecord]) -> None:
            begin = builder.count
            for record in records:
                record.write(builder)
            if builder.count > begin:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                             group_length=builder.count - begin))

        stats = Statistics(
            message_count=self._message_count, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._start if self._message_count else 0,
            message_end_time=self._end if self._message_count else 0,
            channel_message_counts={t.channel_id: t.count for t in self._topics.values()})
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._write_bytes(summary)
        self._emit(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc))
        self._write_bytes(MCAP0_MAGIC)
        self._closed = True
        self._file.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        # Also on an exception: what was written stays a complete, readable bag.
        self.close()
