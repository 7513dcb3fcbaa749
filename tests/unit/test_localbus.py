"""LocalBus (runtime/local_bus.py): the semantics the zenoh bus has, in one process."""

from __future__ import annotations

import pytest

from adacov.runtime.bus import key_matches
from adacov.runtime.local_bus import LocalBus, LocalHub


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def sink() -> tuple[list, object]:
    got: list = []
    return got, lambda *args: got.append(args)


@pytest.mark.parametrize(
    ("expr", "key", "ok"),
    [
        ("a/*/c", "a/b/c", True),
        ("a/*/c", "a/b/x/c", False),
        ("a/**", "a", True),
        ("a/**", "a/b/c", True),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/b/x/c", True),
        ("a/*", "a", False),
        ("a/b", "a/b/c", False),
    ],
)
def test_wildcards(expr: str, key: str, ok: bool) -> None:
    assert key_matches(expr, key) is ok


def test_no_self_delivery_and_wildcard_subscriptions() -> None:
    hub = LocalHub()
    a, b = LocalBus(hub), LocalBus(hub)
    with a, b:
        got_a, cb_a = sink()
        got_b, cb_b = sink()
        a.subscribe("x/state/*", cb_a)
        b.subscribe("x/state/*", cb_b)
        a.put("x/state/a", b"1")
        b.put("x/state/b", b"2")
        b.put("x/other/b", b"3")
    assert got_a == [("x/state/b", b"2")]
    assert got_b == [("x/state/a", b"1")]


def test_latency_is_delivered_by_pump() -> None:
    clock = Clock()
    hub = LocalHub(clock=clock, latency_s=0.25)
    a, b = LocalBus(hub), LocalBus(hub)
    with a, b:
        got, cb = sink()
        b.subscribe("k/**", cb)
        a.put("k/1", b"s")
        a.put("k/c", b"c", kind="cmd")  # commands are not delayed
        assert got == [("k/c", b"c")]
        clock.t = 0.2
        assert hub.pump() == 0
        clock.t = 0.25
        assert hub.pump() == 1
        assert got[-1] == ("k/1", b"s")


def test_loss_applies_to_state_only() -> None:
    hub = LocalHub(loss=0.3, seed=4)
    a, b = LocalBus(hub), LocalBus(hub)
    with a, b:
        got, cb = sink()
        b.subscribe("k", cb)
        for _ in range(1000):
            a.put("k", b"s")
        states = len(got)
        for _ in range(100):
            a.put("k", b"c", kind="cmd")
    assert 600 < states < 800 and hub.lost == 1000 - states
    assert len(got) == states + 100


def test_liveliness_current_tokens_first_then_changes() -> None:
    hub = LocalHub()
    a, b, c = LocalBus(hub), LocalBus(hub), LocalBus(hub)
    a.open(), b.open(), c.open()
    a.declare_token("f/alive/a")
    events, cb = sink()
    c.watch_liveliness("f/alive/*", cb)
    assert events == [("f/alive/a", True)]
    tok = b.declare_token("f/alive/b")
    tok.undeclare()
    tok.undeclare()  # idempotent
    a.close()  # a session going away withdraws its tokens
    assert events[1:] == [("f/alive/b", True), ("f/alive/b", False), ("f/alive/a", False)]
    own, cb_own = sink()
    c.watch_liveliness("f/alive/*", cb_own)
    c.declare_token("f/alive/c")
    assert own == []  # none left alive, and c's own token is not reported to c
    b.close(), c.close()


def test_closed_bus_refuses_and_unsubscribed_gets_nothing() -> None:
    hub = LocalHub()
    a, b = LocalBus(hub), LocalBus(hub)
    with pytest.raises(RuntimeError):
        a.put("k", b"x")
    with a, b:
        got, cb = sink()
        sub = b.subscribe("k", cb)
        sub.undeclare()
        a.put("k", b"x")
    assert got == []


def test_routes_follow_subscriptions_made_and_withdrawn() -> None:
    hub = LocalHub()
    a, b, c = LocalBus(hub), LocalBus(hub), LocalBus(hub)
    for bus in (a, b, c):
        bus.open()
    got_b, cb_b = sink()
    sub_b = b.subscribe("x/*", cb_b)  # type: ignore[arg-type]
    a.put("x/1", b"1")
    got_c, cb_c = sink()
    c.subscribe("x/**", cb_c)  # type: ignore[arg-type]
    a.put("x/1", b"2")  # the same key again: c subscribed since the last put
    sub_b.undeclare()
    a.put("x/1", b"3")
    d = LocalBus(hub)
    d.open()
    got_d, cb_d = sink()
    d.subscribe("x/1", cb_d)  # type: ignore[arg-type]
    a.put("x/1", b"4")
    c.close()
    a.put("x/1", b"5")
    assert [p for _, p in got_b] == [b"1", b"2"]
    assert [p for _, p in got_c] == [b"2", b"3", b"4"]
    assert [p for _, p in got_d] == [b"4", b"5"]


