"""The adacov command's guard: known failures are one stderr line and an exit code; bugs are not
hidden."""

from __future__ import annotations

import errno

import pytest
import zenoh

from adacov.runtime.config import ConfigError
from adacov.tools.guard import guarded


def raising(exc: BaseException):  # type: ignore[no-untyped-def]
    def run() -> int:
        raise exc

    return run


@pytest.mark.parametrize(
    ("exc", "code", "line"),
    [
        (
            OSError(errno.ENOSPC, "No space left on device", "runs/x/trace.npz"),
            1,
            "adacov sim: No space left on device (ENOSPC): runs/x/trace.npz",
        ),
        (
            ConnectionRefusedError(errno.ECONNREFUSED, "Connection refused"),
            1,
            "adacov sim: Connection refused (ECONNREFUSED)",
        ),
        (
            zenoh.ZError("close operation timed out at /root/x/src/lib.rs:12."),
            1,
            "adacov sim: zenoh: close operation timed out",
        ),
        (
            ConfigError("coverage.dt", "must be <= 1,\ngot 5"),
            2,
            "config error: coverage.dt: must be <= 1, got 5",
        ),
        (KeyboardInterrupt(), 130, "adacov sim: interrupted"),
    ],
)
def test_known_failures_are_one_line(
    capsys: pytest.CaptureFixture[str], exc: BaseException, code: int, line: str
) -> None:
    assert guarded("sim", raising(exc)) == code
    err = capsys.readouterr().err
    assert err == line + "\n"


def test_a_bug_keeps_its_traceback() -> None:
    with pytest.raises(ZeroDivisionError):
        guarded("sim", raising(ZeroDivisionError("bug")))


def test_exit_code_passes_through() -> None:
    assert guarded("fleet", lambda: 1) == 1 and guarded("fleet", lambda: None) == 0
