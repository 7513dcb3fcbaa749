"""IsolationWatch on an injected clock: zero transports for isolated_after_s while peers are
expected is flagged once (and logged once); a peer clears it; a lone robot is never isolated."""

from __future__ import annotations

import pytest

from adacov.runtime.bus_health import IsolationWatch


def run(watch: IsolationWatch, counts: list[int], dt: float = 1.0) -> list[bool]:
    out = []
    for i, _ in enumerate(counts):
        out.append(watch.update(i * dt))
    return out


def test_flagged_after_the_configured_time_and_cleared_by_a_peer(
    caplog: pytest.LogCaptureFixture,
) -> None:
    counts = [0, 0, 0, 0, 0, 1, 0]
    it = iter(counts)
    watch = IsolationWatch(lambda: next(it), after_s=3.0, expects_peers=True, start=0.0)
    with caplog.at_level("INFO", logger="adacov.bus"):
        flags = run(watch, counts)
    # t = 0..6: alone since 0, flagged at t = 3 and 4, a peer at 5, alone again from 6
    assert flags == [False, False, False, True, True, False, False]
    assert caplog.text.count("no peer on the bus") == 1 and "peers are back" in caplog.text


def test_a_robot_configured_alone_is_never_isolated() -> None:
    watch = IsolationWatch(lambda: 0, after_s=1.0, expects_peers=False, start=0.0)
    assert run(watch, [0] * 5) == [False] * 5


def test_samples_at_most_once_per_interval() -> None:
    calls: list[float] = []

    def count() -> int:
        calls.append(1.0)
        return 1

    watch = IsolationWatch(count, after_s=1.0, expects_peers=True, start=0.0, every_s=1.0)
    run(watch, [1] * 20, dt=0.1)  # 2 s of 10 Hz ticks
    assert len(calls) == 2
