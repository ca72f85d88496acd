"""The project's MCAP bag reader: messages in file order, also from truncated or damaged files.

    reader = BagReader("run.mcap", topics=["/joint_states"])
    for m in reader:                      # BagMessage(topic, type_name, log_time_ns, ..., data)
        msg = m.decode()                  # rclpy message
    print(reader.report.describe())       # what was read, skipped and lost, and where

A bag cut short (the recorder was killed, the disk filled) or damaged (a flipped bit in a
chunk) is read up to where it breaks, and past a damaged chunk when the record framing
survives (or the summary's chunk index says where the next chunk starts: fault_monitor.bag.
stream). Nothing is lost silently: `ReadReport` counts per topic what was yielded, what was
skipped (a schema this installation cannot decode: named in a warning) and what is known to
be lost (from the message indexes that follow a damaged chunk, or the summary's statistics),
lists each damage with its byte offset and length, and counts messages whose log time runs
backwards. Only input that is no MCAP file at all (empty, wrong magic, unreadable) raises
BagError. Other formats: fault_monitor.bag.formats.open_bag.
"""

from __future__ import annotations

import mmap
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from fault_monitor.bag import rosbag2
from fault_monitor.bag.errors import BagError
from fault_monitor.bag.records import (MAGIC, MESSAGE, MESSAGE_HEADER_SIZE, OP_CHANNEL, OP_CHUNK, OP_HEADER,
                                       OP_MESSAGE, OP_MESSAGE_INDEX, OP_METADATA, OP_SCHEMA, OPCODES, PARSE_ERRORS,
                                       U16, U32, RecordError, inflate_chunk, parse_channel, parse_header,
                                       parse_metadata, parse_schema, read_summary)
from fault_monitor.bag.report import BagMessage, ChannelInfo, ReadReport
from fault_monitor.bag.schema import DefinitionBudget, channel_check
from fault_monitor.bag.stream import Record, chunk_records, data_records

# A message's bytes before they are handed out (rosbag2's per-message compression); raises ValueError
Transform = Callable[[bytes], bytes]