def test_latest_subscription_waits_for_dispatch_on_the_callers_thread() -> None:
    import threading

    hub = LocalHub()
    a, b = LocalBus(hub), LocalBus(hub)
    a.open(), b.open()
    got: list = []
    threads: set = set()
    now = [10.0]

    def on(key: str, payload: bytes, arrived: float) -> None:
        got.append((key, payload, arrived))
        threads.add(threading.get_ident())

    sub = b.subscribe_latest("s/*", on, clock=lambda: now[0], spare_keys=2)
    a.put("s/1", b"x")
    now[0] = 11.0
    a.put("s/2", b"y")
    now[0] = 15.0  # the loop drains late: the arrival times are the puts' own
    assert got == []  # held, not delivered at put time
    done: list = []
    worker = threading.Thread(target=lambda: done.append(b.dispatch()))
    worker.start(), worker.join()
    assert done == [2] and got == [("s/1", b"x", 10.0), ("s/2", b"y", 11.0)]
    assert threads == {worker.ident}  # on the thread that dispatched
    assert b.dispatch() == 0  # nothing twice
    # one slot per key: only the newest sample of each key waits
    for i in range(100):
        a.put("s/1", str(i).encode())
    got.clear()
    assert b.dispatch() == 1 and got[0][1] == b"99" and sub.slots.replaced == 99
    a.put("s/late", b"late")
    sub.undeclare()
    assert b.dispatch() == 0 and got[-1][1] != b"late"  # undeclared: never delivered


def test_a_flood_on_other_keys_cannot_push_a_pinned_key_out() -> None:
    hub = LocalHub()
    a, b = LocalBus(hub), LocalBus(hub)
    a.open(), b.open()
    got: dict = {}
    sub = b.subscribe_latest("s/*", lambda k, p, t: got.update({k: p}), clock=lambda: 0.0)
    sub.slots.pin("s/real")
    a.put("s/real", b"1")
    for i in range(10_000):  # a flood of made-up keys, before and after the real one's state
        a.put(f"s/junk{i}", b"j")
    a.put("s/real", b"2")
    b.dispatch()
    assert got["s/real"] == b"2"
    assert len(got) == 1 + sub.slots.spare_keys
    assert sub.slots.overflowed == 10_000 - sub.slots.spare_keys
    sub.slots.unpin("s/real")
    for i in range(10_000):
        a.put(f"s/junk{i}", b"j")
    a.put("s/real", b"3")
    got.clear()
    b.dispatch()
    assert "s/real" not in got  # unpinned (its token went away): no reserved slot any more


def test_publish_hands_the_message_object_over() -> None:
    hub = LocalHub()
    a, b = LocalBus(hub), LocalBus(hub)
    a.open(), b.open()
    got: list = []
    b.subscribe("s/*", lambda k, p: got.append(p))
    msg = object()
    encoded: list = []
    a.publish("s/1", msg, lambda m: encoded.append(m) or b"never")  # type: ignore[func-returns-value]
    assert got == [msg] and got[0] is msg and encoded == []  # nothing encoded in-process


def test_dispatch_deferred_counts_a_failing_callback_or_raises_it() -> None:
    from collections import Counter

    from adacov.runtime.bus import LatestPerKey, LatestSubscription, dispatch_deferred

    class Held(LatestSubscription):
        def __init__(self) -> None:
            self.slots, self.active = LatestPerKey(lambda: 5.0), True

        def undeclare(self) -> None:
            self.active = False

    def fail(key: str, data: object, t: float) -> None:
        raise RuntimeError(key)

    ok: list[tuple[str, object, float]] = []
    good, bad, gone = Held(), Held(), Held()
    for sub, key in ((good, "s/a"), (bad, "s/b"), (gone, "s/c")):
        sub.slots.offer(key, b"x")
    gone.undeclare()
    errors: Counter[str] = Counter()
    deferred = [(good, lambda k, d, t: ok.append((k, d, t))), (bad, fail), (gone, fail)]
    assert dispatch_deferred(deferred, errors) == 2  # the undeclared one's sample is dropped
    assert ok == [("s/a", b"x", 5.0)] and errors == {"subscriber": 1}
    bad.slots.offer("s/b", b"y")
    with pytest.raises(RuntimeError, match="s/b"):  # in-process: a bug surfaces
        dispatch_deferred([(bad, fail)])
