"""The one MCAP bag reader: messages in file order, also from truncated or damaged files.

    reader = BagReader("run.mcap", topics=["/joint_states"])
    for m in reader:                      # BagMessage(topic, type_name, log_time_ns, ..., data)
        msg = m.decode()                  # rclpy message
    print(reader.report.describe())       # what was read, skipped and lost, and where

A bag cut short (the recorder was killed, the disk filled) or damaged (a flipped bit in a
chunk) is read up to where it breaks, and past a damaged chunk when the record framing
survives (or the summary's chunk index says where the next chunk starts). Nothing is
lost silently: `ReadReport` counts per topic what was yielded, what was skipped (a schema
this installation cannot decode: named in a warning) and what is known to be lost (from
the message indexes that follow a damaged chunk, or the summary's statistics), lists each
damage with its byte offset and length, and counts messages whose log time runs backwards.
Warnings and damage also go to the logger `fault_monitor.bag.reader`. Only input that is
no MCAP file at all (empty, wrong magic, unreadable) raises BagError.
`python -m fault_monitor.bag BAG...` prints the report of each bag.
"""

from __future__ import annotations

import logging
import mmap
import struct
import sys
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import zstandard

from fault_monitor.bag import rosbag2
from fault_monitor.bag.errors import BagError
from fault_monitor.ros.msg_types import MessageTypeError, message_class, message_definition

