"""A bag's message definitions against the installed ones, field by field, and whether a channel decodes here.

Writers differ in how they spell the same definition: comments or none, `Header` or
`std_msgs/Header`, `MSG: pkg/Type` or `MSG: pkg/msg/Type`, dependencies in another order,
ros2idl instead of ros2msg. Comparing the text would flag every one of them, so both
definitions are parsed (rosbags' msg and idl parsers) and compared as field lists — type
and name of each field, nested types recursively — ignoring what cannot change the bytes
on the wire (constants, default values, string and sequence bounds). A ROS 1 definition
is compared the same way, with std_msgs/Header's `seq` (which ROS 2 dropped) set aside.
"""

from __future__ import annotations

import re
from functools import lru_cache

from rosbags.typesys import get_types_from_idl, get_types_from_msg
from rosbags.typesys.base import Nodetype

from fault_monitor.bag import rosbag2
from fault_monitor.bag.errors import one_line
from fault_monitor.ros.msg_types import MessageTypeError, message_class, message_definition, split_type_name

MAX_DEFINITION_BYTES = 1 << 20     # a definition longer than this is not parsed (hostile input)
HEADER = "std_msgs/msg/Header"
IDL_SEPARATOR = "=" * 80 + "\n"
_ALIASES = {"octet": "byte", "boolean": "bool"}
_PREPROCESSOR_LINE = re.compile(r"(?m)^[ \t]*#.*$")


MAX_DISTINCT_DEFINITIONS = 64    # parsed per bag: more is a hostile file, not a robot's recording


class DefinitionError(ValueError):
    pass


class DefinitionBudget:
    """How many distinct definition texts one bag may make a reader parse (each costs milliseconds)."""

    def __init__(self, limit: int = MAX_DISTINCT_DEFINITIONS) -> None:
        self.limit = limit
        self._seen: set[str] = set()

    def allows(self, text: str) -> bool:
        if text in self._seen:
            return True
        if len(self._seen) >= self.limit:
            return False
        self._seen.add(text)
        return True


