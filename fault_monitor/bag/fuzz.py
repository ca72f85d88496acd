"""Fuzzing the bag readers and the JointState decoders: random mutations of valid bags, the contract checked on each.

    results = fuzz_format("mcap", original_path, cases=1000, seed=1, workdir=tmp)
    failures = [r for r in results if r.problem]

The contract, for any bytes: opening raises nothing but BagError, and its message names the
file; iterating raises nothing; every message handed out goes through decode_message and,
for a JointState, through parse_layout/decode_run without an exception; no message goes
missing unreported (fewer messages than the original held -> the report names damage, lost
or skipped messages, or a warning); and no case takes longer than a CPU-time deadline (a
hang). Mutations are seeded (numpy's Generator): a failing case is rerun from its seed.
"""

from __future__ import annotations

import signal
import time
from collections import Counter
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fault_monitor.bag import samples
from fault_monitor.bag.decode import decode_message
from fault_monitor.bag.errors import BagError
from fault_monitor.bag.formats import open_bag
from fault_monitor.bag.joint_states import decode_run, parse_layout

JOINT_STATE = "sensor_msgs/msg/JointState"
FORMATS = ("mcap", "mcap_plain", "ros1", "ros1_bz2", "sqlite3", "directory")
T0 = 1_700_000_000_000_000_000


class CaseTimeout(Exception):
    pass


@dataclass
class CaseResult:
    fmt: str
    case: int
    mutation: str
    seconds: float
    opened: bool
    messages: int
    problem: str          # '' when the contract held


def _extreme_u32(rng: np.random.Generator, n: int) -> bytes:
    return int(rng.choice([0, 1, 0xFFFFFFFF, 0x7FFFFFFF, n, n + 1, rng.integers(0, 1 << 32)])).to_bytes(4, "little")


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One random mutation of `data`, and what it was (for the report of a failing case)."""
    b, n = bytearray(data), len(data)
    at = int(rng.integers(0, max(n, 1)))
    span = int(rng.integers(1, 65))
    kind = str(rng.choice(["flip", "byte", "zeros", "random", "truncate", "insert", "delete", "duplicate", "length"]))
    if kind == "flip" and n:
        b[at] ^= 1 << int(rng.integers(0, 8))
    elif kind == "byte" and n:
        b[at] = int(rng.integers(0, 256))
    elif kind == "zeros":
        b[at:at + span] = bytes(len(b[at:at + span]))
    elif kind == "random":
        b[at:at + span] = rng.integers(0, 256, len(b[at:at + span]), dtype=np.uint8).tobytes()
    elif kind == "truncate":
        del b[at:]
    elif kind == "insert":
        b[at:at] = rng.integers(0, 256, span, dtype=np.uint8).tobytes()
    elif kind == "delete":
        del b[at:at + span]
    elif kind == "duplicate":
        b[at:at] = bytes(b[at:at + span])
    else:  # a length or count field set to an extreme value
        b[at:at + 4] = _extreme_u32(rng, n)
    return bytes(b), f"{kind} at {at}" + (f" ({span} bytes)" if kind in ("zeros", "random", "insert", "delete",
                                                                         "duplicate") else "")


@contextmanager
def cpu_deadline(seconds: float):
    """Raise CaseTimeout when the block uses more than `seconds` of CPU (SIGVTALRM: pytest-timeout keeps SIGALRM)."""
    def expire(signum, frame):
        raise CaseTimeout(f"over {seconds:g} s of CPU")
    previous = signal.signal(signal.SIGVTALRM, expire)
    signal.setitimer(signal.ITIMER_VIRTUAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_VIRTUAL, 0)
        signal.signal(signal.SIGVTALRM, previous)


def check_joint_state(data: bytes, rejects: Counter) -> None:
    """Everything replay does with a JointState's bytes; raises only if a decoder breaks its contract."""
    layout = parse_layout(data, rejects)
    if layout is not None:
        block, n = decode_run([data, data], layout)
        if n not in (0, 2) or block.position.shape[0] != n:
            raise AssertionError(f"decode_run decoded {n} of 2 identical messages")
    decode_message(data, JOINT_STATE)


def read_everything(path: Path, original: int, known: frozenset = frozenset()) -> tuple[bool, int, str]:
    """Read one possibly damaged bag: (opened, messages handed out, contract problem or '').

    known: the original's (type, bytes) pairs, which need no second trip through the decoders.
    """
    try:
        reader = open_bag(path)
    except BagError as exc:
        return False, 0, "" if path.name in str(exc) else f"BagError does not name the file: {exc}"
    rejects: Counter = Counter()
    with reader:
        count = 0
        for m in reader:
            count += 1
            if not isinstance(m.data, bytes):
                return True, count, f"message data is {type(m.data).__name__}"
            if (m.type_name, m.data) in known:
                continue
            if m.type_name == JOINT_STATE:
                check_joint_state(m.data, rejects)
            else:
                decode_message(m.data, m.type_name)
        report = reader.report
        report.describe()
    if count < original and not (report.damage or report.lost or report.skipped or report.warnings):
        return True, count, f"{original - count} messages missing and nothing reported"
    return True, count, ""


