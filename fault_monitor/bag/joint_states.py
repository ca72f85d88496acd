"""Decoding runs of sensor_msgs/JointState CDR messages into numpy arrays at once.

A 1 kHz robot publishes the same joint names and frame_id in every message, so every
message has the same byte layout: only the stamp and the doubles change. The first
message of a run is parsed field by field (CDR, little endian); the following messages
whose bytes share its length and its name/frame_id bytes are decoded together with one
numpy view. Anything else (other names, other array lengths, big endian) ends the run and
takes the general path through rclpy's deserializer, so nothing is dropped here.
"""

from __future__ import annotations

import struct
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


def parse_layout(data: bytes) -> Layout | None:
    """Byte layout of one little-endian JointState, or None if it is not one we can vectorise."""
    if len(data) < 16 or data[1] != 0x01:  # CDR_LE
        return None
    try:
        pos = 12
        (frame_len,) = struct.unpack_from("<I", data, pos)
        pos += 4 + frame_len
        pos = _align(pos, 4)
        fixed_start = 12
        (count,) = struct.unpack_from("<I", data, pos)
        pos += 4
        names = []
        for _ in range(count):
            pos = _align(pos, 4)
            (n,) = struct.unpack_from("<I", data, pos)
            names.append(data[pos + 4: pos + 4 + n - 1].decode())
            pos += 4 + n
        fixed_end = pos
        offsets, counts = [], []
        for _ in range(3):
            pos = _align(pos, 4)
            (m,) = struct.unpack_from("<I", data, pos)
            pos += 4
            if m:
                pos = _align(pos, 8)
            offsets.append(pos if m else -1)
            counts.append(m)
            pos += 8 * m
    except (struct.error, UnicodeDecodeError):
        return None
    if pos > len(data):
        return None
    return Layout(len(data), tuple(names), (fixed_start, fixed_end), tuple(offsets), tuple(counts))


def decode_run(datas: list[bytes], layout: Layout) -> tuple[JointStateBlock, int]:
    """Decode the leading messages of `datas` that share `layout`; returns (block, how many)."""
    a, b = layout.fixed
    n = 0
    for data in datas:
        if len(data) != layout.size:
            break
        n += 1
    raw = np.frombuffer(b"".join(datas[:n]), dtype=np.uint8).reshape(n, layout.size)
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
