"""The recorder's output file: unbuffered, aware of MCAP record boundaries, and able to close a
recording on a full disk as a valid MCAP (mcap's own ``make_reader`` reads it).

The mcap writer (unchunked) hands each whole record to one ``write`` call, so the end of every
successful call is a record boundary. A failed write (``ENOSPC``, ``EIO``) is cut back to the
last boundary. Closing after a failure writes ``DataEnd`` + ``Footer`` (no summary) + magic at
the last boundary whose filesystem block has room for them, dropping the newest records until
it fits: truncating frees their blocks, so a file that ends cleanly is always possible.
"""

from __future__ import annotations

import contextlib
import os
from collections import deque
from collections.abc import Callable
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer
from mcap.writer import MCAP0_MAGIC

#: how many of the newest record boundaries are kept as places to end a recording cut short
KEEP_BOUNDARIES = 256


def closing_bytes() -> bytes:
    """DataEnd, a Footer without summary (``summary_start`` 0), and the closing magic."""
    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    return builder.end() + MCAP0_MAGIC


def open_raw(path: str) -> IO[bytes]:
    return open(path, "wb", buffering=0)  # noqa: SIM115 - owned and closed by RecordFile


class RecordFile:
    """A binary file for ``mcap.writer.Writer``: ``write``, ``tell``, ``flush`` and boundaries."""

    def __init__(self, path: str, opener: Callable[[str], IO[bytes]] = open_raw) -> None:
        self.raw = opener(path)
        self.pos = 0
        self.boundaries: deque[int] = deque(maxlen=KEEP_BOUNDARIES)
        self.data_start = 0  # the first place a recording may end (after header and schemas)
        self.error: OSError | None = None

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """All of ``data`` or, on an error, nothing: the file is cut back and the error raised."""
        if self.error is not None:
            raise self.error
        view, start = memoryview(data), self.pos
        try:
            while view:
                n = self.raw.write(view)
                if not n:  # a raw write of 0 bytes: no room left
                    raise OSError(28, os.strerror(28))
                view, self.pos = view[n:], self.pos + n
        except OSError as exc:
            self.error = exc
            self._cut(start)
            raise
        self.boundaries.append(self.pos)
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        """Unbuffered: each record is already the kernel's; nothing to hand over."""

    def sync(self) -> None:
        """fsync; a failure here (delayed allocation, EIO) ends the recording like a write."""
        try:
            os.fsync(self.raw.fileno())
        except OSError as exc:
            self.error = exc
            raise

    def mark_data_start(self) -> None:
        self.data_start = self.pos
        self.boundaries.clear()
        self.boundaries.append(self.pos)

    def _cut(self, at: int) -> None:
        # truncating never needs space; if even that fails the reader stops at the cut
        with contextlib.suppress(OSError):
            self.raw.truncate(at)
            self.raw.seek(at)
        self.pos = at

    def end_at_last_record(self, candidates: list[int]) -> int | None:
        """Close the data section at the newest of ``candidates`` that takes the closing records;
        returns that offset, or None when none did (the file is then cut to ``data_start``)."""
        tail = closing_bytes()
        for at in sorted({c for c in candidates if c >= self.data_start}, reverse=True):
            self._cut(at)
            try:
                written = 0
                while written < len(tail):
                    n = self.raw.write(tail[written:])
                    if not n:
                        raise OSError(28, os.strerror(28))
                    written += n
                return at
            except OSError:
                continue
        self._cut(self.data_start)
        return None

    def close(self) -> None:
        self.raw.close()
