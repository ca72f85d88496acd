"""ROS 1 messages as ROS 2 CDR bytes, so a ROS 1 bag feeds the same decoders as a ROS 2 one.

A ROS 1 connection converts when its type is installed here as a ROS 2 type of the same
name (`sensor_msgs/JointState` -> sensor_msgs/msg/JointState) and its ROS 1 definition has
the installed fields (fault_monitor.bag.schema, with Header's `seq` set aside). The bytes
are then converted by rosbags' ROS 1 -> CDR transcoder, generated from the installed
ROS 2 definitions (it drops `seq`); every other connection is skipped with the reason.

rosbags finds messages through the bag's chunk infos; `indexed_counts` walks the file's
top-level records and adds up what its index data records count per connection, a second
opinion that exposes a damaged chunk info hiding a chunk's messages.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

from fault_monitor.bag.errors import one_line
from fault_monitor.bag.schema import (DefinitionBudget, DefinitionError, definition_difference, full_type_name,
                                      installed_types)
from fault_monitor.ros.msg_types import MessageTypeError, message_class

Converter = Callable[[bytes], bytes]


@lru_cache(maxsize=None)
def _ros2_typestore(type_name: str):
    store = get_typestore(Stores.EMPTY)
    store.register(installed_types(type_name))
    return store


def ros1_converter(type_name: str, ros1_definition: str,
                   budget: DefinitionBudget | None = None) -> tuple[Converter | None, str]:
    """(ROS 1 bytes -> ROS 2 CDR bytes, '') or (None, why this connection cannot be converted)."""
    try:
        full = full_type_name(type_name)
    except MessageTypeError as exc:
        return None, str(exc)
    try:
        message_class(full)
    except MessageTypeError:
        return None, f"type {full} is not installed here as a ROS 2 type"
    if budget is not None and not budget.allows(ros1_definition):
        return None, f"the bag holds more than {budget.limit} distinct definitions: this one is not compared"
    try:
        difference = definition_difference(ros1_definition, "ros1msg", full, ros1=True)
    except DefinitionError as exc:
        return None, f"its ROS 1 definition cannot be parsed ({exc})"
    if difference:
        return None, f"its ROS 1 definition differs from the installed ROS 2 one ({difference})"
    store = _ros2_typestore(full)

    def convert(raw: bytes) -> bytes:
        try:
            return bytes(store.ros1_to_cdr(raw, full))
        except Exception as exc:  # noqa: BLE001 - rosbags' generated transcoder raises many kinds on bad bytes
            raise ValueError(f"not a ROS 1 {full} ({type(exc).__name__}: {one_line(exc, 120)})") from None

    return convert, ""


OP_INDEX_DATA = 0x04
_MAX_HEADER = 1 << 16   # a record header longer than this is damage, not a header


def _fields(header: bytes) -> dict[bytes, bytes]:
    out, p = {}, 0
    while p + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, p)
        name, _, value = header[p + 4:p + 4 + n].partition(b"=")
        out[name] = value
        p += 4 + n
    return out


def indexed_counts(path: Path, start: int) -> dict[int, int]:
    """Return the messages per connection as the bag's index data records count them.

    They are read from byte `start` (the first record after the bag header) to where the record
    framing ends. A second opinion only: {} when unreadable.
    """
    try:
        return _count_index_data(path, start)
    except (OSError, struct.error):
        return {}


def _count_index_data(path: Path, start: int) -> dict[int, int]:
    counts: dict[int, int] = {}
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        pos = start
        while pos + 8 <= size:
            f.seek(pos)
            (header_len,) = struct.unpack("<I", f.read(4))
            if header_len > _MAX_HEADER or pos + 8 + header_len > size:
                break
            header = f.read(header_len)
            (data_len,) = struct.unpack("<I", f.read(4))
            fields = _fields(header)
            if fields.get(b"op") == bytes([OP_INDEX_DATA]) and len(fields.get(b"conn", b"")) == 4:
                cid = struct.unpack("<I", fields[b"conn"])[0]
                count = struct.unpack("<I", fields[b"count"])[0] if len(fields.get(b"count", b"")) == 4 else 0
                counts[cid] = counts.get(cid, 0) + count
            pos += 8 + header_len + data_len
    return counts
