"""Message type names from bag files are untrusted.

Only ROS identifiers of installed interface packages are imported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parent.parent / ".venv"))

from fault_monitor.ros.msg_types import MessageTypeError, message_class, split_type_name  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name, match", [
    ("this/msg/JointState", "no interface file for this/msg/JointState"),
    ("os/msg/Path", "no interface file for os/msg/Path"),
    ("./msg/X", "package '.' is not a ROS package name"),
    ("../../etc/msg/Passwd", "expected pkg/msg/Type"),
    ("sensor_msgs/msg/../JointState", "expected pkg/msg/Type"),
    ("sensor_msgs/msg/joint_state", "not a ROS message name"),
    ("Sensor_msgs/msg/JointState", "not a ROS package name"),
    ("sensor__msgs/msg/JointState", "not a ROS package name"),
    ("sensor_msgs/srv/JointState", "expected pkg/msg/Type"),
    ("", "at most 256 characters"),
    ("a" * 10_000 + "/msg/JointState", "at most 256 characters"),
    ("sensor_msgs/msg/" + "A" * 300, "at most 256 characters"),
    ("sensor_msgs/msg/JointState\x00", "not a ROS message name"),
])
def test_bad_type_names_are_refused_with_the_reason(name, match):
    with pytest.raises(MessageTypeError, match=match):
        message_class(name)


def test_non_string_names_are_refused():
    for name in (None, 3, b"sensor_msgs/msg/JointState", ["sensor_msgs", "JointState"]):
        with pytest.raises(MessageTypeError, match="not a message type name"):
            split_type_name(name)


def test_installed_types_still_resolve_in_both_spellings():
    from sensor_msgs.msg import JointState

    assert message_class("sensor_msgs/msg/JointState") is JointState
    assert message_class("sensor_msgs/JointState") is JointState
    assert message_class(" diagnostic_msgs/msg/DiagnosticArray ").__name__ == "DiagnosticArray"


def test_a_bag_naming_any_module_imports_nothing(tmp_path):
    """A bag whose schemas name `this`, `os`, `tabnanny`, ... is read in a fresh process: none is imported."""
    script = f"""
import json, sys
from mcap.writer import Writer
names = ["this/msg/JointState", "tabnanny/msg/JointState", "os/msg/Path", "./msg/X", "", "x" * 5000]
with open({str(tmp_path / "hostile.mcap")!r}, "wb") as f:
    w = Writer(f)
    w.start(profile="ros2", library="test")
    for i, name in enumerate(names):
        channel = w.register_channel(f"/t{{i}}", "cdr", w.register_schema(name, "ros2msg", b"int32 x"))
        w.add_message(channel, 1, b"\\x00\\x01\\x00\\x00\\x05\\x00\\x00\\x00", 1)
    w.finish()
before = set(sys.modules)
from fault_monitor.bag import read_bag
messages, report = read_bag({str(tmp_path / "hostile.mcap")!r})
print(json.dumps({{"imported": sorted({{"this", "tabnanny", "os.msg"}} & set(sys.modules)),
                  "messages": len(messages), "skipped": sum(report.skipped.values()), "warnings": report.warnings}}))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out == {"imported": [], "messages": 0, "skipped": 6, "warnings": out["warnings"]}
    assert any("this/msg/JointState is not installed" in w for w in out["warnings"])
    assert any("package '.' is not a ROS package name" in w for w in out["warnings"])
