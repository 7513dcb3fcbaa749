"""MCAP files of fleet traffic: a writer that survives SIGKILL, a reader that survives truncation.

The writer does not chunk: the mcap writer keeps an open chunk in memory until it is full, so a
killed recorder would lose all of it. Unchunked records go straight to the file, flushed at least
every ``flush_s``; what the OS already holds survives the death of the process.
A file without its footer defeats ``mcap.reader.make_reader`` (its seeking reader reads garbage as
the footer); ``NonSeekingReader.iter_messages(log_time_order=False)`` yields the messages and then
raises ``EndOfFile`` or ``struct.error``, and may hand out a last record cut short. ``read_mcap``
streams the records the same way, stops quietly at the cut and drops a cut record.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import struct
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import IO

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from adacov.runtime.messages import StateMsg
from adacov.runtime.schema import CMD_JSON_SCHEMA, STATE_JSON_SCHEMA
from adacov.runtime.validation import StateValidator
from adacov.tools.record.record_file import KEEP_BOUNDARIES, RecordFile, open_raw

PROFILE = "adacov"
_UNBOUNDED = (-math.inf, -math.inf, math.inf, math.inf)
#: metadata record holding the coverage config (JSON) the run used, when the recorder knew it
CONFIG_METADATA = "adacov.config"


def _schema_of(key: str) -> str:
    """``adacov/<fleet>/state/<robot>`` -> state, ``adacov/<fleet>/cmd[/<robot>]`` -> cmd."""
    chunks = key.split("/")
    return chunks[2] if len(chunks) >= 3 and chunks[2] in ("state", "cmd") else "other"


class McapRecorder:
    """Append (receive time, key, payload) records to an MCAP file, one channel per key."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        clock: Callable[[], float] = time.monotonic,
        flush_s: float = 0.5,
        fsync: bool = True,
        metadata: dict[str, dict[str, str]] | None = None,
        opener: Callable[[str], IO[bytes]] = open_raw,
    ) -> None:
        if flush_s <= 0 or flush_s > 1.0:
            raise ValueError("flush_s must be in (0, 1]: at most one second may be lost")
        self.path = os.fspath(path)
        self.clock = clock
        self.flush_s = flush_s
        self.fsync = fsync
        self.metadata = metadata or {}
        self.count = 0
        self.opener = opener
        self.error: OSError | None = None  # the write error that stopped the recording
        self.summary_written = False
        self.ended_at: int | None = None  # where a recording cut short was closed
        self._file: RecordFile | None = None
        self._writer: Writer | None = None
        self._ends: deque[tuple[int, int]] = deque(maxlen=KEEP_BOUNDARIES)  # (offset, count)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._last_flush = 0.0

    def open(self) -> None:
        """Create the file and write header, metadata and schemas; an OSError closes it again."""
        self._file = RecordFile(self.path, self.opener)
        try:
            self._start()
        except OSError:
            self.close()
            raise

    def _start(self) -> None:
        assert self._file is not None
        self._writer = Writer(
            self._file,
            use_chunking=False,
            compression=CompressionType.NONE,
            index_types=IndexType.NONE,
        )
        self._writer.start(profile=PROFILE, library="adacov record")
        for name, values in self.metadata.items():
            self._writer.add_metadata(name, values)
        self._schemas = {
            "state": self._writer.register_schema(
                "adacov/state/1", "jsonschema", STATE_JSON_SCHEMA.encode()
            ),
            "cmd": self._writer.register_schema(
                "adacov/cmd/1", "jsonschema", CMD_JSON_SCHEMA.encode()
            ),
        }
        self._file.mark_data_start()
        self._last_flush = self.clock()
        self.flush(force=True)

    def _channel(self, key: str) -> int:
        if key not in self._channels:
            assert self._writer is not None
            schema_id = self._schemas.get(_schema_of(key), 0)
            self._channels[key] = self._writer.register_channel(key, "json", schema_id)
        return self._channels[key]

    def write(
        self, recv_time_s: float, key: str, payload: bytes, *, publish_time_s: float = 0.0
    ) -> None:
        """Record one message; ``recv_time_s`` (local wall clock) becomes the MCAP log time."""
        if self._writer is None:
            raise RuntimeError("recorder is not open")
        seq = _seq_of(payload)
        self._writer.add_message(
            self._channel(key),
            log_time=int(recv_time_s * 1e9),
            data=payload,
            publish_time=int(publish_time_s * 1e9),
            sequence=seq,
        )
        self.count += 1
        self._ends.append((self._file.tell() if self._file else 0, self.count))
        self.flush()

    def flush(self, *, force: bool = False) -> None:
        """Hand buffered bytes to the OS when ``flush_s`` has passed (``force``: now)."""
        now = self.clock()
        if self._file is None or not (force or now - self._last_flush >= self.flush_s):
            return
        if self.fsync:  # survives a power cut too, not only a killed process
            self._file.sync()
        self._last_flush = now

    def close(self) -> None:
        """Write the summary and footer; after a write error (a full disk) end the file at the
        last whole record instead. Never raises; idempotent; ``finish`` runs at most once."""
        writer, f = self._writer, self._file
        self._writer, self._file = None, None
        if f is None:
            return
        try:
            candidates = list(f.boundaries)
            if writer is not None and f.error is None:
                # on OSError f.error is set: the data ends where the summary would have begun
                with contextlib.suppress(OSError):
                    writer.finish()
                    self.summary_written = True
            if not self.summary_written:
                self.ended_at = f.end_at_last_record(candidates)
                self.count = self._kept(self.ended_at)
            self.error = f.error
        finally:
            f.close()
        if not self.summary_written and self.ended_at is None:
            with contextlib.suppress(OSError):  # not even a header fitted: nothing to keep
                os.unlink(self.path)

    def _kept(self, ended_at: int | None) -> int:
        """Messages before ``ended_at`` (the newest ones may have made room for the footer)."""
        if ended_at is None:
            return 0
        kept = [n for end, n in self._ends if end <= ended_at]
        if kept:
            return kept[-1]
        return self._ends[0][1] - 1 if self._ends else self.count

    def __enter__(self) -> McapRecorder:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _seq_of(payload: bytes) -> int:
    """The message's own seq as the MCAP sequence (0 if it has none): lets a reader spot gaps."""
    try:
        seq = json.loads(payload).get("seq", 0)
    except (ValueError, AttributeError):
        return 0
    return seq if isinstance(seq, int) and 0 <= seq < 2**32 else 0


