"""Decoding runs of sensor_msgs/JointState CDR messages into numpy arrays at once.

A 1 kHz robot publishes the same joint names and frame_id in every message, so every
message has the same byte layout: only the stamp and the doubles change. The first
message of a run is parsed field by field (CDR, little endian); the following messages
whose bytes share its length and its name/frame_id bytes are decoded together with one
numpy view. Anything else (other names, other array lengths, big endian) ends the run and
takes the general path through rclpy's deserializer, so nothing is dropped here.

Bytes from a bag are untrusted: every length is checked against the buffer before it is
used (no count can make a loop run longer than the message is long), strings must be
NUL-terminated UTF-8, and neither function ever raises. `parse_layout` says why it did not
vectorise a message when given a Counter (`rejects`): the caller's general path decides
whether the message decodes at all (fault_monitor.bag.decode).
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass

import numpy as np

ENCAPSULATION = 4  # CDR alignment counts from the end of the 4-byte encapsulation header


@dataclass(frozen=True)
class Layout:
    size: int
    names: tuple[str, ...]
    fixed: tuple[int, int]      # byte range that must match (frame_id and names)
    arrays: tuple[int, int, int]  # byte offsets of position, velocity, effort doubles (-1: empty)
    counts: tuple[int, int, int]


@dataclass
class JointStateBlock:
    names: tuple[str, ...]
    stamps_ns: np.ndarray      # (N,) int64
    position: np.ndarray       # (N, M), NaN-free as stored
    velocity: np.ndarray       # (N, M) or (N, 0)
    effort: np.ndarray         # (N, M) or (N, 0)


def _align(pos: int, size: int) -> int:
    rel = pos - ENCAPSULATION
    return pos + (-rel) % size


class _Reject(Exception):
    pass


def _u32(data: bytes, pos: int) -> int:
    if pos + 4 > len(data):
        raise _Reject("ends inside a length field")
    return struct.unpack_from("<I", data, pos)[0]


def _string_end(data: bytes, pos: int) -> tuple[str, int]:
    """Read a CDR string at pos (aligned): its text and the position after it."""
    n = _u32(data, pos)
    if n == 0 or pos + 4 + n > len(data):
        raise _Reject("string length outside the message")
    if data[pos + 3 + n] != 0:
        raise _Reject("string without its NUL")
    try:
        return bytes(data[pos + 4:pos + 3 + n]).decode(), pos + 4 + n
    except UnicodeDecodeError:
        raise _Reject("string is not UTF-8") from None


def parse_layout(data: bytes, rejects: Counter | None = None) -> Layout | None:
    """Byte layout of one little-endian JointState, or None if it is not one we can vectorise.

    Never raises; with `rejects`, counts the reason for each None.
    """
    try:
        return _parse_layout(data)
    except _Reject as exc:
        if rejects is not None:
            rejects[str(exc)] += 1
        return None


def _parse_layout(data: bytes) -> Layout:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise _Reject("not bytes")
    if len(data) < 24:
        raise _Reject("shorter than any JointState")
    if data[0] != 0 or data[1] != 0x01:
        raise _Reject("not little-endian CDR")
    _, pos = _string_end(data, 12)  # frame_id, after the stamp
    fixed_start = 12
    pos = _align(pos, 4)
    count = _u32(data, pos)
    pos += 4
    if count > (len(data) - pos) // 5:  # each name takes at least 5 bytes (length + NUL)
        raise _Reject("name count larger than the message")
    names = []
    for _ in range(count):
        name, pos = _string_end(data, _align(pos, 4))
        names.append(name)
    fixed_end = pos
    offsets, counts = [], []
    for _ in range(3):
        pos = _align(pos, 4)
        m = _u32(data, pos)
        pos += 4
        if m:
            pos = _align(pos, 8)
        if m > (len(data) - pos) // 8:
            raise _Reject("array longer than the message")
        offsets.append(pos if m else -1)
        counts.append(m)
        pos += 8 * m
    return Layout(len(data), tuple(names), (fixed_start, fixed_end), tuple(offsets), tuple(counts))


def decode_run(datas: list[bytes], layout: Layout) -> tuple[JointStateBlock, int]:
    """Decode the leading messages of `datas` that share `layout`; returns (block, how many).

    Never raises: 0 messages when the first one does not have the layout's size.
    """
    a, b = layout.fixed
    n = 0
    for data in datas:
        if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) != layout.size:
            break
        n += 1
    raw = np.frombuffer(b"".join(datas[:n]), dtype=np.uint8).reshape(n, layout.size)
    if n:
        differs = (raw[:, a:b] != raw[0, a:b]).any(axis=1)
        if differs.any():  # other names or frame_id from here on
            n = int(np.argmax(differs))
            raw = raw[:n]
    sec = raw[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
    nsec = raw[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
    columns = []
    for offset, m in zip(layout.arrays, layout.counts):
        if m:
            columns.append(raw[:, offset: offset + 8 * m].copy().view("<f8"))
        else:
            columns.append(np.zeros((n, 0)))
    return JointStateBlock(layout.names, sec * 1_000_000_000 + nsec, *columns), n
