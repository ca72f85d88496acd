"""rosbag2 bag directories: metadata.yaml and its storage files (mcap or sqlite3, split bags included).

    DirectoryBagReader("run/", open_file=...)    # usually through fault_monitor.bag.open_bag

The storage files are read in the order metadata.yaml lists them, each by the reader its
content calls for (the project's MCAP reader, with its damage tolerance, or the rosbags
sqlite3 reader); the report adds them up and names each part's damage by its file.
rosbag2's zstd compression is undone: per message (compression_mode message) or per file
(compression_mode file: each file is inflated into a temporary directory first), never to
more than records.MAX_RATIO times the compressed size.

Bad input: a directory without metadata.yaml is read from the .mcap/.db3 files it holds (in
name order, with a warning) and is refused only when it holds none; metadata.yaml naming
missing or unreadable files: the others are read, each missing one is reported as damage
(with the messages metadata.yaml gives it counted lost), BagError only when none can be
read; an unknown storage plugin, compression mode or format, or a metadata.yaml that is no
rosbag2 metadata: BagError naming the file and the problem.
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePath

import yaml
import zstandard

from fault_monitor.bag.errors import BagError, one_line
from fault_monitor.bag.records import MAX_RATIO
from fault_monitor.bag.rosbag2 import load_yaml
from fault_monitor.bag.report import BagMessage, ChannelInfo, Damage, ReadReport, combined_report

METADATA_FILE = "metadata.yaml"
MAX_METADATA_BYTES = 16 << 20
STORAGE_PLUGINS = ("mcap", "sqlite3")
STORAGE_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
COMPRESSION_MODES = ("", "file", "message")

FileOpener = Callable[..., object]   # open_file(path, topics, transform=...) -> a bag reader


@dataclass
class BagLayout:
    """Where a directory's messages are: storage plugin, files in order, compression."""

    directory: Path
    storage: str
    files: list[Path]
    compression_mode: str = ""
    counts: dict[str, int] = field(default_factory=dict)   # messages per file, as metadata.yaml says
    topic_counts: dict[str, int] = field(default_factory=dict)   # messages per topic, as metadata.yaml says
    warnings: list[str] = field(default_factory=list)


def _natural(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def read_layout(directory: Path) -> BagLayout:
    """Return the layout of a bag directory; BagError (naming the file and the problem) when it is none."""
    metadata = directory / METADATA_FILE
    if metadata.is_file():
        return _from_metadata(directory, metadata)
    try:
        entries = sorted((p for p in directory.iterdir() if p.is_file()), key=_natural)
    except OSError as exc:
        raise BagError(f"{directory}: cannot list the directory ({exc.strerror})") from None
    files = [p for p in entries if p.suffix in STORAGE_SUFFIXES]
    if not files:
        compressed = [p.name for p in entries if p.name.endswith((".mcap.zstd", ".db3.zstd"))]
        hint = (f"; it holds compressed storage files ({', '.join(compressed[:3])}) but no metadata.yaml to say how "
                "they were compressed" if compressed else "")
        raise BagError(f"{directory}: no {METADATA_FILE} and no .mcap or .db3 files: not a rosbag2 bag directory{hint}")
    warning = (f"{directory}: no {METADATA_FILE}: reading the storage files found, in name order: "
               f"{', '.join(p.name for p in files)}")
    return BagLayout(directory, STORAGE_SUFFIXES[files[0].suffix], files, warnings=[warning])


def _from_metadata(directory: Path, metadata: Path) -> BagLayout:
    try:
        if metadata.stat().st_size > MAX_METADATA_BYTES:
            raise BagError(f"{metadata}: larger than {MAX_METADATA_BYTES} bytes: not rosbag2 metadata")
        data = load_yaml(metadata.read_text(encoding="utf-8", errors="replace"))
    except OSError as exc:
        raise BagError(f"{metadata}: cannot read ({exc.strerror})") from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise BagError(f"{metadata}: not YAML ({one_line(exc)})") from None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{metadata}: not rosbag2 metadata (no rosbag2_bagfile_information mapping)")
    storage = info.get("storage_identifier")
    if storage not in STORAGE_PLUGINS:
        raise BagError(f"{metadata}: storage plugin {storage!r} is not supported (supported: "
                       f"{', '.join(STORAGE_PLUGINS)})")
    paths = info.get("relative_file_paths")
    if not isinstance(paths, list) or not paths or not all(isinstance(p, str) and p for p in paths):
        raise BagError(f"{metadata}: relative_file_paths must list the bag's storage files")
    mode = str(info.get("compression_mode") or "").lower()
    mode = "" if mode == "none" else mode
    compression = str(info.get("compression_format") or "").lower()
    if mode not in COMPRESSION_MODES:
        raise BagError(f"{metadata}: compression mode {mode!r} is not supported (supported: file, message)")
    if mode and compression != "zstd":
        raise BagError(f"{metadata}: compression format {compression!r} is not supported (rosbag2 compresses "
                       "with zstd)")
    # Only names inside the directory, as rosbag2 resolves them: a path cannot lead elsewhere.
    return BagLayout(directory, storage, [directory / PurePath(p).name for p in paths], mode,
                     _counts(info.get("files"), "path", lambda e: PurePath(e).name),
                     _counts(info.get("topics_with_message_count"), "topic_metadata", lambda e: e.get("name")))


def _counts(entries, key: str, name_of: Callable) -> dict[str, int]:
    """{name: message_count} from metadata.yaml's files or topics_with_message_count (malformed entries ignored)."""
    out: dict[str, int] = {}
    for entry in entries if isinstance(entries, list) else []:
        try:
            name, count = name_of(entry[key]), entry["message_count"]
        except (TypeError, KeyError, AttributeError):
            continue
        if isinstance(name, str) and isinstance(count, int) and count >= 0:
            out[name] = out.get(name, 0) + count
    return out


def _inflate_message(data: bytes) -> bytes:
    try:
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=MAX_RATIO * len(data) + (1 << 20))
    except zstandard.ZstdError as exc:
        raise ValueError(f"zstd: {one_line(exc)}") from None


