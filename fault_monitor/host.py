"""What machine a figure was measured on: written beside every bench and comparison result."""

from __future__ import annotations

import os
from pathlib import Path


def cpu_description() -> str:
    """Return e.g. "2 CPUs Intel(R) Xeon(R) Processor" (the model name from /proc/cpuinfo, when readable)."""
    model = ""
    try:
        model = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                     if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{os.cpu_count()} CPUs {model}".strip()
