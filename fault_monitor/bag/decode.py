"""Decoding a bag message's CDR bytes without ever raising: the message, or None to count it.

    msg = decode_message(m.data, "diagnostic_msgs/msg/DiagnosticArray")   # or the class
    if msg is None:
        undecodable += 1                  # corrupt bytes in a well-framed bag

Bytes from a file are untrusted. Before rclpy's deserializer sees them, the CDR walker
(fault_monitor.bag.cdr) checks that every length field and sequence count fits the
buffer, so a corrupt count is rejected with its reason instead of reaching C code that
would allocate for it; whatever rclpy still refuses (bad strings, booleans, encapsulation)
is caught here as well.
"""

from __future__ import annotations

from fault_monitor.bag import cdr
from fault_monitor.bag.errors import one_line
from fault_monitor.ros.msg_types import MessageTypeError, message_class, type_name_of


def decode_checked(data, message_type: str | type) -> tuple[object | None, str]:
    """(rclpy message, '') or (None, why the bytes are not a `message_type`). Never raises."""
    from rclpy.serialization import deserialize_message

    try:
        if isinstance(message_type, str):
            type_name, cls = message_type, message_class(message_type)
        else:
            type_name, cls = type_name_of(message_type), message_type
    except MessageTypeError as exc:
        return None, str(exc)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return None, f"{type(data).__name__}, not bytes"
    data = bytes(data)
    if cdr.supported(type_name):
        try:
            cdr.content_end(type_name, data)
        except cdr.CdrError as exc:
            return None, str(exc)
    try:
        return deserialize_message(data, cls), ""
    except Exception as exc:  # noqa: BLE001 - rclpy's C deserializer raises RMWError, TypeError, ValueError, ...
        return None, f"{type_name}: {type(exc).__name__}: {one_line(exc)}"


def decode_message(data, message_type: str | type):
    """Return the rclpy message, or None when the bytes do not decode as `message_type`. Never raises."""
    return decode_checked(data, message_type)[0]
