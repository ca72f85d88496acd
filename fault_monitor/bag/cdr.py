"""Exact CDR bytes from rclpy's serializer: padding zeroed, trailing slack removed.

rclpy's `serialize_message` leaves the alignment padding bytes uninitialised (heap
garbage, different on every call) and, for a message ending in an empty sequence of
8-byte values (a JointState without efforts), returns 8 bytes past the encoded content:
ROS readers ignore both, strict readers (rosbags) reject the second, and the first makes
bags differ byte for byte between two runs with the same seed. `normalize(type_name,
data)` walks the CDR encoding of the type (XCDR1 little/big endian, as ROS 2 publishes),
zeroes every padding byte and cuts the buffer at the end of the content; the encoded
values are untouched. The walker is generated as straight-line Python per type (from the
message class's SLOT_TYPES) because it runs for every message a bag writer serializes.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import lru_cache

from rosidl_parser import definition as idl

from fault_monitor.ros.msg_types import MessageTypeError, message_class

ENCAPSULATION_SIZE = 4  # CDR alignment counts from the end of the 4-byte encapsulation header
_PRIMITIVE_SIZE = {
    "boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1,
    "int16": 2, "uint16": 2, "short": 2, "unsigned short": 2,
    "int32": 4, "uint32": 4, "long": 4, "unsigned long": 4, "float": 4,
    "int64": 8, "uint64": 8, "long long": 8, "unsigned long long": 8, "double": 8,
}


class CdrError(ValueError):
    pass


class _Generator:
    """Emits one walker function per message type: walk(buf, pos, pads, lens, u32) -> end position."""

    def __init__(self) -> None:
        self.functions: dict[str, str] = {}
        self.order: list[str] = []
        self._counter = 0

    def name_of(self, cls: type) -> str:
        return "walk_" + cls.__module__.replace(".", "_") + "_" + cls.__name__

    def add(self, cls: type) -> str:
        fname = self.name_of(cls)
        if fname in self.functions:
            return fname
        self.functions[fname] = ""  # reserve: recursive types cannot exist in ROS, but be safe
        lines = [f"def {fname}(b, p, pads, lens, u32):"]
        for slot in cls.SLOT_TYPES:
            self._emit(slot, lines, 1)
        lines.append("    return p")
        self.functions[fname] = "\n".join(lines)
        self.order.append(fname)
        return fname

    def _var(self) -> str:
        self._counter += 1
        return f"v{self._counter}"

    @staticmethod
    def _align(lines: list[str], indent: int, size: int) -> None:
        if size == 1:
            return
        pad = "    " * indent
        lines.append(f"{pad}r = (p - {ENCAPSULATION_SIZE}) & {size - 1}")
        lines.append(f"{pad}if r:")
        lines.append(f"{pad}    pads.append((p, p + {size} - r))")
        lines.append(f"{pad}    p += {size} - r")

    def _emit(self, slot, lines: list[str], indent: int) -> None:
        pad = "    " * indent
        if isinstance(slot, idl.BasicType):
            size = _PRIMITIVE_SIZE.get(slot.typename)
            if size is None:
                raise CdrError(f"unsupported primitive {slot.typename!r}")
            self._align(lines, indent, size)
            lines.append(f"{pad}p += {size}")
        elif isinstance(slot, idl.AbstractWString):
            raise CdrError("wstring fields are not supported")
        elif isinstance(slot, idl.AbstractString):
            self._align(lines, indent, 4)
            lines.append(f"{pad}lens.append(p)")
            lines.append(f"{pad}p += 4 + u32(b, p)[0]")
        elif isinstance(slot, idl.NamespacedType):
            cls = message_class("/".join(slot.namespaces) + "/" + slot.name)
            lines.append(f"{pad}p = {self.add(cls)}(b, p, pads, lens, u32)")
        elif isinstance(slot, (idl.AbstractSequence, idl.Array)):
            count = self._var()
            if isinstance(slot, idl.Array):
                lines.append(f"{pad}{count} = {int(slot.size)}")
            else:
                self._align(lines, indent, 4)
                lines.append(f"{pad}lens.append(p)")
                lines.append(f"{pad}{count} = u32(b, p)[0]")
                lines.append(f"{pad}p += 4")
            element = slot.value_type
            if isinstance(element, idl.BasicType):
                size = _PRIMITIVE_SIZE.get(element.typename)
                if size is None:
                    raise CdrError(f"unsupported primitive {element.typename!r}")
                lines.append(f"{pad}if {count}:")
                self._align(lines, indent + 1, size)
                lines.append(f"{pad}    p += {count} * {size}")
            else:
                if not isinstance(slot, idl.Array):  # every element takes at least a byte: a hostile count ends here
                    lines.append(f"{pad}if {count} > len(b) - p:")
                    lines.append(f"{pad}    raise Overrun")
                lines.append(f"{pad}for _ in range({count}):")
                self._emit(element, lines, indent + 1)
        else:
            raise CdrError(f"unsupported field type {type(slot).__name__}")


@lru_cache(maxsize=None)
def _walker(type_name: str, little_endian: bool) -> Callable[[bytes, int, list, list], int]:
    generator = _Generator()
    top = generator.add(message_class(type_name))
    source = "\n\n".join(generator.functions[f] for f in generator.order)
    namespace: dict = {"Overrun": struct.error}
    exec(compile(source, f"<cdr walker {type_name}>", "exec"), namespace)  # noqa: S102 - generated above
    walk = namespace[top]
    u32 = struct.Struct("<I" if little_endian else ">I").unpack_from

    def run(buf: bytes, pos: int, pads: list, lens: list) -> int:
        return walk(buf, pos, pads, lens, u32)

    return run


def content_end(type_name: str, data: bytes, pads: list | None = None, lens: list | None = None) -> int:
    """Byte offset where the encoded content of `data` ends.

    pads receives the (start, end) padding ranges, lens the offsets of every length field
    (string lengths and sequence counts).
    """
    if len(data) < ENCAPSULATION_SIZE or data[0] != 0 or data[1] not in (0, 1):
        raise CdrError(f"{type_name}: not a plain CDR buffer (encapsulation {bytes(data[:4]).hex()})")
    try:
        end = _walker(type_name, data[1] == 1)(data, ENCAPSULATION_SIZE, [] if pads is None else pads,
                                               [] if lens is None else lens)
    except struct.error:
        raise CdrError(f"{type_name}: buffer of {len(data)} bytes ends inside the encoded content") from None
    if end > len(data):
        raise CdrError(f"{type_name}: content needs {end} bytes, the buffer has {len(data)}")
    return end


class _Layout:
    """Where padding lies in messages of one shape (same encapsulation and length fields).

    A 1 kHz stream keeps its shape (same joint names, same array sizes), so after one walk
    a message is checked with one struct call (its length fields) and masked with one
    integer AND: 2 us instead of 10 us for a 6-joint JointState.
    """

    def __init__(self, data: bytes, end: int, pads: list[tuple[int, int]], lens: list[int]) -> None:
        fmt, cursor = ["<4s"], ENCAPSULATION_SIZE
        for p in lens:
            fmt.append(f"{p - cursor}x4s")
            cursor = p + 4
        self.skeleton = struct.Struct("".join(fmt))
        self.key = self.skeleton.unpack_from(data)
        self.end = end
        mask = bytearray(b"\xff" * end)
        for a, b in pads:
            mask[a:b] = bytes(b - a)
        self.mask = int.from_bytes(mask, "little")

    def matches(self, data: bytes) -> bool:
        return len(data) >= self.end and self.skeleton.unpack_from(data) == self.key

    def apply(self, data: bytes) -> bytes:
        return (int.from_bytes(data[:self.end], "little") & self.mask).to_bytes(self.end, "little")


_layouts: dict[str, _Layout] = {}


def normalize(type_name: str, data: bytes) -> bytes:
    """Return `data` with zeroed padding and nothing past the content (same values, see module doc)."""
    layout = _layouts.get(type_name)
    if layout is not None and layout.matches(data):
        return layout.apply(data)
    pads: list[tuple[int, int]] = []
    lens: list[int] = []
    end = content_end(type_name, data, pads, lens)
    layout = _layouts[type_name] = _Layout(data, end, pads, lens)
    return layout.apply(data)


def supported(type_name: str) -> bool:
    """Whether `normalize` can walk this type (wstring fields cannot be)."""
    try:
        _walker(type_name, True)
    except (CdrError, MessageTypeError):
        return False
    return True