def _inflate_file(source: Path, target_dir: Path) -> Path:
    """Inflate a file-compressed storage file into target_dir, returning its path (BagError when it is no zstd file)."""
    target = target_dir / (source.name[:-5] if source.name.endswith(".zstd") else source.name + ".inflated")
    limit = MAX_RATIO * source.stat().st_size + (1 << 20)
    written = 0
    try:
        with open(source, "rb") as src, open(target, "wb") as dst:
            reader = zstandard.ZstdDecompressor().stream_reader(src)
            while block := reader.read(1 << 20):
                written += len(block)
                if written > limit:
                    raise BagError(f"{source}: inflates to more than {limit} bytes: damaged, not compressed")
                dst.write(block)
    except zstandard.ZstdError as exc:
        raise BagError(f"{source}: not a zstd-compressed file ({one_line(exc)})") from None
    except OSError as exc:
        raise BagError(f"{source}: cannot inflate ({exc.strerror})") from None
    return target


class DirectoryBagReader:
    """A rosbag2 directory's messages, file after file; `report` adds the parts up."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None, *, open_file: FileOpener) -> None:
        self.path = Path(path)
        self.layout = read_layout(self.path)
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._parts: list[tuple[str, object]] = []
        self._missing: list[Damage] = []
        self._lost: dict[str, int] = {}
        transform = _inflate_message if self.layout.compression_mode == "message" else None
        wanted = list(topics) if topics is not None else None
        self._wanted = set(wanted) if wanted is not None else None
        for file in self.layout.files:
            try:
                self._parts.append((file.name, open_file(self._storage_file(file), wanted, transform=transform)))
            except BagError as exc:
                self._unreadable(file, str(exc))
        if not self._parts:
            self.close()
            problems = "; ".join(d.what for d in self._missing)
            raise BagError(f"{self.path}: none of its storage files can be read: {problems}")

    def _storage_file(self, file: Path) -> Path:
        if not file.is_file():
            raise BagError(f"{file.name}: missing (named in {METADATA_FILE})")
        if self.layout.compression_mode != "file":
            return file
        if self._tmp is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="fault_monitor_bag_")
        return _inflate_file(file, Path(self._tmp.name))

    def _unreadable(self, file: Path, problem: str) -> None:
        size = file.stat().st_size if file.is_file() else 0
        count = self.layout.counts.get(file.name)
        lost = f"; the {count} messages {METADATA_FILE} gives it are lost" if count else ""
        self._missing.append(Damage(0, size, f"{problem}{lost}"))
        if count:
            self._lost[f"<file {file.name}>"] = count

    @property
    def report(self) -> ReadReport:
        report = combined_report(str(self.path), f"{self.layout.storage} directory",
                                 ((name, part.report) for name, part in self._parts), self._missing,
                                 self.layout.warnings)
        for key, n in self._lost.items():
            report.count("lost", key, n)
        if report.finished:
            self._count_unaccounted(report)
        return report

    def _count_unaccounted(self, report: ReadReport) -> None:
        """Count as lost what metadata.yaml counts per topic and the files did not hold.

        A damaged file reads short.
        """
        for topic, expected in self.layout.topic_counts.items():
            if self._wanted is not None and topic not in self._wanted:
                continue
            held = sum(getattr(report, kind).get(topic, 0) for kind in ("messages", "skipped", "lost"))
            if held < expected and not self._lost:  # a missing file's messages are counted already
                report.count("lost", topic, expected - held)
                report.complete = False

    def topics(self) -> dict[str, ChannelInfo]:
        out: dict[str, ChannelInfo] = {}
        for _, part in self._parts:
            for topic, info in part.topics().items():
                out.setdefault(topic, info)
        return out

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def messages(self) -> Iterator[BagMessage]:
        for _, part in self._parts:
            yield from part

    def close(self) -> None:
        for _, part in self._parts:
            part.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> "DirectoryBagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
