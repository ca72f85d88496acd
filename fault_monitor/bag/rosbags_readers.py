"""rosbag2 sqlite3 files and ROS 1 bags, read through the rosbags library behind the project's reader interface.

    Sqlite3BagReader("run_0.db3")     # rosbag2's sqlite3 storage (Foxy to Jazzy schemas)
    Ros1BagReader("run.bag")          # ROS 1 bag v2.0; messages converted to ROS 2 CDR (fault_monitor.bag.ros1)

Both yield BagMessage (ROS 2 CDR bytes; publish time = log time, which these formats do
not keep apart), describe topics with ChannelInfo and fill a ReadReport, like BagReader.
A connection whose type is not installed here (or whose definition does not convert) is
skipped and its messages counted in `skipped`; a message whose bytes do not convert is
counted in `lost`; when rosbags stops on damage, what it did not read is counted in `lost`
(from the file's own per-connection counts) and the damage is reported. Nothing rosbags
raises on a hostile file escapes: opening raises BagError, iterating never raises.
ROS 1 chunks inflate at most records.MAX_RATIO times their size.
"""

from __future__ import annotations

import bz2
from collections.abc import Iterable
from pathlib import Path

from fault_monitor.bag import rosbag2
from fault_monitor.bag.errors import BagError, one_line
from fault_monitor.bag.records import MAX_RATIO
from fault_monitor.bag.reader import StorageReader, Transform
from fault_monitor.bag.report import BagMessage, ChannelInfo
from fault_monitor.bag.ros1 import Converter, indexed_counts, ros1_converter
from fault_monitor.bag.schema import channel_check

SQLITE_MAGIC = b"SQLite format 3\x00"
ROS1_MAGIC = b"#ROSBAG V2.0\n"


def _head(path: Path, n: int) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as exc:
        raise BagError(f"{path}: cannot read ({exc.strerror})") from None


def _qos_of_rosbags(profiles) -> list[dict]:
    """Convert rosbags' Qos tuples to rosbag2 mappings ([] where they do not convert)."""
    def duration(t) -> dict:
        return {"sec": int(t.sec), "nsec": int(t.nsec)}
    try:
        return [rosbag2.qos_mapping({
            "history": q.history.name.lower(), "depth": int(q.depth), "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(), "deadline": duration(q.deadline),
            "lifespan": duration(q.lifespan), "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": duration(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}) for q in profiles]
    except (rosbag2.Rosbag2FormatError, AttributeError, TypeError, ValueError):
        return []


class _RosbagsReader(StorageReader):
    """What both readers share: connections as channels, the never-raising message loop."""

    storage = ""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None, *,
                 transform: Transform | None = None) -> None:
        super().__init__(path, topics, transform=transform)
        self._converters: dict[int, Converter | None] = {}
        self._expected: dict[int, int] = {}
        try:
            self.report.file_size = self.path.stat().st_size
        except OSError as exc:
            raise BagError(f"{self.path}: cannot read ({exc.strerror})") from None
        self._reader = self._open()
        try:
            for connection in self._reader.connections:
                self._add(connection)
            self._cross_check()
        except Exception as exc:  # noqa: BLE001 - a hostile file's connection records
            self.close()
            raise BagError(f"{self.path}: unreadable connection records ({type(exc).__name__}: "
                           f"{one_line(exc)})") from None

    def _open(self):
        raise NotImplementedError

    def _channel(self, connection) -> tuple[ChannelInfo, Converter | None]:
        raise NotImplementedError

    def _cross_check(self) -> None:
        """Compare the per-connection counts with what else the file says (a damaged index reads short)."""

    def _add(self, connection) -> None:
        info, converter = self._channel(connection)
        self.channels[info.id] = info
        self._converters[info.id] = converter
        self._expected[info.id] = int(connection.msgcount)

    def _scan(self):
        """Yield the messages in log time order; damage stops the loop, it never raises."""
        try:
            for connection, log_time, raw in self._raw_messages():
                message = self._deliver(connection.id, int(log_time), raw)
                if message is not None:
                    yield message
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds on a damaged file
            self.report.add_damage(0, 0, f"reading stopped: {type(exc).__name__}: {one_line(exc)}")

    def _raw_messages(self):
        return self._reader.messages(list(self._reader.connections))

    def _deliver(self, cid: int, log_time: int, raw) -> BagMessage | None:
        channel = self.channels.get(cid)
        if channel is None:  # rosbags hands out only the connections it listed; a guard, not a case
            self.report.count("skipped", f"<connection {cid}>")
            return None
        topic = channel.topic
        self._seen[cid] = self._seen.get(cid, 0) + 1
        if not self._wanted_and_decodable(cid, channel):
            return None
        try:
            if not isinstance(raw, (bytes, bytearray, memoryview)):
                raise ValueError(f"stored as {type(raw).__name__}, not bytes")
            data = bytes(raw)
            if self._transform is not None:
                data = self._transform(data)
            converter = self._converters[cid]
            if converter is not None:
                data = converter(data)
        except ValueError as exc:
            self._unusable(cid, topic, exc)
            return None
        self.report.count_message(topic, log_time)
        sequence = self.report.messages[topic]
        return BagMessage(topic, channel.type_name, log_time, log_time, sequence, data, 0)

    def _finish(self) -> None:
        self._count_missing(self._expected)
        self.report.complete = not self.report.damage and not self.report.lost

    def close(self) -> None:
        reader, self._reader = getattr(self, "_reader", None), None
        if reader is not None:
            try:
                reader.close()
            except Exception:  # noqa: BLE001, S110 - closing a half-opened hostile file: nothing left to report
                pass


