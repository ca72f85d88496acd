"""Output locations, checked before the work that fills them (a refusal after a training run loses the run).

`prepare_directory` (a directory of outputs) and `prepare_file` (one output file) are what
every command that writes files calls before reading its inputs: they name the obstacle (a
file on the way, a directory where a file should go, a directory it cannot create, a path
it cannot check) as an OutputPathError, a ValueError each command's main turns into its
one-line refusal.
"""

from __future__ import annotations

from pathlib import Path


class OutputPathError(ValueError):
    """An output that cannot be written where it was asked for; the message says why."""


def prepare_file(path: Path, what: str) -> Path:
    """Check that a file can be written at `path`: no file on the way, and `path` itself not a directory."""
    prepare_directory(path.parent, what, path, create=False)
    try:
        is_directory = path.is_dir()
    except OSError as exc:
        raise OutputPathError(f"{what} {path}: cannot check it ({exc.strerror})") from None
    if is_directory:
        raise OutputPathError(f"{what} {path}: is a directory; name the file")
    return path


def prepare_directory(directory: Path, what: str, shown: Path | None = None, create: bool = True) -> Path:
    """Check that `directory` can be one, create it (and its parents) if asked; OutputPathError names the obstacle."""
    for ancestor in (directory, *directory.parents):
        try:
            exists = ancestor.exists()   # raises for a name too long, or a directory this user may not search
        except OSError as exc:
            raise OutputPathError(f"{what} {shown or directory}: cannot check {ancestor} ({exc.strerror})") from None
        if exists:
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
