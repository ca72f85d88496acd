"""Output locations, checked before the work that fills them (a refusal after a training run loses the run).

`prepare_directory` is what every command that writes files calls on the directory its
outputs go to, before reading its inputs: it names the obstacle (a file on the way, a
directory it cannot create) as an OutputPathError, a ValueError each command's main turns
into its one-line refusal.
"""

from __future__ import annotations

from pathlib import Path


class OutputPathError(ValueError):
    """An output that cannot be written where it was asked for; the message says why."""


def prepare_directory(directory: Path, what: str, shown: Path | None = None, create: bool = True) -> Path:
    """Check that `directory` can be one, create it (and its parents) if asked; OutputPathError names the obstacle."""
    for ancestor in (directory, *directory.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise OutputPathError(f"{what} {shown or directory}: {ancestor} is a file, not a directory")
            break
    if not create:
        return directory
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"{what} {shown or directory}: cannot create {directory} ({exc.strerror})") from None
    return directory
