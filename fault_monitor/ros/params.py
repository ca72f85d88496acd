"""Declaring ROS parameters from one table: descriptions, ranges, defaults, validation, --help text.

Each node lists its parameters once (ParamSpec); the same table declares them with
descriptors (`ros2 param describe` shows the description, the range and read-only), validates
values on set (returning the reason to `ros2 param set`), and prints the node's --help
without starting ROS. A number's bounds are a Range: one object both checks a value and
becomes the descriptor's floating_point_range or integer_range, so the two never disagree.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass

from fault_monitor.ros.run import StartupError

Validator = Callable[[object], str | None]  # returns the reason a value is rejected, or None

# Declared by rclpy itself on every node (rclpy.time_source): every node must accept them on set.
ROS_STANDARD_PARAMETERS = ("use_sim_time",)
INT64_MAX = 2**63 - 1


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e15 else repr(float(value))


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class Range:
    """A finite number in [low, high]; high = inf: any finite value from low; open_low: low excluded."""

    low: float
    high: float = math.inf
    open_low: bool = False

    @property
    def constraints(self) -> str:
        if math.isinf(self.high):
            return f"finite, {'>' if self.open_low else '>='} {_number(self.low)}"
        return f"in {'(' if self.open_low else '['}{_number(self.low)}, {_number(self.high)}]"

    def __call__(self, value: object) -> str | None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be a number, got {value!r}"
        if not math.isfinite(value):
            return f"must be finite, got {value!r}"
        if value < self.low or (self.open_low and value == self.low) or value > self.high:
            return f"must be {self.constraints.removeprefix('finite, ')}, got {value!r}"
        return None


positive = Range(0.0, open_low=True)
non_negative = Range(0.0)


def in_range(low: float, high: float) -> Range:
    return Range(low, high)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: object
    description: str
    validate: Validator | None = None
    read_only: bool = False

    @property
    def range(self) -> Range | None:
        return self.validate if isinstance(self.validate, Range) else None

    @property
    def constraints(self) -> str:
        """The rule in words (ParameterDescriptor.additional_constraints), e.g. 'in [0, 3]'."""
        return str(getattr(self.validate, "constraints", ""))

    def check(self, value: object) -> str | None:
        if self.range is not None and _is_int(self.default) and not _is_int(value):
            return f"must be an integer, got {value!r}"
        return self.validate(value) if self.validate is not None else None


def descriptor(spec: ParamSpec):
    """Return the ParameterDescriptor of `spec`: description, type, read-only, range and constraints."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.parameter import Parameter

    result = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                 additional_constraints=spec.constraints,
                                 type=Parameter.Type.from_parameter_value(spec.default).value)
    bounds = spec.range
    if bounds is not None and _is_int(spec.default):
        low = math.floor(bounds.low) + 1 if bounds.open_low else math.ceil(bounds.low)
        high = INT64_MAX if math.isinf(bounds.high) else math.floor(bounds.high)
        result.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    elif bounds is not None and isinstance(spec.default, float):
        high = sys.float_info.max if math.isinf(bounds.high) else float(bounds.high)  # the max refuses inf
        result.floating_point_range = [FloatingPointRange(from_value=float(bounds.low), to_value=high, step=0.0)]
    return result


def declare(node, specs: list[ParamSpec]) -> dict[str, object]:
    """Declare every spec on `node` with its descriptor; returns the values in effect.

    A value given at startup of the wrong type or outside the range raises StartupError
    naming the parameter (the node refuses to start, no traceback).
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values = {}
    for spec in specs:
        try:
            if node.has_parameter(spec.name):  # declared by rclpy itself (use_sim_time): describe it
                node.set_descriptor(spec.name, descriptor(spec))
                values[spec.name] = node.get_parameter(spec.name).value
            else:
                values[spec.name] = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        except InvalidParameterTypeException as exc:
            given = re.search(r"to '(.*)' of type '(\w+)'", str(exc))
            got = f"{given.group(2).lower().replace('_array', '[]')} {given.group(1)}" if given else str(exc)
            raise StartupError(f"parameter {spec.name}: must be of type {type_name(spec.default)} "
                               f"(default {spec.default!r}), got {got}") from None
        except InvalidParameterValueException as exc:
            given = re.search(r"value \((.*)\) for parameter", str(exc))
            rule = spec.constraints or str(exc).split("Reason: ", 1)[-1]
            raise StartupError(f"parameter {spec.name}: {given.group(1) if given else 'the value'} refused: must be "
                               f"{rule}") from None
    return values


def type_name(value: object) -> str:
    """Return the ROS parameter type of a default, as `ros2 param describe` names it (double, string[], ...)."""
    from rclpy.parameter import Parameter

    return Parameter.Type.from_parameter_value(value).name.lower().replace("_array", "[]")


def first_problem(specs: list[ParamSpec], values: dict[str, object]) -> str | None:
    """Return the first invalid value among `values` as 'name: reason', or None."""
    by_name = {s.name: s for s in specs}
    for name, value in values.items():
        spec = by_name.get(name)
        if spec is not None:
            reason = spec.check(value)
            if reason:
                return f"{name}: {reason}"
    return None


def reject_reason(specs: list[ParamSpec], name: str, value: object) -> str | None:
    """Why `name := value` is refused at run time (unknown or invalid), or None.

    rclpy's own parameters (use_sim_time) are accepted: rclpy checks their type and acts on them.
    """
    spec = next((s for s in specs if s.name == name), None)
    if spec is None:
        return None if name in ROS_STANDARD_PARAMETERS else f"unknown parameter {name!r}"
    reason = spec.check(value)
    return f"{name}: {reason}" if reason else None


def handle_help(prog: str, summary: str, specs: list[ParamSpec], argv: list[str] | None = None) -> None:
    """Print usage and the parameter table and exit when --help/-h is given (no ROS needed)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    lines = []
    for s in specs:
        notes = ", ".join(n for n in (s.constraints, "read-only" if s.read_only else "") if n)
        lines.append(f"  {s.name} (default {s.default!r}){f' [{notes}]' if notes else ''}\n      {s.description}")
    parser = argparse.ArgumentParser(
        prog=prog, description=summary, formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f"{prog} [--ros-args -p name:=value ... --params-file FILE -r from:=to]",
        epilog="ROS parameters:\n" + "\n".join(lines))
    parser.parse_args(args)
