"""The relay's switch: learning, loss against the binomial law, delay and jitter bounds with no
reordering, partitions and healing (a fake clock: the switch has none of its own)."""

from __future__ import annotations

import math
import random

import pytest

from adacov.tools.netlab.switch import Impairment, Switch

BCAST = b"\xff" * 6


def mac(i: int) -> bytes:
    return bytes([0x02, 0, 0, 0, 0, i])  # locally administered unicast


def frame(dst: bytes, src: bytes, body: bytes = b"x") -> bytes:
    return dst + src + b"\x08\x00" + body


def run(sw: Switch, src: str, frames: list[bytes], now: float = 0.0) -> list[tuple[str, bytes]]:
    for f in frames:
        sw.receive(src, f, now)
    return sw.due(math.inf)


def test_broadcast_floods_and_unicast_goes_to_the_learnt_port() -> None:
    sw = Switch(["a", "b", "c"])
    assert sorted(d for d, _ in run(sw, "a", [frame(BCAST, mac(1))])) == ["b", "c"]
    assert [d for d, _ in run(sw, "c", [frame(mac(1), mac(3))])] == ["a"]  # mac 1 lives on a
    assert sorted(d for d, _ in run(sw, "a", [frame(mac(9), mac(1))])) == ["b", "c"]  # unknown


def test_loss_follows_the_binomial_law() -> None:
    sw = Switch(["a", "b"], random.Random(7))
    sw.impair(Impairment(loss=0.3))
    n = 20000
    got = len(run(sw, "a", [frame(BCAST, mac(1))] * n))
    mean, sd = n * 0.7, math.sqrt(n * 0.3 * 0.7)
    assert abs(got - mean) < 5 * sd
    assert sw.counts["lost"] == n - got


def test_delay_holds_a_frame_exactly_that_long() -> None:
    sw = Switch(["a", "b"])
    sw.impair(Impairment(delay_ms=50.0), src="a", dst="b")
    sw.receive("a", frame(BCAST, mac(1)), 10.0)
    assert sw.due(10.049) == []
    assert sw.next_release() == pytest.approx(10.05)
    assert [d for d, _ in sw.due(10.05)] == ["b"]
    sw.receive("b", frame(BCAST, mac(2)), 11.0)  # the other way is not impaired
    assert [d for d, _ in sw.due(11.0)] == ["a"]


def test_jitter_stays_in_its_band_and_never_reorders() -> None:
    sw = Switch(["a", "b"], random.Random(3))
    sw.impair(Impairment(delay_ms=50.0, jitter_ms=20.0))
    sent = [frame(BCAST, mac(1), i.to_bytes(2, "big")) for i in range(500)]
    releases = []
    for i, f in enumerate(sent):
        t = i * 0.001
        sw.receive("a", f, t)
        releases.append(sw._queue[-1].release if sw._queue else t)
    order = [f for _, f in sw.due(math.inf)]
    assert order == sent  # in the order they came
    lat = [r - i * 0.001 for i, r in enumerate(releases)]
    assert min(lat) >= 0.030 - 1e-9
    # a frame waits for the ones before it, which came earlier with at most 70 ms themselves
    assert max(lat) <= 0.070 + 1e-9
    assert max(lat) - min(lat) > 0.030  # the band is used, not a fixed delay


def test_partition_then_heal() -> None:
    sw = Switch(["a", "b", "tools"])
    sw.partition([["a", "tools"], ["b", "tools"]])  # tools sees both sides, a and b not each other
    assert sorted(d for d, _ in run(sw, "a", [frame(BCAST, mac(1))])) == ["tools"]
    assert sorted(d for d, _ in run(sw, "tools", [frame(BCAST, mac(3))])) == ["a", "b"]
    assert sw.counts["partitioned"] == 1
    sw.heal()
    assert sorted(d for d, _ in run(sw, "a", [frame(BCAST, mac(1))])) == ["b", "tools"]


def test_bad_requests_are_refused() -> None:
    sw = Switch(["a", "b"])
    with pytest.raises(ValueError, match="loss"):
        Impairment(loss=1.5)
    with pytest.raises(ValueError, match="jitter"):
        Impairment(delay_ms=5, jitter_ms=10)
    with pytest.raises(ValueError, match="no port 'q'"):
        sw.impair(Impairment(), src="q")
    with pytest.raises(ValueError, match="no port 'z'"):
        sw.partition([["a"], ["z"]])
    assert run(sw, "a", [b"short"]) == [] and sw.counts["runt"] == 1
