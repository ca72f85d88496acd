"""The code version recorded in every artefact (model metadata, datasets, bags)."""

from __future__ import annotations

import subprocess
from functools import lru_cache

from fault_monitor import __version__
from fault_monitor.resources import SOURCE_ROOT


@lru_cache(maxsize=1)
def code_version() -> str:
    """'<package version>+g<commit>[.dirty]' in a git checkout, else the package version."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=SOURCE_ROOT,
                                capture_output=True, text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=SOURCE_ROOT,
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+g{commit}{'.dirty' if dirty else ''}"