def full_type_name(type_name: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type' (MessageTypeError for anything else)."""
    package, name = split_type_name(type_name)
    return f"{package}/msg/{name}"


def parse_definition(text: str, encoding: str, type_name: str) -> dict:
    """Return the types a definition text defines ({type: (constants, fields)}, rosbags' form)."""
    if len(text) > MAX_DEFINITION_BYTES:
        raise DefinitionError(f"{len(text)} characters, more than the {MAX_DEFINITION_BYTES} this reader parses")
    try:
        if encoding == "ros2idl":
            # rosbag2 concatenates the .idl files as installed: their #include lines are not IDL rosbags parses
            text = _PREPROCESSOR_LINE.sub("", text)
            if not text.startswith(f"{IDL_SEPARATOR}IDL: "):
                return dict(get_types_from_idl(text))
            types: dict = {}
            for section in text.split(IDL_SEPARATOR)[1:]:
                types.update(get_types_from_idl(section.split("\n", 1)[1] if "\n" in section else ""))
            return types
        return dict(get_types_from_msg(text, type_name))
    except Exception as exc:  # noqa: BLE001 - rosbags' parsers raise many kinds on hostile text
        raise DefinitionError(f"{type(exc).__name__}: {one_line(exc)}") from None


@lru_cache(maxsize=None)
def installed_types(type_name: str) -> dict:
    """Return the installed definition of a type and its dependencies, parsed."""
    return dict(get_types_from_msg(message_definition(type_name), type_name))


def _norm(desc) -> tuple:
    """Return a field type as the wire sees it: bounds dropped, aliases unified."""
    kind, value = desc
    if kind == Nodetype.BASE:
        return ("base", _ALIASES.get(value[0], value[0]))
    if kind == Nodetype.NAME:
        return ("name", value)
    if kind == Nodetype.ARRAY:
        return ("array", _norm(value[0]), int(value[1]))
    return ("sequence", _norm(value[0]))


def _render(field: tuple[str, tuple] | None) -> str:
    if field is None:
        return "nothing"

    def kind(t: tuple) -> str:
        if t[0] in ("base", "name"):
            return t[1]
        return f"{kind(t[1])}[{t[2]}]" if t[0] == "array" else f"{kind(t[1])}[]"
    return f"{kind(field[1])} {field[0]}"


def _nested(t: tuple) -> str | None:
    while t[0] in ("array", "sequence"):
        t = t[1]
    return t[1] if t[0] == "name" else None


def _fields(types: dict, type_name: str, ros1: bool) -> list[tuple[str, tuple]]:
    fields = [(name, _norm(desc)) for name, desc in types[type_name][1]]
    if ros1 and type_name == HEADER and fields[:1] == [("seq", ("base", "uint32"))]:
        fields = fields[1:]  # ROS 1's sequence number, dropped in ROS 2 (and by rosbags' conversion)
    return fields


def _difference(type_name: str, bag: dict, installed: dict, ros1: bool, seen: set[str]) -> str:
    if type_name in seen or type_name not in bag:
        return ""  # a dependency the bag does not define: its name matched, nothing more to compare
    seen.add(type_name)
    try:
        mine = _fields(bag, type_name, ros1)
    except (TypeError, ValueError, IndexError) as exc:
        return f"{type_name}: unusable field list ({exc})"
    theirs = _fields(installed, type_name, False)
    for i in range(max(len(mine), len(theirs))):
        a = mine[i] if i < len(mine) else None
        b = theirs[i] if i < len(theirs) else None
        if a != b:
            return f"{type_name} field {i + 1}: '{_render(a)}' in the bag, '{_render(b)}' installed"
    for _, t in theirs:
        nested = _nested(t)
        if nested is not None:
            found = _difference(nested, bag, installed, ros1, seen)
            if found:
                return found
    return ""


@lru_cache(maxsize=256)  # every part of a split bag, every reader of one bag: the same few texts
def definition_difference(text: str, encoding: str, type_name: str, *, ros1: bool = False) -> str:
    """'' when the bag's definition has the installed fields; otherwise the first difference.

    DefinitionError when the text cannot be parsed; MessageTypeError when the type is not installed.
    """
    type_name = full_type_name(type_name)
    installed = installed_types(type_name)
    bag = parse_definition(text, encoding, type_name)
    if type_name not in bag:
        raise DefinitionError(f"it does not define {type_name}")
    return _difference(type_name, bag, installed, ros1, set())


def channel_check(topic: str, type_name: str, message_encoding: str, schema_encoding: str | None,
                  definition: bytes | str, budget: DefinitionBudget | None = None) -> tuple[str, str]:
    """(why the channel cannot be decoded here or '', a warning about its definition or '').

    schema_encoding None or an empty definition: the bag stores none (older rosbag2 sqlite3), nothing to compare.
    """
    if message_encoding != rosbag2.MESSAGE_ENCODING:
        return f"message encoding {message_encoding!r} is not CDR", ""
    if schema_encoding is not None and schema_encoding not in (rosbag2.SCHEMA_ENCODING, "ros2idl"):
        return f"schema encoding {schema_encoding!r} is not a ROS 2 schema", ""
    try:
        split_type_name(type_name)
    except MessageTypeError as exc:
        return str(exc), ""
    try:
        message_class(type_name)
    except MessageTypeError:
        return f"type {type_name} is not installed here", ""
    text = definition.decode("utf-8", "replace") if isinstance(definition, bytes) else definition
    if schema_encoding is None or not text.strip():
        return "", ""
    if budget is not None and not budget.allows(text):
        return "", (f"{topic}: the bag holds more than {budget.limit} distinct definitions; the one of {type_name} "
                    "is not compared with the installed one")
    try:
        difference = definition_difference(text, schema_encoding, type_name)
    except DefinitionError as exc:
        return "", (f"{topic}: the bag's definition of {type_name} cannot be parsed ({exc}); its messages are "
                    "decoded with the installed one")
    if difference:
        return "", (f"{topic}: the bag's definition of {type_name} differs from the installed one ({difference}); "
                    "its messages may not decode")
    return "", ""
