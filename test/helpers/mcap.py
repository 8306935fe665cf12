"""The MCAP record layout of a written bag (for tests that corrupt chosen records)."""

from __future__ import annotations

import struct
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"


def mcap_file(bag: Path) -> Path:
    """The one ``.mcap`` file of a bag folder."""
    (path,) = Path(bag).glob("*.mcap")
    return path


def summary_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, record length) of every record of the MCAP summary section (footer
    last)."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 37 + 9)[0]
    records, pos = [], summary_start
    while pos < len(data) - 8:
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        records.append((op, pos, length))
        if op == 0x02:  # footer
            break
        pos += 9 + length
    return records


def data_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, length) of the records of the data section (header, chunks,
    indexes...)."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 37 + 9)[0]
    records, pos = [], len(MAGIC)
    while pos < summary_start:
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        records.append((op, pos, length))
        pos += 9 + length
    return records
