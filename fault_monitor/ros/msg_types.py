"""ROS 2 message types by name, and their `ros2msg` definition text from the installed .msg files.

`message_definition("sensor_msgs/msg/JointState")` is the schema text rosbag2 writes into
MCAP files and Foxglove expects: the type's own .msg, then for every type it depends on
(depth first, each once) a line of 80 '=', a line 'MSG: pkg/Type' and that type's .msg.
The text is read from the interface files installed with the message packages
(share/<pkg>/msg/<Type>.msg under AMENT_PREFIX_PATH), never typed in by hand.

Type names come from bag files and the ROS graph, so they are untrusted: `message_class`
accepts only ROS identifiers (package in lower snake case, type in CamelCase, REP 144 and
rosidl's rules) and imports `<pkg>.msg` only for a package that installs that interface
file, so a name like `os/msg/Path` or `this/msg/X` never triggers an import.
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
MAX_TYPE_NAME_LENGTH = 256
_PACKAGE_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")     # REP 144
_MESSAGE_NAME = re.compile(r"[A-Z][A-Za-z0-9]*\Z")   # rosidl: CamelCase, no underscore


class MessageTypeError(LookupError):
    pass


def split_type_name(type_name: str) -> tuple[str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> ('sensor_msgs', 'JointState').

    MessageTypeError unless both parts are ROS identifiers (so neither can name a path or a
    module outside a ROS interface package).
    """
    if not isinstance(type_name, str) or not 0 < len(type_name) <= MAX_TYPE_NAME_LENGTH:
        shown = type_name[:40] + "..." if isinstance(type_name, str) and type_name else type_name
        raise MessageTypeError(f"not a message type name: {shown!r} (expected pkg/msg/Type, at most "
                               f"{MAX_TYPE_NAME_LENGTH} characters)")
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        package, name = parts[0], parts[2]
    elif len(parts) == 2:
        package, name = parts
    else:
        raise MessageTypeError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")
    if not _PACKAGE_NAME.match(package) or "__" in package:
        raise MessageTypeError(f"not a message type name: {type_name!r} (package {package!r} is not a ROS package "
                               "name: lower case letters, digits and single underscores, starting with a letter)")
    if not _MESSAGE_NAME.match(name):
        raise MessageTypeError(f"not a message type name: {type_name!r} (type {name!r} is not a ROS message name: "
                               "CamelCase letters and digits, starting with an upper case letter)")
    return package, name


def message_class(type_name: str) -> type:
    """Return the rclpy message class of 'pkg/msg/Type', imported only from an installed interface package."""
    return _message_class(*split_type_name(type_name))


@lru_cache(maxsize=1024)  # successes only (lru_cache keeps no exceptions): decoders ask per message
def _message_class(package: str, name: str) -> type:
    _msg_file(package, name)  # raises unless share/<pkg>/msg/<Type>.msg is installed
    try:
        cls = getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise MessageTypeError(f"message type {package}/msg/{name} is not installed") from None
    if not isinstance(cls, type) or not hasattr(cls, "SLOT_TYPES"):
        raise MessageTypeError(f"{package}.msg.{name} is not an rclpy message class")
    return cls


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
    raise MessageTypeError(f"no interface file for {package}/msg/{name} under AMENT_PREFIX_PATH or {sys.prefix} "
                           f"(share/{package}/msg/{name}.msg): the type is not installed")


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