logger = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_U16 = struct.Struct("<H").unpack_from
_U32 = struct.Struct("<I").unpack_from
_U64 = struct.Struct("<Q").unpack_from
_RECORD = struct.Struct("<BQ").unpack_from
_MESSAGE = struct.Struct("<HIQQ").unpack_from
_CHUNK_FIXED = struct.Struct("<QQQI").unpack_from
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
OPCODES = {0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message", 0x06: "chunk",
           0x07: "message index", 0x08: "chunk index", 0x09: "attachment", 0x0A: "attachment index",
           0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", 0x0F: "data end"}
_MAX_RATIO = 200  # a chunk claiming to inflate more than this is damaged, not compressed


@dataclass(frozen=True)
class Damage:
    """A stretch of the file that could not be used."""

    offset: int   # byte offset in the file where it starts
    length: int   # bytes lost (0: the file just ends there)
    what: str


@dataclass
class ChannelInfo:
    """A channel (topic) of the bag and whether this installation can decode it."""

    id: int
    topic: str
    type_name: str
    message_encoding: str
    schema_encoding: str
    qos: list[dict]              # offered QoS profiles, rosbag2 mappings (fault_monitor.bag.rosbag2)
    type_hash: str
    decodable: bool
    reason: str = ""             # why not decodable


class BagMessage(NamedTuple):
    """One message as stored: raw CDR bytes plus where and when."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    offset: int                  # file offset of the record (or of the chunk holding it)

    def decode(self):
        """The rclpy message (BagError if the bytes do not decode as type_name)."""
        from rclpy.serialization import deserialize_message

        try:
            return deserialize_message(self.data, message_class(self.type_name))
        except (MessageTypeError, RuntimeError, ValueError, TypeError) as exc:
            raise BagError(f"{self.topic} message at offset {self.offset}: cannot decode as {self.type_name} "
                           f"({exc})") from None


@dataclass
class ReadReport:
    """What reading a bag gave, skipped and lost (filled while iterating, final at the end)."""

    path: str
    file_size: int = 0
    profile: str = ""
    library: str = ""
    complete: bool = False                 # data end, summary and footer found and consistent
    finished: bool = False                 # the reader reached the end of what it could read
    messages: dict[str, int] = field(default_factory=dict)   # yielded, per topic
    skipped: dict[str, int] = field(default_factory=dict)    # not decodable here, per topic
    lost: dict[str, int] = field(default_factory=dict)       # known lost to damage, per topic
    non_monotonic: int = 0                 # yielded messages with a log time before their predecessor's
    damage: list[Damage] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # metadata records by name (last wins)
    start_ns: int | None = None            # log time range of the yielded messages
    end_ns: int | None = None

    @property
    def message_count(self) -> int:
        return sum(self.messages.values())

    @property
    def bytes_lost(self) -> int:
        return sum(d.length for d in self.damage)

    @property
    def error(self) -> str | None:
        return self.damage[0].what if self.damage else None

    @property
    def ok(self) -> bool:
        return self.complete and not self.damage and not self.skipped

    def rosbag2_metadata(self) -> dict | None:
        """The bag's rosbag2 BagMetadata (from its `rosbag2` metadata record), if it has one."""
        record = self.metadata.get(rosbag2.METADATA_NAME)
        if not record or rosbag2.METADATA_KEY not in record:
            return None
        return rosbag2.parse_serialized_metadata(record[rosbag2.METADATA_KEY])

    def describe(self) -> str:
        span = "" if self.start_ns is None else f", {(self.end_ns - self.start_ns) / 1e9:.3f} s of log time"
        lines = [f"{self.path}: {self.file_size} bytes, {'complete' if self.complete else 'INCOMPLETE'}, "
                 f"{self.message_count} messages read{span}"]
        for topic in sorted(set(self.messages) | set(self.skipped) | set(self.lost)):
            parts = [f"{self.messages.get(topic, 0)} read"]
            if self.skipped.get(topic):
                parts.append(f"{self.skipped[topic]} skipped")
            if self.lost.get(topic):
                parts.append(f"{self.lost[topic]} lost")
            lines.append(f"  {topic}: {', '.join(parts)}")
        if self.non_monotonic:
            lines.append(f"  {self.non_monotonic} messages with a log time earlier than the one before")
        for d in self.damage:
            lines.append(f"  damage at byte {d.offset} ({d.length} bytes lost): {d.what}")
        lines.extend(f"  warning: {w}" for w in self.warnings)
        return "\n".join(lines)


@dataclass
class _Summary:
    start: int
    footer_offset: int
    chunk_starts: list[int]
    chunk_lengths: dict[int, int]
    channel_counts: dict[int, int] | None
    schemas: dict[int, tuple[str, str, bytes]]
    channels: list[tuple[int, int, str, str, dict[str, str]]]


def _string(body, p: int) -> tuple[str, int]:
    (n,) = _U32(body, p)
    end = p + 4 + n
    if end > len(body):
        raise ValueError("string runs past its record")
    return bytes(body[p + 4:end]).decode("utf-8"), end


def _string_map(body, p: int) -> tuple[dict[str, str], int]:
    (n,) = _U32(body, p)
    end = p + 4 + n
    if end > len(body):
        raise ValueError("map runs past its record")
    out: dict[str, str] = {}
    q = p + 4
    while q < end:
        key, q = _string(body, q)
        value, q = _string(body, q)
        out[key] = value
    return out, end


def _parse_schema(body) -> tuple[int, str, str, bytes]:
    (sid,) = _U16(body, 0)
    name, p = _string(body, 2)
    encoding, p = _string(body, p)
    (n,) = _U32(body, p)
    if p + 4 + n > len(body):
        raise ValueError("schema data runs past its record")
    return sid, name, encoding, bytes(body[p + 4:p + 4 + n])


def _parse_channel(body) -> tuple[int, int, str, str, dict[str, str]]:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, p = _string(body, 4)
    encoding, p = _string(body, p)
    metadata, _ = _string_map(body, p)
    return cid, sid, topic, encoding, metadata


class BagReader:
    """Iterate a bag's messages in file order; `report` says what was read and lost."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None) -> None:
        self.path = Path(path)
        self.report = ReadReport(path=str(self.path))
        self._wanted = set(topics) if topics is not None else None
        try:
            with open(self.path, "rb") as f:
                size = f.seek(0, 2)
                if size == 0:
                    raise BagError(f"{self.path}: empty file, not an MCAP bag")
                self._buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot read ({exc.strerror})") from None
        self.report.file_size = size
        if self._buf[:8] != MAGIC:
            head = bytes(self._buf[:8])
            self._buf.close()
            raise BagError(f"{self.path}: not an MCAP file (starts with {head!r}, expected {MAGIC!r})")
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self._seen: dict[int, int] = {}
        self._skip_warned: set[int] = set()
        self._last_log_time = -1
        self._iterated = False
        self._summary = self._read_summary()
        if self._summary is not None:
            self._schemas.update(self._summary.schemas)
            for channel in self._summary.channels:
                self._add_channel(*channel)

    # -- summary -----------------------------------------------------------------------
    def _read_summary(self) -> _Summary | None:
        buf, size = self._buf, self.report.file_size
        footer_offset = size - 8 - _FOOTER_SIZE
        if footer_offset < 8 or buf[size - 8:] != MAGIC or buf[footer_offset] != 0x02:
            return None
        summary_start, offset_start, crc = struct.unpack_from("<QQI", buf, footer_offset + 9)
        if summary_start == 0:
            return None
        if not 8 <= summary_start <= footer_offset:
            self._damage(footer_offset, 0, f"footer points the summary at byte {summary_start}, outside the file")
            return None
        if crc and zlib.crc32(buf[summary_start:footer_offset + 1 + 8 + 16]) != crc:
            self._damage(summary_start, footer_offset - summary_start, "summary section fails its CRC")
            return None
        summary = _Summary(summary_start, footer_offset, [], {}, None, {}, [])
        p = summary_start
        try:
            while p < footer_offset:
                op, length = _RECORD(buf, p)
                body = buf[p + 9:p + 9 + length]
                if op == 0x03:
                    sid, name, encoding, data = _parse_schema(body)
                    summary.schemas[sid] = (name, encoding, data)
                elif op == 0x04:
                    summary.channels.append(_parse_channel(body))
                elif op == 0x0B:
                    (n,) = _U32(body, 42)
                    summary.channel_counts = dict(struct.iter_unpack("<HQ", body[46:46 + n]))
                elif op == 0x08:
                    start, chunk_length = struct.unpack_from("<QQ", body, 16)
                    summary.chunk_starts.append(start)
                    summary.chunk_lengths[start] = chunk_length
                p += 9 + length
        except (struct.error, ValueError, UnicodeDecodeError) as exc:
            self._damage(p, footer_offset - p, f"summary record at byte {p} is unreadable ({exc})")
            return None
        summary.chunk_starts.sort()
        return summary

    # -- channels ----------------------------------------------------------------------
    def _add_channel(self, cid: int, sid: int, topic: str, encoding: str, metadata: dict[str, str]) -> None:
        if cid in self.channels:
            return
        schema = self._schemas.get(sid)
        type_name, schema_encoding, reason = "", "", ""
        if sid == 0:
            reason = "the channel has no schema"
        elif schema is None:
            reason = f"its schema (id {sid}) is not in the file"
        else:
            type_name, schema_encoding, text = schema
            if encoding != rosbag2.MESSAGE_ENCODING:
                reason = f"message encoding {encoding!r} is not CDR"
            elif schema_encoding not in (rosbag2.SCHEMA_ENCODING, "ros2idl"):
                reason = f"schema encoding {schema_encoding!r} is not a ROS 2 schema"
            else:
                try:
                    message_class(type_name)
                except MessageTypeError:
                    reason = f"type {type_name} is not installed here"
                else:
                    if schema_encoding == rosbag2.SCHEMA_ENCODING and text.decode("utf-8", "replace") \
                            != message_definition(type_name):
                        self._warn(f"{topic}: the bag's definition of {type_name} differs from the installed "
                                   "one; its messages may not decode")
        try:
            qos = rosbag2.parse_qos_yaml(metadata.get(rosbag2.QOS_KEY, ""))
        except rosbag2.Rosbag2FormatError as exc:
            self._warn(f"{topic}: {exc}")
            qos = []
        self.channels[cid] = ChannelInfo(cid, topic, type_name, encoding, schema_encoding, qos,
                                         metadata.get(rosbag2.TYPE_HASH_KEY, ""), not reason, reason)

    def topics(self) -> dict[str, ChannelInfo]:
        """Channels known so far by topic (all of them for a complete bag, before iterating)."""
        return {c.topic: c for c in self.channels.values()}

    # -- reporting ---------------------------------------------------------------------
    def _warn(self, text: str) -> None:
        text = f"{self.path}: {text}"
        self.report.warnings.append(text)
        logger.warning(text)

    def _damage(self, offset: int, length: int, what: str) -> None:
        self.report.damage.append(Damage(offset, length, what))
        logger.warning("%s: byte %d: %s", self.path, offset, what)

    # -- messages ----------------------------------------------------------------------
    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def messages(self) -> Iterator[BagMessage]:
        """Messages in file order (once per reader)."""
        if self._iterated:
            raise BagError(f"{self.path}: a BagReader iterates once; make a new one")
        self._iterated = True
        try:
            yield from self._scan()
            self._finish()
        finally:
            self.report.finished = True

    def _next_chunk_after(self, pos: int) -> int | None:
        if self._summary is None:
            return None
        for start in self._summary.chunk_starts:
            if start > pos:
                return start
        return None

    def _scan(self) -> Iterator[BagMessage]:
        buf, size = self._buf, self.report.file_size
        limit = self._summary.start if self._summary is not None else size
        pos = 8
        damaged_chunk: dict[int, int] | None = None  # per channel: yielded from the last damaged chunk
        data_end = False
        while pos < limit:
            if pos + 9 > size:
                self._damage(pos, size - pos, f"file ends inside a record header ({size - pos} of 9 bytes)")
                return
            op, length = _RECORD(buf, pos)
            end = pos + 9 + length
            bad = op not in OPCODES or end > limit
            if not bad and self._summary is not None and op == 0x06 and pos in self._summary.chunk_lengths:
                bad = self._summary.chunk_lengths[pos] != 9 + length
            if bad:
                resume = self._next_chunk_after(pos)
                if end > size and op in OPCODES and resume is None:
                    self._damage(pos, size - pos, f"file ends inside a {OPCODES[op]} record "
                                 f"({size - pos} of {9 + length} bytes): truncated (or its length is damaged)")
                    return
                if resume is None:
                    self._damage(pos, limit - pos, f"record framing lost (opcode 0x{op:02x}, length {length}); "
                                 "the rest of the file cannot be located without a summary")
                    return
                self._damage(pos, resume - pos, f"record framing lost (opcode 0x{op:02x}, length {length}); "
                             f"resuming at the next indexed chunk (byte {resume})")
                pos, damaged_chunk = resume, None
                continue
            body = buf[pos + 9:end]
            if op == 0x06:
                damaged_chunk = yield from self._read_chunk(pos, body)
            elif op == 0x05:
                message = self._message(body, 0, len(body), pos)
                if message is not None:
                    yield message
            elif op == 0x07:
                if damaged_chunk is not None:
                    self._count_lost_from_index(body, damaged_chunk)
            else:
                try:
                    self._other_record(op, body, pos)
                except (struct.error, ValueError, UnicodeDecodeError) as exc:
                    self._damage(pos, end - pos, f"{OPCODES[op]} record is unreadable ({exc})")
                if op == 0x0F:
                    data_end = True
                    break
                if op == 0x02:
                    break
            pos = end
        if self._summary is None:
            if not data_end:
                self._damage(pos, 0, "file ends without data end, summary and footer: the writer did not "
                             "finish (killed?); everything before this byte was read")
            elif pos < size:
                self._damage(pos, 0, "data end found but no valid footer: the summary is missing")
        elif not data_end:
            self._warn("no data end record before the summary")

    def _other_record(self, op: int, body, pos: int) -> None:
        if op == 0x03:
            sid, name, encoding, data = _parse_schema(body)
            self._schemas.setdefault(sid, (name, encoding, data))
        elif op == 0x04:
            self._add_channel(*_parse_channel(body))
        elif op == 0x0C:
            name, p = _string(body, 0)
            self.report.metadata[name], _ = _string_map(body, p)
        elif op == 0x01:
            self.report.profile, p = _string(body, 0)
            self.report.library, _ = _string(body, p)
            if self.report.profile != rosbag2.PROFILE:
                self._warn(f"profile {self.report.profile!r}, not {rosbag2.PROFILE!r}: not a ROS 2 bag?")

    def _read_chunk(self, pos: int, body) -> Iterator[BagMessage]:
        """Yield a chunk's messages; returns per-channel yield counts if the chunk is damaged, else None."""
        length = 9 + len(body)
        try:
            _, _, raw_size, crc = _CHUNK_FIXED(body, 0)
            compression, p = _string(body, 28)
            (n,) = _U64(body, p)
            if p + 8 + n > len(body):
                raise ValueError(f"its data ({n} bytes) runs past the record")
            data = body[p + 8:p + 8 + n]
            if raw_size > _MAX_RATIO * max(n, 1) + (1 << 20):
                raise ValueError(f"implausible uncompressed size {raw_size} for {n} bytes")
            if compression == "zstd":
                raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=raw_size)
            elif compression == "":
                raw = bytes(data)
            elif compression == "lz4":
                try:
                    import lz4.frame
                except ImportError:
                    raise ValueError("lz4 compression, and the lz4 package is not installed") from None
                raw = lz4.frame.decompress(bytes(data))
            else:
                raise ValueError(f"unknown compression {compression!r}")
            if len(raw) != raw_size:
                raise ValueError(f"inflates to {len(raw)} bytes, the record says {raw_size}")
            if crc and zlib.crc32(raw) != crc:
                raise ValueError("fails its CRC")
        except (struct.error, ValueError, UnicodeDecodeError, zstandard.ZstdError) as exc:
            self._damage(pos, length, f"chunk of {length} bytes is damaged: {exc}")
            return {}
        yielded: dict[int, int] = {}
        q, end = 0, len(raw)
        while q < end:
            if q + 9 > end:
                self._damage(pos, length, f"chunk: record at +{q} is cut off")
                return yielded
            op, rec_len = _RECORD(raw, q)
            nxt = q + 9 + rec_len
            if op not in OPCODES or nxt > end:
                self._damage(pos, length, f"chunk: record framing lost at +{q} (opcode 0x{op:02x})")
                return yielded
            if op == 0x05:
                message = self._message(raw, q + 9, nxt, pos)
                if message is not None:
                    cid = _U16(raw, q + 9)[0]
                    yielded[cid] = yielded.get(cid, 0) + 1
                    yield message
            elif op in (0x03, 0x04):
                try:
                    self._other_record(op, raw[q + 9:nxt], pos)
                except (struct.error, ValueError, UnicodeDecodeError) as exc:
                    self._damage(pos, length, f"chunk: {OPCODES[op]} record at +{q} is unreadable ({exc})")
                    return yielded
            q = nxt
        return None

    def _count_lost_from_index(self, body, yielded: dict[int, int]) -> None:
        """A message index after a damaged chunk says how many messages per channel it held."""
        try:
            (cid,) = _U16(body, 0)
            (n,) = _U32(body, 2)
        except struct.error:
            return
        missing = n // 16 - yielded.get(cid, 0)
        channel = self.channels.get(cid)
        if missing > 0:
            topic = channel.topic if channel is not None else f"<channel {cid}>"
            if self._wanted is None or topic in self._wanted or channel is None:
                self.report.lost[topic] = self.report.lost.get(topic, 0) + missing
            self._seen[cid] = self._seen.get(cid, 0) + missing  # accounted for: not double counted later

    def _message(self, raw, start: int, end: int, offset: int) -> BagMessage | None:
        if end - start < 22:
            self._damage(offset, 0, f"message record of {end - start} bytes is shorter than its header")
            return None
        cid, sequence, log_time, publish_time = _MESSAGE(raw, start)
        self._seen[cid] = self._seen.get(cid, 0) + 1
        channel = self.channels.get(cid)
        report = self.report
        if channel is None:
            topic = f"<channel {cid}>"
            if cid not in self._skip_warned:
                self._skip_warned.add(cid)
                self._warn(f"messages on channel {cid}, which the file never defines: skipped")
            report.skipped[topic] = report.skipped.get(topic, 0) + 1
            return None
        topic = channel.topic
        if self._wanted is not None and topic not in self._wanted:
            return None
        if not channel.decodable:
            if cid not in self._skip_warned:
                self._skip_warned.add(cid)
                self._warn(f"skipping {topic} ({channel.type_name or 'no type'}): {channel.reason}")
            report.skipped[topic] = report.skipped.get(topic, 0) + 1
            return None
        report.messages[topic] = report.messages.get(topic, 0) + 1
        if log_time < self._last_log_time:
            report.non_monotonic += 1
        self._last_log_time = log_time
        if report.start_ns is None or log_time < report.start_ns:
            report.start_ns = log_time
        if report.end_ns is None or log_time > report.end_ns:
            report.end_ns = log_time
        return BagMessage(topic, channel.type_name, log_time, publish_time, sequence, bytes(raw[start + 22:end]),
                          offset)

    def _finish(self) -> None:
        """Compare with the summary's statistics: what the writer wrote that we did not see is lost."""
        summary = self._summary
        if summary is not None and summary.channel_counts is not None:
            for cid, expected in summary.channel_counts.items():
                missing = expected - self._seen.get(cid, 0)
                channel = self.channels.get(cid)
                topic = channel.topic if channel is not None else f"<channel {cid}>"
                if missing > 0 and (self._wanted is None or topic in self._wanted):
                    self.report.lost[topic] = self.report.lost.get(topic, 0) + missing
        self.report.complete = summary is not None and not self.report.damage

    def close(self) -> None:
        self._buf.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> tuple[list[BagMessage], ReadReport]:
    """All messages of a bag in memory, with the report (small bags, tests, tools)."""
    with BagReader(path, topics) as reader:
        messages = list(reader)
        return messages, reader.report


def main(argv: list[str] | None = None) -> int:
    """`python -m fault_monitor.bag BAG...`: what `ros2 bag info` would say, plus damage.

    Exit status 0: every bag complete and undamaged; 2: some bag incomplete, damaged or
    with skipped topics; 1: some file is no MCAP bag at all."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m fault_monitor.bag", description=main.__doc__)
    parser.add_argument("bags", nargs="+", type=Path)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    status = 0
    for path in args.bags:
        try:
            _, report = read_bag(path)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
            continue
        print(report.describe())
        status = status or (0 if report.ok else 2)
    return status
