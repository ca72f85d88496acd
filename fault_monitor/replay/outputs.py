"""Where replay's inputs come from and its outputs go.

Inputs: each BAG argument is a bag file (.mcap, .db3, .bag), a rosbag2 directory (it holds
metadata.yaml: ONE bag, split files and all), or a directory of bags (a fleet: its bag
files and rosbag2 subdirectories, not recursing further).

Outputs never land beside the bag unless asked: by default in ./replay_out/ (git-ignored
in this repository), as <bag>.replay.mcap plus .report.json, .report.md, .timeline.png.
`--out X.mcap` names the output bag of a single replay; `--out DIR` names the directory
(always, for a fleet). A path that cannot be a directory (a file on the way) is refused
with the reason before anything is read.
"""

from __future__ import annotations

from pathlib import Path

from fault_monitor.output_paths import prepare_directory
from fault_monitor.replay.options import UsageError

DEFAULT_OUT_DIR = Path("replay_out")
BAG_SUFFIXES = (".mcap", ".db3", ".bag")
METADATA_FILE = "metadata.yaml"


def is_rosbag2_directory(path: Path) -> bool:
    return path.is_dir() and (path / METADATA_FILE).is_file()


def expand_bags(arguments: list[Path]) -> tuple[list[Path], bool]:
    """(bags, fleet): every bag the arguments name; fleet when more than one bag or a directory of bags."""
    bags: list[Path] = []
    fleet = len(arguments) > 1
    for path in arguments:
        if not path.exists():
            raise UsageError(f"{path}: no such file or directory")
        if path.is_dir() and not is_rosbag2_directory(path):
            found = sorted(p for p in path.iterdir() if (p.is_file() and p.suffix in BAG_SUFFIXES)
                           or is_rosbag2_directory(p))
            if not found:
                raise UsageError(f"{path}: a directory with no bags in it (no {', '.join(BAG_SUFFIXES)} files, no "
                                 f"{METADATA_FILE})")
            bags += found
            fleet = True
        else:
            bags.append(path)
    return bags, fleet


def bag_stem(bag: Path) -> str:
    if bag.name == METADATA_FILE:
        return bag.parent.name
    return bag.name if bag.is_dir() else bag.stem


def output_stems(bags: list[Path]) -> list[str]:
    """One output name per bag, unique (a-1.replay.mcap for a second bag named a)."""
    out: list[str] = []
    for bag in bags:
        stem, n = bag_stem(bag), 1
        while (f"{stem}-{n}" if n > 1 else stem) in out:
            n += 1
        out.append(f"{stem}-{n}" if n > 1 else stem)
    return out


def output_bag(out: Path | None, stem: str) -> Path:
    """Return the output .mcap of a single replay, checked.

    Its directory is made when the writer opens (a replay that fails before that leaves nothing behind).
    """
    if out is not None and out.suffix == ".mcap":
        if out.is_dir():
            raise UsageError(f"--out {out}: a directory; name the output bag (x.mcap) or pass the directory "
                             "without .mcap")
        prepare_directory(out.parent, "--out", out, create=False)
        return out
    directory = prepare_directory(out if out is not None else DEFAULT_OUT_DIR, "--out", create=False)
    return directory / f"{stem}.replay.mcap"
