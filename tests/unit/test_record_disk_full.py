"""The recorder on a full disk: a write refused at any byte leaves a file that mcap's own reader
opens (``make_reader``, summary and footer reading included), holding the messages written."""

from __future__ import annotations

import errno
import io
import json
from pathlib import Path
from typing import IO

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from adacov.tools.record.mcap_io import McapRecorder


class FullDisk(io.FileIO):
    """A file on a disk that holds ``capacity`` bytes: a write past it is partial, then ENOSPC."""

    def __init__(self, path: str, capacity: int) -> None:
        super().__init__(path, "wb")
        self.capacity = capacity

    def write(self, data: object) -> int:
        view = memoryview(data)  # type: ignore[arg-type]
        room = self.capacity - self.tell()
        if room <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(view[:room])


def record(path: Path, capacity: int, n: int) -> tuple[McapRecorder, list[bytes], OSError | None]:
    def opener(p: str) -> IO[bytes]:
        return FullDisk(p, capacity)

    rec = McapRecorder(path, fsync=False, opener=opener, metadata={"adacov.config": {"k": "v"}})
    sent: list[bytes] = []
    failure = None
    try:
        rec.open()
        for i in range(n):
            payload = json.dumps({"seq": i, "robot": "r1", "pad": "x" * (i % 97)}).encode()
            rec.write(1.0 + i * 0.1, "adacov/f/state/r1", payload)
            sent.append(payload)
    except OSError as exc:
        failure = exc
    finally:
        rec.close()
        rec.close()  # idempotent: finish() is never called twice
    return rec, sent, failure


def read_with_mcap(path: Path) -> tuple[list[bytes], object]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        return [bytes(m.data) for _, _, m in reader.iter_messages()], summary


@settings(max_examples=120, deadline=None)
@given(capacity=st.integers(0, 40_000))
def test_a_full_disk_at_any_byte_leaves_a_valid_mcap(tmp_path_factory, capacity: int) -> None:
    path = tmp_path_factory.mktemp("full") / "run.mcap"
    rec, sent, failure = record(path, capacity, 300)
    if rec.summary_written:  # it all fitted: a normal file with its summary
        assert failure is None and rec.error is None
        messages, summary = read_with_mcap(path)
        assert messages == sent and summary is not None
        return
    # the disk filled during a message (failure) or during the summary at close (no failure)
    assert rec.error is not None and rec.error.errno == errno.ENOSPC
    assert failure is None or failure.errno == errno.ENOSPC
    if not path.exists():  # not even the header fitted
        assert rec.count == 0 and capacity < 2000
        return
    messages, summary = read_with_mcap(path)
    assert messages == sent[: len(messages)]  # a prefix of what was sent, in order
    assert len(messages) == rec.count
    # the closing records (~50 bytes) cost at most the newest message or two
    assert len(messages) >= len(sent) - 2
    assert path.stat().st_size <= capacity


def test_the_whole_run_fits(tmp_path: Path) -> None:
    rec, sent, failure = record(tmp_path / "ok.mcap", 10**9, 50)
    assert failure is None and rec.summary_written
    messages, summary = read_with_mcap(tmp_path / "ok.mcap")
    assert messages == sent and summary is not None
    assert summary.statistics is not None and summary.statistics.message_count == 50
