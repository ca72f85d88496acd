"""MCAP records as the reader needs them: opcodes, field parsing, chunk inflation, the summary section.

Every parser takes an untrusted record body and raises RecordError (a ValueError) naming
what is wrong, never reads past the body, and never allocates more than the body can
justify (a chunk may claim to inflate at most MAX_RATIO times its compressed size).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import zstandard

from fault_monitor.bag.errors import one_line

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0C, 0x0F
OPCODES = {0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message", 0x06: "chunk",
           0x07: "message index", 0x08: "chunk index", 0x09: "attachment", 0x0A: "attachment index",
           0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", 0x0F: "data end"}
RECORD_HEADER_SIZE = 9                  # opcode (1) + length (8)
MESSAGE_HEADER_SIZE = 22                # channel (2), sequence (4), log time (8), publish time (8)
FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
MAX_RATIO = 200                         # a chunk claiming to inflate more than this is damaged, not compressed

U16 = struct.Struct("<H").unpack_from
U32 = struct.Struct("<I").unpack_from
U64 = struct.Struct("<Q").unpack_from
RECORD = struct.Struct("<BQ").unpack_from
MESSAGE = struct.Struct("<HIQQ").unpack_from
_CHUNK_FIXED = struct.Struct("<QQQI").unpack_from


class RecordError(ValueError):
    pass


# The parsers' failures: what a damaged record body raises.
PARSE_ERRORS = (struct.error, ValueError, UnicodeDecodeError)


def read_string(body, p: int) -> tuple[str, int]:
    (n,) = U32(body, p)
    end = p + 4 + n
    if end > len(body):
        raise RecordError("string runs past its record")
    return bytes(body[p + 4:end]).decode("utf-8"), end


def read_string_map(body, p: int) -> tuple[dict[str, str], int]:
    (n,) = U32(body, p)
    end = p + 4 + n
    if end > len(body):
        raise RecordError("map runs past its record")
    out: dict[str, str] = {}
    q = p + 4
    while q < end:
        key, q = read_string(body, q)
        value, q = read_string(body, q)
        out[key] = value
    if q != end:
        raise RecordError("map entries run past the map")
    return out, end


def parse_schema(body) -> tuple[int, str, str, bytes]:
    (sid,) = U16(body, 0)
    name, p = read_string(body, 2)
    encoding, p = read_string(body, p)
    (n,) = U32(body, p)
    if p + 4 + n > len(body):
        raise RecordError("schema data runs past its record")
    return sid, name, encoding, bytes(body[p + 4:p + 4 + n])


def parse_channel(body) -> tuple[int, int, str, str, dict[str, str]]:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, p = read_string(body, 4)
    encoding, p = read_string(body, p)
    metadata, _ = read_string_map(body, p)
    return cid, sid, topic, encoding, metadata


def parse_header(body) -> tuple[str, str]:
    profile, p = read_string(body, 0)
    library, _ = read_string(body, p)
    return profile, library


def parse_metadata(body) -> tuple[str, dict[str, str]]:
    name, p = read_string(body, 0)
    values, _ = read_string_map(body, p)
    return name, values


def inflate_chunk(body) -> bytes:
    """Return the records of a chunk, decompressed and checked against its size and CRC (RecordError if not)."""
    _, _, raw_size, crc = _CHUNK_FIXED(body, 0)
    compression, p = read_string(body, 28)
    (n,) = U64(body, p)
    if p + 8 + n > len(body):
        raise RecordError(f"its data ({n} bytes) runs past the record")
    data = body[p + 8:p + 8 + n]
    if raw_size > MAX_RATIO * max(n, 1) + (1 << 20):
        raise RecordError(f"implausible uncompressed size {raw_size} for {n} bytes")
    try:
        if compression == "zstd":
            raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=raw_size)
        elif compression == "":
            raw = bytes(data)
        elif compression == "lz4":
            raw = _lz4(bytes(data), raw_size)
        else:
            raise RecordError(f"unknown compression {compression!r}")
    except zstandard.ZstdError as exc:
        raise RecordError(f"zstd: {one_line(exc)}") from None
    if len(raw) != raw_size:
        raise RecordError(f"inflates to {len(raw)} bytes, the record says {raw_size}")
    if crc and zlib.crc32(raw) != crc:
        raise RecordError("fails its CRC")
    return raw


def _lz4(data: bytes, raw_size: int) -> bytes:
    try:
        import lz4.frame
    except ImportError:
        raise RecordError("lz4 compression, and the lz4 package is not installed") from None
    try:
        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=raw_size + 1)
    except RuntimeError as exc:  # what lz4.frame raises for a damaged frame
        raise RecordError(f"lz4: {one_line(exc)}") from None


@dataclass
class Summary:
    """What the summary section says: where chunks start and how many messages each channel has."""

    start: int
    footer_offset: int
    chunk_starts: list[int] = field(default_factory=list)
    chunk_lengths: dict[int, int] = field(default_factory=dict)
    channel_counts: dict[int, int] | None = None
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: list[tuple[int, int, str, str, dict[str, str]]] = field(default_factory=list)

    def next_chunk_after(self, pos: int) -> int | None:
        return next((start for start in self.chunk_starts if start > pos), None)


def read_summary(buf, size: int, damage: Callable[[int, int, str], None]) -> Summary | None:
    """Read the summary section via the footer; None (and damage reported) when absent or unusable."""
    footer_offset = size - 8 - FOOTER_SIZE
    if footer_offset < 8 or buf[size - 8:] != MAGIC or buf[footer_offset] != OP_FOOTER:
        return None
    summary_start, _, crc = struct.unpack_from("<QQI", buf, footer_offset + 9)
    if summary_start == 0:
        return None
    if not 8 <= summary_start <= footer_offset:
        damage(footer_offset, 0, f"footer points the summary at byte {summary_start}, outside the file")
        return None
    if crc and zlib.crc32(buf[summary_start:footer_offset + 1 + 8 + 16]) != crc:
        damage(summary_start, footer_offset - summary_start, "summary section fails its CRC")
        return None
    summary = Summary(summary_start, footer_offset)
    p = summary_start
    try:
        while p < footer_offset:
            op, length = RECORD(buf, p)
            if p + RECORD_HEADER_SIZE + length > footer_offset:
                raise RecordError(f"{OPCODES.get(op, hex(op))} record runs past the footer")
            _summary_record(summary, op, buf[p + 9:p + 9 + length])
            p += RECORD_HEADER_SIZE + length
    except PARSE_ERRORS as exc:
        damage(p, footer_offset - p, f"summary record at byte {p} is unreadable ({exc})")
        return None
    summary.chunk_starts.sort()
    return summary


def _summary_record(summary: Summary, op: int, body) -> None:
    if op == OP_SCHEMA:
        sid, name, encoding, data = parse_schema(body)
        summary.schemas[sid] = (name, encoding, data)
    elif op == OP_CHANNEL:
        summary.channels.append(parse_channel(body))
    elif op == OP_STATISTICS:
        (n,) = U32(body, 42)
        if 46 + n > len(body):
            raise RecordError("statistics' channel counts run past the record")
        summary.channel_counts = dict(struct.iter_unpack("<HQ", body[46:46 + n]))
    elif op == OP_CHUNK_INDEX:
        start, chunk_length = struct.unpack_from("<QQ", body, 16)
        summary.chunk_starts.append(start)
        summary.chunk_lengths[start] = chunk_length