class StorageReader:
    """Share what the readers of one storage file do: the topic filter, counting, one pass, the report.

    A subclass fills `channels`, yields the messages from `_scan`, closes its file in `close`
    and counts in `_finish` what it knows was written but did not see.
    """

    storage = "mcap"

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None, *,
                 transform: Transform | None = None) -> None:
        self.path = Path(path)
        self.report = ReadReport(path=str(self.path), storage=self.storage)
        self._wanted = set(topics) if topics is not None else None
        self._transform = transform
        self.channels: dict[int, ChannelInfo] = {}
        self._seen: dict[int, int] = {}    # messages per channel id met, handed out or not
        self._warned: set[int] = set()
        self._iterated = False
        self._definitions = DefinitionBudget()

    def topics(self) -> dict[str, ChannelInfo]:
        """Return the channels known so far by topic (all of them for a complete bag, before iterating)."""
        return {c.topic: c for c in self.channels.values()}

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def messages(self) -> Iterator[BagMessage]:
        """Yield the messages in the storage's order (once per reader)."""
        if self._iterated:
            raise BagError(f"{self.path}: a bag reader iterates once; make a new one")
        self._iterated = True
        try:
            yield from self._scan()
            self._finish()
        finally:
            self.report.finished = True

    def _scan(self) -> Iterator[BagMessage]:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError

    def _wanted_and_decodable(self, cid: int, channel: ChannelInfo) -> bool:
        """Check a message's channel: one of the topics asked for, and decodable (else counted skipped)."""
        topic = channel.topic
        if self._wanted is not None and topic not in self._wanted:
            return False
        if not channel.decodable:
            self._warn_once(cid, f"skipping {topic} ({channel.type_name or 'no type'}): {channel.reason}")
            self.report.count("skipped", topic)
            return False
        return True

    def _unusable(self, cid: int, topic: str, exc: ValueError) -> None:
        self._warn_once(cid, f"{topic}: a message's bytes are unusable ({exc}): counted lost")
        self.report.count("lost", topic)

    def _count_missing(self, expected: dict[int, int]) -> None:
        """Count as lost what the file says each channel holds and the reader did not see."""
        for cid, n in expected.items():
            missing = n - self._seen.get(cid, 0)
            channel = self.channels.get(cid)
            topic = channel.topic if channel is not None else f"<channel {cid}>"
            if missing > 0 and (self._wanted is None or topic in self._wanted):
                self.report.count("lost", topic, missing)

    def _warn_once(self, cid: int, text: str) -> None:
        if cid not in self._warned:
            self._warned.add(cid)
            self.report.warn(text)

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BagReader(StorageReader):
    """Iterate an MCAP bag's messages in file order; `report` says what was read and lost."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None, *,
                 transform: Transform | None = None) -> None:
        super().__init__(path, topics, transform=transform)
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
        self._summary = read_summary(self._buf, size, self.report.add_damage)
        if self._summary is not None:
            self._schemas.update(self._summary.schemas)
            for channel in self._summary.channels:
                self._add_channel(*channel)

    # -- channels ----------------------------------------------------------------------
    def _add_channel(self, cid: int, sid: int, topic: str, encoding: str, metadata: dict[str, str]) -> None:
        if cid in self.channels:
            return
        schema = self._schemas.get(sid)
        type_name, schema_encoding, warning = "", "", ""
        if sid == 0:
            reason = "the channel has no schema"
        elif schema is None:
            reason = f"its schema (id {sid}) is not in the file"
        else:
            type_name, schema_encoding, text = schema
            reason, warning = channel_check(topic, type_name, encoding, schema_encoding, text, self._definitions)
        if warning:
            self.report.warn(warning)
        try:
            qos = rosbag2.parse_qos_yaml(metadata.get(rosbag2.QOS_KEY, ""))
        except rosbag2.Rosbag2FormatError as exc:
            self.report.warn(f"{topic}: {exc}")
            qos = []
        self.channels[cid] = ChannelInfo(cid, topic, type_name, encoding, schema_encoding, qos,
                                         metadata.get(rosbag2.TYPE_HASH_KEY, ""), not reason, reason)

    # -- messages ----------------------------------------------------------------------
    def _scan(self) -> Iterator[BagMessage]:
        damaged_chunk: dict[int, int] | None = None  # per channel: yielded from the last damaged chunk
        buf = self._buf
        for record in data_records(buf, self.report.file_size, self._summary, self.report.add_damage,
                                   self.report.warn):
            if record.op == OP_CHUNK:
                damaged_chunk = yield from self._read_chunk(record, buf[record.start:record.end])
            elif record.op == OP_MESSAGE:
                message = self._message(buf, record.start, record.end, record.offset)
                if message is not None:
                    yield message
            elif record.op == OP_MESSAGE_INDEX:
                if damaged_chunk is not None:
                    self._count_lost_from_index(buf[record.start:record.end], damaged_chunk)
            else:
                try:
                    self._other_record(record.op, buf[record.start:record.end])
                except PARSE_ERRORS as exc:
                    self.report.add_damage(record.offset, record.end - record.offset,
                                           f"{OPCODES[record.op]} record is unreadable ({exc})")

    def _other_record(self, op: int, body) -> None:
        if op == OP_SCHEMA:
            sid, name, encoding, data = parse_schema(body)
            self._schemas.setdefault(sid, (name, encoding, data))
        elif op == OP_CHANNEL:
            self._add_channel(*parse_channel(body))
        elif op == OP_METADATA:
            name, values = parse_metadata(body)
            self.report.metadata[name] = values
        elif op == OP_HEADER:
            self.report.profile, self.report.library = parse_header(body)
            if self.report.profile != rosbag2.PROFILE:
                self.report.warn(f"profile {self.report.profile!r}, not {rosbag2.PROFILE!r}: not a ROS 2 bag?")

    def _read_chunk(self, record: Record, body) -> Iterator[BagMessage]:
        """Yield a chunk's messages; returns per-channel yield counts if the chunk is damaged, else None."""
        pos, length = record.offset, record.end - record.offset
        try:
            raw = inflate_chunk(body)
        except PARSE_ERRORS as exc:
            self.report.add_damage(pos, length, f"chunk of {length} bytes is damaged: {exc}")
            return {}
        yielded: dict[int, int] = {}
        try:
            for rec in chunk_records(raw):
                if rec.op == OP_MESSAGE:
                    message = self._message(raw, rec.start, rec.end, pos)
                    if message is not None:
                        cid = U16(raw, rec.start)[0]
                        yielded[cid] = yielded.get(cid, 0) + 1
                        yield message
                elif rec.op in (OP_SCHEMA, OP_CHANNEL):
                    try:
                        self._other_record(rec.op, raw[rec.start:rec.end])
                    except PARSE_ERRORS as exc:
                        raise RecordError(f"chunk: {OPCODES[rec.op]} record at +{rec.offset} is unreadable "
                                          f"({exc})") from None
        except PARSE_ERRORS as exc:
            self.report.add_damage(pos, length, str(exc))
            return yielded
        return None

    def _count_lost_from_index(self, body, yielded: dict[int, int]) -> None:
        """Count what a damaged chunk lost: the message index after it says how many messages per channel it held."""
        try:
            (cid,) = U16(body, 0)
            (n,) = U32(body, 2)
        except PARSE_ERRORS:
            return
        missing = n // 16 - yielded.get(cid, 0)
        channel = self.channels.get(cid)
        if missing > 0:
            topic = channel.topic if channel is not None else f"<channel {cid}>"
            if self._wanted is None or topic in self._wanted or channel is None:
                self.report.count("lost", topic, missing)
            self._seen[cid] = self._seen.get(cid, 0) + missing  # accounted for: not double counted later

    def _message(self, raw, start: int, end: int, offset: int) -> BagMessage | None:
        if end - start < MESSAGE_HEADER_SIZE:
            self.report.add_damage(offset, 0, f"message record of {end - start} bytes is shorter than its header")
            return None
        cid, sequence, log_time, publish_time = MESSAGE(raw, start)
        self._seen[cid] = self._seen.get(cid, 0) + 1
        channel = self.channels.get(cid)
        if channel is None:
            self._warn_once(cid, f"messages on channel {cid}, which the file never defines: skipped")
            self.report.count("skipped", f"<channel {cid}>")
            return None
        if not self._wanted_and_decodable(cid, channel):
            return None
        topic = channel.topic
        data = bytes(raw[start + MESSAGE_HEADER_SIZE:end])
        if self._transform is not None:
            try:
                data = self._transform(data)
            except ValueError as exc:
                self._unusable(cid, topic, exc)
                return None
        self.report.count_message(topic, log_time)
        return BagMessage(topic, channel.type_name, log_time, publish_time, sequence, data, offset)

    def _finish(self) -> None:
        """Compare with the summary's statistics: what the writer wrote that we did not see is lost."""
        summary = self._summary
        if summary is not None and summary.channel_counts is not None:
            self._count_missing(summary.channel_counts)
        self.report.complete = summary is not None and not self.report.damage

    def close(self) -> None:
        self._buf.close()