def fuzz_format(fmt: str, original: Path, cases: int, seed: int, workdir: Path,
                deadline_s: float = 10.0) -> list[CaseResult]:
    """`cases` mutations of one original bag (a file, or a directory: its storage file and metadata.yaml)."""
    rng = np.random.default_rng(seed)
    target_of = _directory_targets(original) if original.is_dir() else {original.name: original}
    with open_bag(original) as reader:
        known = frozenset((m.type_name, m.data) for m in reader)
        total = reader.report.message_count
    results = []
    for case in range(cases):
        name = str(rng.choice(sorted(target_of)))
        case_dir = workdir / f"{fmt}_{case % 2}"
        mutated_path, mutation = _mutated_copy(original, target_of, name, case_dir, rng)
        start = time.process_time()
        try:
            with cpu_deadline(deadline_s):
                opened, messages, problem = read_everything(mutated_path, total, known)
        except Exception as exc:  # noqa: BLE001 - exactly what the fuzzer is looking for
            opened, messages, problem = True, -1, f"{type(exc).__name__}: {exc}"
        results.append(CaseResult(fmt, case, f"{name}: {mutation}", time.process_time() - start, opened, messages,
                                  problem))
    return results


def _directory_targets(directory: Path) -> dict[str, Path]:
    return {p.name: p for p in sorted(directory.iterdir()) if p.is_file()}


def _mutated_copy(original: Path, target_of: dict[str, Path], name: str, case_dir: Path,
                  rng: np.random.Generator) -> tuple[Path, str]:
    """Copy the original bag with `name` mutated; return (the bag's path in the copy, the mutation)."""
    case_dir.mkdir(parents=True, exist_ok=True)
    mutation = ""
    for other, source in target_of.items():
        data = source.read_bytes()
        if other == name:
            data, mutation = mutate(data, rng)
        (case_dir / other).write_bytes(data)
    return (case_dir if original.is_dir() else case_dir / original.name), mutation


def fuzz_joint_states(cases: int, seed: int) -> list[CaseResult]:
    """Mutated JointState CDR through parse_layout, decode_run and decode_message."""
    rng = np.random.default_rng(seed)
    valid = [m for _, m, _ in sample_messages(8)]
    results = []
    rejects: Counter = Counter()
    for case in range(cases):
        data, mutation = mutate(samples.cdr_bytes(valid[case % len(valid)]), rng)
        start = time.process_time()
        problem = ""
        try:
            check_joint_state(data, rejects)
        except Exception as exc:  # noqa: BLE001 - exactly what the fuzzer is looking for
            problem = f"{type(exc).__name__}: {exc}"
        results.append(CaseResult("joint_state", case, mutation, time.process_time() - start, True, 1, problem))
    return results


def sample_messages(n: int) -> list[tuple[str, object, int]]:
    """Make JointStates of 6 joints at 1 kHz (varied names and array lengths) and a /fault_truth every 20 ms."""
    from fault_monitor.labels import HEALTHY
    from fault_monitor.ros.fault_label import TruthEntry, fault_truth_message
    from sim_joint.messages import joint_state

    rng = np.random.default_rng(0)
    names = [f"joint_{i}" for i in range(6)]
    out: list[tuple[str, object, int]] = []
    for k in range(n):
        stamp = T0 + k * 1_000_000
        effort = rng.normal(size=6) if k % 7 else np.zeros(0)
        out.append(("/joint_states", joint_state(names, stamp, rng.normal(size=6), rng.normal(size=6), effort), stamp))
        if k % 20 == 0:
            truth = fault_truth_message([TruthEntry(joint=j, label=HEALTHY, since_ns=T0) for j in names], "arm", stamp)
            out.append(("/fault_truth", truth, stamp))
    return out


def write_originals(workdir: Path, n: int = 60) -> dict[str, Path]:
    """One small valid bag per fuzzed format."""
    messages = sample_messages(n)
    workdir.mkdir(parents=True, exist_ok=True)
    writers: dict[str, Callable[[], Path]] = {
        "mcap": lambda: samples.write_mcap(workdir / "orig.mcap", messages, chunk_duration_s=0.02),
        "mcap_plain": lambda: samples.write_mcap_library(workdir / "plain.mcap", messages, compression="none",
                                                         chunk_size=2048),
        "ros1": lambda: samples.write_ros1(workdir / "orig.bag", messages),
        "ros1_bz2": lambda: samples.write_ros1(workdir / "bz2.bag", messages, compression="bz2"),
        "sqlite3": lambda: next((samples.write_rosbags_directory(workdir / "sq", messages)).glob("*.db3")),
        "directory": lambda: samples.write_mcap_directory(workdir / "dir", messages, parts=2),
    }
    return {fmt: make() for fmt, make in writers.items()}
