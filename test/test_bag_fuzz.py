"""Fuzzing: thousands of random mutations of valid bags of every format, and of JointState CDR, with fixed seeds.

No case may raise (anything but BagError naming the file, on opening), hang, or lose messages
without the report saying so (the contract: fault_monitor/bag/fuzz.py). The long run with
more cases is bench/fuzz_bags.py.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

os.environ.setdefault("AMENT_PREFIX_PATH", str(Path(__file__).resolve().parent.parent / ".venv"))

from fault_monitor.bag import fuzz  # noqa: E402

CASES = {"mcap": 2000, "mcap_plain": 1200, "ros1": 800, "ros1_bz2": 500, "sqlite3": 800, "directory": 600}


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    return fuzz.write_originals(tmp_path_factory.mktemp("originals"))


@pytest.fixture(autouse=True)
def quiet():
    """Silence the readers, which log every damage they meet: thousands of warnings nobody reads here."""
    logging.disable(logging.WARNING)
    yield
    logging.disable(logging.NOTSET)


def _failures(results: list[fuzz.CaseResult]) -> list[str]:
    return [f"case {r.case} ({r.mutation}): {r.problem}" for r in results if r.problem]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("fmt", sorted(CASES))
def test_mutated_bags_never_break_the_readers(originals, tmp_path, fmt):
    results = fuzz.fuzz_format(fmt, originals[fmt], CASES[fmt], seed=2026, workdir=tmp_path)
    assert len(results) == CASES[fmt]
    assert _failures(results) == []
    # the mutations reach both outcomes: files refused with a BagError, and damaged files read as far as they go
    opened = [r for r in results if r.opened]
    assert len(opened) > CASES[fmt] // 4
    if fmt not in ("sqlite3",):  # a damaged database page is refused as a whole by SQLite
        assert any(0 <= r.messages < 63 for r in opened)


@pytest.mark.timeout(60)
def test_mutated_joint_states_never_break_the_decoders():
    results = fuzz.fuzz_joint_states(4000, seed=11)
    assert _failures(results) == []


def test_the_originals_are_valid_and_the_contract_catches_silent_loss(originals, tmp_path):
    for fmt, path in originals.items():
        assert fuzz.read_everything(path, 63) == (True, 63, ""), fmt
    # a bag that lost messages without a word: the checker must call it a failure
    truncated = tmp_path / "fewer.mcap"
    fuzz.samples.write_mcap(truncated, fuzz.sample_messages(60)[:30])
    assert fuzz.read_everything(truncated, 63) == (True, 30, "33 messages missing and nothing reported")


def test_a_hang_is_reported_as_one(tmp_path):
    with pytest.raises(fuzz.CaseTimeout):
        with fuzz.cpu_deadline(0.2):
            while True:
                pass
