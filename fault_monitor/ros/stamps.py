"""Stamps and diagnostic levels between ROS messages and plain integers.

Stamps travel as integer nanoseconds inside the project; `builtin_interfaces/Time` only at
the edge. In DiagnosticStatus values they are written "<sec>.<nanosec:09d>", so they sort
and parse exactly. DiagnosticStatus.level is a byte field: rclpy wants and returns bytes.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time

NS_PER_S = 1_000_000_000


def stamp_text(ns: int) -> str:
    """Nanoseconds as '<sec>.<nanosec:09d>'."""
    return f"{ns // NS_PER_S}.{ns % NS_PER_S:09d}"


def parse_stamp(text: str) -> int:
    """'<sec>.<nanosec>' back to nanoseconds (a ValueError names a malformed text)."""
    sec, _, nsec = text.partition(".")
    return int(sec) * NS_PER_S + int((nsec or "0").ljust(9, "0")[:9])


def to_time(ns: int) -> Time:
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def time_ns(t: Time) -> int:
    return int(t.sec) * NS_PER_S + int(t.nanosec)


def level_byte(level: int) -> bytes:
    """DiagnosticStatus.level for rclpy, which wants (and returns) bytes."""
    return bytes([int(level)])


def level_int(level: bytes | int) -> int:
    """Return DiagnosticStatus.level as an int (rclpy gives bytes, other readers an int)."""
    if isinstance(level, (bytes, bytearray)):
        return level[0]
    return int(level)
