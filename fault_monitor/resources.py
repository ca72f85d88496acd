"""Where the package's shipped files (URDF, model, configs, layouts) are found.

From a source checkout (make, pip -e) they are read in place, so a retrained model is
used at once; from a colcon install they come from share/fault_monitor.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = "fault_monitor"
SOURCE_ROOT = Path(__file__).resolve().parent.parent


def share_path(relative: str) -> Path:
    """Return the absolute path of a shipped file, `relative` such as 'models/dcnn.pt'."""
    in_source = SOURCE_ROOT / relative
    if (SOURCE_ROOT / "package.xml").is_file() and in_source.exists():
        return in_source
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return in_source
    try:
        return Path(get_package_share_directory(PACKAGE)) / relative
    except PackageNotFoundError:
        return in_source
