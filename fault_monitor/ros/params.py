"""Declaring ROS parameters from one table: descriptions, defaults, validation, --help text.

Each node lists its parameters once (ParamSpec); the same table declares them with
descriptors, validates values on set (returning the reason to `ros2 param set`), and
prints the node's --help without starting ROS.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass

Validator = Callable[[object], str | None]  # returns the reason a value is rejected, or None


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: object
    description: str
    validate: Validator | None = None
    read_only: bool = False

    def check(self, value: object) -> str | None:
        return self.validate(value) if self.validate is not None else None


def positive(value: object) -> str | None:
    return None if isinstance(value, (int, float)) and value > 0 else f"must be > 0, got {value!r}"


def non_negative(value: object) -> str | None:
    return None if isinstance(value, (int, float)) and value >= 0 else f"must be >= 0, got {value!r}"


def in_range(low: float, high: float) -> Validator:
    def check(value: object) -> str | None:
        ok = isinstance(value, (int, float)) and low <= value <= high
        return None if ok else f"must lie in [{low}, {high}], got {value!r}"
    return check


def declare(node, specs: list[ParamSpec]) -> dict[str, object]:
    """Declare every spec on `node` with a descriptor; returns the values in effect."""
    from rcl_interfaces.msg import ParameterDescriptor

    values = {}
    for spec in specs:
        descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
        values[spec.name] = node.declare_parameter(spec.name, spec.default, descriptor).value
    return values


def first_problem(specs: list[ParamSpec], values: dict[str, object]) -> str | None:
    """The first invalid value among `values` as 'name: reason', or None."""
    by_name = {s.name: s for s in specs}
    for name, value in values.items():
        spec = by_name.get(name)
        if spec is not None:
            reason = spec.check(value)
            if reason:
                return f"{name}: {reason}"
    return None


def reject_reason(specs: list[ParamSpec], name: str, value: object) -> str | None:
    """Why `name := value` is refused at run time (unknown or invalid), or None."""
    spec = next((s for s in specs if s.name == name), None)
    if spec is None:
        return f"unknown parameter {name!r}"
    reason = spec.check(value)
    return f"{name}: {reason}" if reason else None


def handle_help(prog: str, summary: str, specs: list[ParamSpec], argv: list[str] | None = None) -> None:
    """Print usage and the parameter table and exit when --help/-h is given (no ROS needed)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    lines = [f"  {s.name} (default {s.default!r}){' [read-only]' if s.read_only else ''}\n      {s.description}"
             for s in specs]
    parser = argparse.ArgumentParser(
        prog=prog, description=summary, formatter_class=argparse.RawDescriptionHelpFormatter,
        usage=f"{prog} [--ros-args -p name:=value ... --params-file FILE -r from:=to]",
        epilog="ROS parameters:\n" + "\n".join(lines))
    parser.parse_args(args)
