"""ZenohBus.close is bounded: a zenoh close blocked in a link's SO_LINGER (docs/protocol.md) does
not hold the caller past ``wait_s``; it is counted, flagged for the daemon's exit, and logged."""

from __future__ import annotations

import contextlib
import logging
import threading

import pytest

from adacov.runtime.zenoh_bus import ZenohBus
from adacov.runtime.zenoh_config import BusSettings


def bus_whose_close(monkeypatch: pytest.MonkeyPatch, close: object) -> ZenohBus:
    bus = ZenohBus(BusSettings())
    bus._stack = contextlib.ExitStack()  # an opened bus, without a zenoh session
    monkeypatch.setattr(ZenohBus, "_close_session", lambda self, stack: close())  # type: ignore[operator]
    return bus


def test_a_blocked_close_returns_after_the_wait_and_is_flagged(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    release, entered = threading.Event(), threading.Event()

    def blocked() -> None:
        entered.set()
        release.wait()  # a link's linger: it ends when the test releases it

    bus = bus_whose_close(monkeypatch, blocked)
    with caplog.at_level(logging.WARNING):
        bus.close(wait_s=0.05)
    assert entered.is_set() and not release.is_set()  # returned while zenoh still closing
    assert bus.close_unfinished and bus.errors["close"] == 1
    assert "not finished" in caplog.text
    release.set()


def test_a_prompt_close_is_not_flagged_and_a_foreign_error_still_raises(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    bus = bus_whose_close(monkeypatch, lambda: None)
    bus.close(wait_s=5.0)
    assert not bus.close_unfinished and bus.errors["close"] == 0

    def broken() -> None:
        raise ValueError("not zenoh's")

    bus = bus_whose_close(monkeypatch, broken)
    with pytest.raises(ValueError):
        bus.close(wait_s=5.0)
