"""ROS 2 message types by name, and their `ros2msg` definition text from the installed .msg files.

`message_definition("sensor_msgs/msg/JointState")` is the schema text rosbag2 writes into
MCAP files and Foxglove expects: the type's own .msg, then for every type it depends on
(depth first, each once) a line of 80 '=', a line 'MSG: pkg/Type' and that type's .msg.
The text is read from the interface files installed with the message packages
(share/<pkg>/msg/<Type>.msg under AMENT_PREFIX_PATH), never typed in by hand.
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


class MessageTypeError(LookupError):
    pass


def split_type_name(type_name: str) -> tuple[str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> ('sensor_msgs', 'JointState')."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise MessageTypeError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")


def message_class(type_name: str) -> type:
    """The rclpy message class of 'pkg/msg/Type'."""
    package, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise MessageTypeError(f"message type {type_name!r} is not installed") from None


def type_name_of(msg_or_class) -> str:
    """'pkg/msg/Type' of an rclpy message or message class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    package = cls.__module__.split(".")[0]
    return f"{package}/msg/{cls.__name__}"


def _msg_file(package: str, name: str) -> Path:
    # ROS 2 from PyPI wheels installs its share/ into the Python prefix: look there last.
    for prefix in [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix]:
        if prefix:
            path = Path(prefix) / "share" / package / "msg" / f"{name}.msg"
            if path.is_file():
                return path
    raise MessageTypeError(f"no interface file for {package}/msg/{name} under AMENT_PREFIX_PATH")


def _field_types(text: str, package: str) -> list[tuple[str, str]]:
    """Non-primitive (package, Type) field types of a .msg text, in order."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        # "type name [default]" or a constant "type NAME=value"; only the type matters
        base = re.sub(r"\[.*\]$", "", line.split()[0]).split("<=")[0]
        if base in PRIMITIVES:
            continue
        if "/" in base:
            dep_package, _, dep_name = base.rpartition("/")
            dep_package = dep_package.split("/")[0]
        else:
            dep_package, dep_name = package, base
        out.append((dep_package, dep_name))
    return out


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full concatenated ros2msg definition of a type (see module doc)."""
    package, name = split_type_name(type_name)
    top = _msg_file(package, name).read_text()
    parts = [top.rstrip("\n")]
    seen: set[tuple[str, str]] = set()

    def visit(text: str, pkg: str) -> None:
        for dep in _field_types(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = _msg_file(*dep).read_text()
            parts.append(f"{SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{dep_text.rstrip(chr(10))}")
            visit(dep_text, dep[0])

    visit(top, package)
    return "\n".join(parts) + "\n"
