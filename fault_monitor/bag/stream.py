"""Walking an MCAP data section record by record, across damage.

`data_records` yields the top-level records in file order. When a record's framing is
lost (unknown opcode, a length running past the data, a chunk whose length disagrees with
the summary's chunk index) it resumes at the next chunk the summary indexes, or stops;
either way the stretch skipped is reported as damage, and so is a file that ends without
data end, summary and footer. `chunk_records` does the same inside an inflated chunk.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import NamedTuple

from fault_monitor.bag.records import (OP_CHUNK, OP_DATA_END, OP_FOOTER, OPCODES, RECORD, RECORD_HEADER_SIZE,
                                       RecordError, Summary)

DamageSink = Callable[[int, int, str], None]


class Record(NamedTuple):
    op: int
    offset: int          # of the record header, in the file (or in the chunk)
    start: int           # body start
    end: int             # body end


def data_records(buf, size: int, summary: Summary | None, damage: DamageSink,
                 warn: Callable[[str], None]) -> Iterator[Record]:
    """Yield the data section's records (magic to data end, or to the summary); damage reported as met."""
    limit = summary.start if summary is not None else size
    pos = 8
    data_end = False
    while pos < limit:
        if pos + RECORD_HEADER_SIZE > size:
            damage(pos, size - pos, f"file ends inside a record header ({size - pos} of 9 bytes)")
            return
        op, length = RECORD(buf, pos)
        end = pos + RECORD_HEADER_SIZE + length
        if _framing_lost(op, length, pos, end, limit, summary):
            resume = summary.next_chunk_after(pos) if summary is not None else None
            if end > size and op in OPCODES and resume is None:
                damage(pos, size - pos, f"file ends inside a {OPCODES[op]} record ({size - pos} of "
                       f"{RECORD_HEADER_SIZE + length} bytes): truncated (or its length is damaged)")
                return
            if resume is None:
                damage(pos, limit - pos, f"record framing lost (opcode 0x{op:02x}, length {length}); "
                       "the rest of the file cannot be located without a summary")
                return
            damage(pos, resume - pos, f"record framing lost (opcode 0x{op:02x}, length {length}); "
                   f"resuming at the next indexed chunk (byte {resume})")
            pos = resume
            continue
        if op in (OP_DATA_END, OP_FOOTER):
            data_end = op == OP_DATA_END
            pos = end
            break
        yield Record(op, pos, pos + RECORD_HEADER_SIZE, end)
        pos = end
    if summary is None:
        if not data_end:
            damage(pos, 0, "file ends without data end, summary and footer: the writer did not "
                   "finish (killed?); everything before this byte was read")
        elif pos < size:
            damage(pos, 0, "data end found but no valid footer: the summary is missing")
    elif not data_end:
        warn("no data end record before the summary")


def _framing_lost(op: int, length: int, pos: int, end: int, limit: int, summary: Summary | None) -> bool:
    if op not in OPCODES or end > limit:
        return True
    if summary is not None and op == OP_CHUNK and pos in summary.chunk_lengths:
        return summary.chunk_lengths[pos] != RECORD_HEADER_SIZE + length
    return False


def chunk_records(raw: bytes) -> Iterator[Record]:
    """Yield the records inside an inflated chunk; RecordError (after those before it) when its framing breaks."""
    q, end = 0, len(raw)
    while q < end:
        if q + RECORD_HEADER_SIZE > end:
            raise RecordError(f"chunk: record at +{q} is cut off")
        op, length = RECORD(raw, q)
        nxt = q + RECORD_HEADER_SIZE + length
        if op not in OPCODES or nxt > end:
            raise RecordError(f"chunk: record framing lost at +{q} (opcode 0x{op:02x})")
        yield Record(op, q, q + RECORD_HEADER_SIZE, nxt)
        q = nxt