class Sqlite3BagReader(_RosbagsReader):
    """One rosbag2 sqlite3 storage file (.db3)."""

    storage = "sqlite3"

    def _open(self):
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

        head = _head(self.path, len(SQLITE_MAGIC))
        if head != SQLITE_MAGIC:
            raise BagError(f"{self.path}: not an SQLite database (starts with {head!r}), so no rosbag2 sqlite3 file")
        reader = Sqlite3Reader(self.path)
        try:
            reader.open()
        except Exception as exc:  # noqa: BLE001 - apsw and rosbags raise many kinds on a hostile database
            raise BagError(f"{self.path}: not a readable rosbag2 sqlite3 file ({type(exc).__name__}: "
                           f"{one_line(exc)})") from None
        orphans = int(reader.metadata.message_count) - sum(int(c.msgcount) for c in reader.connections)
        if orphans > 0:
            self.report.count("lost", "<messages of no topic>", orphans)
            self.report.warn(f"{orphans} messages name a topic id the file does not define: lost")
        return reader

    def _channel(self, connection) -> tuple[ChannelInfo, Converter | None]:
        from rosbags.interfaces import MessageDefinitionFormat

        encoding = str(connection.ext.serialization_format)
        schema_encoding = {MessageDefinitionFormat.MSG: "ros2msg",
                           MessageDefinitionFormat.IDL: "ros2idl"}.get(connection.msgdef.format)
        reason, warning = channel_check(connection.topic, connection.msgtype, encoding, schema_encoding,
                                        str(connection.msgdef.data or ""), self._definitions)
        if warning:
            self.report.warn(warning)
        info = ChannelInfo(int(connection.id), str(connection.topic), str(connection.msgtype), encoding,
                           schema_encoding or "", _qos_of_rosbags(connection.ext.offered_qos_profiles),
                           str(connection.digest or ""), not reason, reason)
        return info, None


class Ros1BagReader(_RosbagsReader):
    """A ROS 1 bag (format 2.0, indexed), its messages converted to ROS 2 CDR."""

    storage = "ros1"

    def _open(self):
        from rosbags.rosbag1 import Reader

        head = _head(self.path, len(ROS1_MAGIC))
        if head != ROS1_MAGIC:
            raise BagError(f"{self.path}: not a ROS 1 bag (starts with {head!r}, expected {ROS1_MAGIC!r})")
        reader = Reader(self.path)
        try:
            reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises ReaderError, AssertionError, ... on a hostile file
            if "not indexed" in str(exc):
                raise BagError(f"{self.path}: a ROS 1 bag without its index (the recorder did not finish?); "
                               "`rosbag reindex` rebuilds it") from None
            raise BagError(f"{self.path}: not a readable ROS 1 bag ({type(exc).__name__}: {one_line(exc)})") from None
        _bound_chunk_inflation(reader)
        return reader

    def _channel(self, connection) -> tuple[ChannelInfo, Converter | None]:
        converter, reason = ros1_converter(str(connection.msgtype), str(connection.msgdef.data or ""),
                                           self._definitions)
        qos = rosbag2.default_qos()
        if getattr(connection.ext, "latching", None):
            qos = [dict(qos[0], durability="transient_local", depth=1)]
        info = ChannelInfo(int(connection.id), str(connection.topic), str(connection.msgtype), "ros1", "ros1msg",
                           qos, str(connection.digest or ""), not reason, reason)
        return info, converter

    def _raw_messages(self):
        return self._reader.messages()

    def _cross_check(self) -> None:
        """Check the per-connection counts against the chunk infos and the index data records.

        They count messages per connection too: the largest count is what the bag held (a damaged
        index that stays consistent would otherwise hide messages).
        """
        in_chunk_infos: dict[int, int] = {}
        for info in getattr(self._reader, "chunk_infos", []):
            for cid, n in info.connection_counts.items():
                in_chunk_infos[cid] = in_chunk_infos.get(cid, 0) + int(n)
        declared = indexed_counts(self.path, len(ROS1_MAGIC))
        for cid, n in in_chunk_infos.items():
            declared[cid] = max(declared.get(cid, 0), n)
        for cid, n in declared.items():
            if cid in self._expected:
                self._expected[cid] = max(self._expected[cid], n)
            elif n > 0:
                self.report.count("lost", f"<connection {cid}>", n)
                self.report.warn(f"the index counts {n} messages on connection {cid}, which it never defines: lost")


def _bound_chunk_inflation(reader) -> None:
    """Replace rosbags' bz2/lz4 chunk decompressors by ones that stop at MAX_RATIO times the chunk's size."""
    from rosbags.rosbag1 import reader as rosbag1_reader

    bounded = {rosbag1_reader.bz2_decompress: _bz2_at_most, rosbag1_reader.lz4_decompress: _lz4_at_most}
    for pos, chunk in list(getattr(reader, "chunks", {}).items()):
        inflate = bounded.get(chunk.decompressor)
        if inflate is not None:
            limit = MAX_RATIO * chunk.datasize + (1 << 20)
            reader.chunks[pos] = chunk._replace(decompressor=lambda data, f=inflate, n=limit: f(data, n))


def _bz2_at_most(data: bytes, limit: int) -> bytes:
    inflater = bz2.BZ2Decompressor()
    out = inflater.decompress(data, max_length=limit)
    if not inflater.eof:
        raise ValueError(f"bz2 chunk does not end within {limit} bytes")
    return out


def _lz4_at_most(data: bytes, limit: int) -> bytes:
    import lz4.frame

    inflater = lz4.frame.LZ4FrameDecompressor()
    out = inflater.decompress(data, max_length=limit)
    if not inflater.eof:
        raise ValueError(f"lz4 chunk does not end within {limit} bytes")
    return out