@dataclass(frozen=True)
class RecordedMessage:
    recv_time_s: float
    key: str
    payload: bytes
    sequence: int
    schema: str | None


@dataclass
class McapContents:
    messages: list[RecordedMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False


class _StrictStream:
    """A file whose short read is the end: the mcap stream reader would return a cut record."""

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if n > 0 and len(data) < n:
            raise EndOfFile()
        return data


def _records(f: IO[bytes]) -> Iterator[object]:
    yield from StreamReader(_StrictStream(f), record_size_limit=64 * 2**20).records  # type: ignore[arg-type]


def read_mcap(path: str | os.PathLike[str]) -> McapContents:
    """Every complete message of a recording, also of one cut short by a killed recorder."""
    out = McapContents()
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        try:
            for rec in _records(f):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Metadata):
                    out.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    ch = channels[rec.channel_id]
                    out.messages.append(
                        RecordedMessage(
                            rec.log_time / 1e9,
                            ch.topic,
                            bytes(rec.data),
                            rec.sequence,
                            schemas.get(ch.schema_id),
                        )
                    )
                elif isinstance(rec, Footer):
                    out.truncated = len(f.read(8)) < 8  # the closing magic, cut or not
                    break
        except (EndOfFile, struct.error, McapError):
            out.truncated = True
    return out


def recorded_states(contents: McapContents) -> list[tuple[float, StateMsg]]:
    """The valid state messages of a recording as (receive time, StateMsg), in receive order.

    Validated like a robot would (schema, key, lengths, finite numbers, seq) except the region
    bounds, which the recording need not know; invalid ones are skipped.
    """
    validators: dict[str, StateValidator] = {}
    out: list[tuple[float, StateMsg]] = []
    for rec in sorted(contents.messages, key=lambda r: r.recv_time_s):
        chunks = rec.key.split("/")
        if len(chunks) != 4 or chunks[2] != "state":
            continue
        msg = validate_unknown_m(validators, chunks[1], rec.key, rec.payload)
        if msg is not None:
            out.append((rec.recv_time_s, msg))
    return out


def validate_unknown_m(
    validators: dict[str, StateValidator], fleet: str, key: str, payload: bytes
) -> StateMsg | None:
    """Validate without knowing the basis size m: the first message that passes every check
    fixes m for its fleet, so a malformed first payload cannot lock the real robots out."""
    known = validators.get(fleet)
    if known is not None:
        return known.validate(key, payload)
    try:
        m = len(json.loads(payload)["a_hat"])
    except (ValueError, TypeError, KeyError):
        return None
    trial = StateValidator(fleet, m, _UNBOUNDED)
    msg = trial.validate(key, payload)
    if msg is not None:
        validators[fleet] = trial
    return msg
