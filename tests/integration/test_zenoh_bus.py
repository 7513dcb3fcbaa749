"""ZenohBus against real zenoh sessions on 127.0.0.1: delivery, no self-delivery, liveliness,
commands, callback errors counted, config from a json5 file."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from time import monotonic
from typing import Any

import pytest

from adacov.runtime.zenoh_bus import ZenohBus
from adacov.runtime.zenoh_config import BusSettings, make_config
from adacov.tools.demo.fleet import endpoint, free_ports
from adacov.tools.ops.observer import poll

pytestmark = pytest.mark.integration


class Inbox:
    def __init__(self) -> None:
        self.items: list[tuple[str, object]] = []
        self.lock = threading.Lock()

    def __call__(self, key: str, value: object) -> None:
        with self.lock:
            self.items.append((key, value))

    def snapshot(self) -> list[tuple[str, object]]:
        with self.lock:
            return list(self.items)


def _pair(stamp_interval_ms: int = 20) -> Iterator[tuple[ZenohBus, ZenohBus]]:
    pa, pb = free_ports(2)
    a = ZenohBus(BusSettings(listen=(endpoint(pa),)))
    b = ZenohBus(
        BusSettings(
            listen=(endpoint(pb),), connect=(endpoint(pa),), stamp_interval_ms=stamp_interval_ms
        )
    )
    with a, b:
        assert poll(lambda: a.peer_zids() and b.peer_zids(), 10.0)
        yield a, b


@pytest.fixture
def pair() -> Iterator[tuple[ZenohBus, ZenohBus]]:
    yield from _pair()


@pytest.fixture
def unstamped_pair() -> Iterator[tuple[ZenohBus, ZenohBus]]:
    """b takes received states out of zenoh only when it drains them (no stamper thread)."""
    yield from _pair(stamp_interval_ms=0)


def test_state_and_command_delivery_without_self_delivery(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = pair
    at_a, at_b = Inbox(), Inbox()
    a.subscribe("adacov/t/**", at_a)
    b.subscribe("adacov/t/**", at_b)
    # a subscriber may take a moment to propagate: repeat the put until it lands
    assert poll(lambda: a.put("adacov/t/state/a", b'{"n": 1}') or bool(at_b.snapshot()), 5.0)
    a.put("adacov/t/cmd", b'{"c": "estop"}', kind="cmd")
    assert poll(lambda: ("adacov/t/cmd", b'{"c": "estop"}') in at_b.snapshot(), 5.0)
    assert all(v == b'{"n": 1}' for k, v in at_b.snapshot() if k == "adacov/t/state/a")
    assert at_a.snapshot() == []  # Locality.REMOTE: a never hears itself


def test_liveliness_history_changes_and_own_token_skipped(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = pair
    tok = a.declare_token("adacov/t/alive/a")
    b.declare_token("adacov/t/alive/b")
    seen_b, seen_a = Inbox(), Inbox()
    # declared after the token: history delivers the current one
    b.watch_liveliness("adacov/t/alive/*", seen_b)
    a.watch_liveliness("adacov/t/alive/*", seen_a)
    assert poll(lambda: ("adacov/t/alive/a", True) in seen_b.snapshot(), 5.0)
    assert poll(lambda: ("adacov/t/alive/b", True) in seen_a.snapshot(), 5.0)
    tok.undeclare()
    assert poll(lambda: ("adacov/t/alive/a", False) in seen_b.snapshot(), 5.0)
    assert all(k != "adacov/t/alive/a" for k, _ in seen_a.snapshot())  # own token never
    assert all(k != "adacov/t/alive/b" for k, _ in seen_b.snapshot())


def test_callback_exceptions_are_counted_not_raised(pair: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = pair
    good = Inbox()

    def bad(key: str, payload: bytes) -> None:
        raise ValueError("a buggy callback")

    b.subscribe("adacov/t/state/*", bad)
    b.subscribe("adacov/t/state/*", good)

    def sent_enough() -> bool:
        a.put("adacov/t/state/a", b"{}")
        return len(good.snapshot()) >= 3

    assert poll(sent_enough, 5.0)
    # the raising subscriber kept receiving (each one counted) and did not stall the other
    assert b.errors["subscriber"] >= 3


def test_settings_endpoints_and_json5_file(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:1"] }, '
        "transport: { link: { tx: { lease: 9000 } } } }"
    )
    s = BusSettings.from_config(
        {"zenoh_config": str(f), "listen": ["tcp/127.0.0.1:7000"], "lease_ms": 2000}
    )
    cfg = make_config(s)
    # the YAML section overrides the file: peer mode, its lease, multicast off
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 2000
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7000"]
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]


def test_close_is_idempotent_and_put_after_close_fails() -> None:
    bus = ZenohBus(BusSettings(listen=(endpoint(free_ports(1)[0]),)))
    bus.open()
    bus.close()
    bus.close()
    with pytest.raises(RuntimeError):
        bus.put("adacov/t/state/x", b"{}")


def test_router_routes_between_clients_and_stops_on_sigterm(tmp_path: Path) -> None:
    import signal
    import subprocess

    from adacov.tools.demo.fleet import adacov_cmd

    port = free_ports(1)[0]
    log = tmp_path / "router.log"
    with log.open("wb") as f:
        router = subprocess.Popen(
            adacov_cmd("router", "--listen", endpoint(port)), stdout=f, stderr=subprocess.STDOUT
        )
    try:
        assert poll(lambda: "listening on" in log.read_text(), 30.0), log.read_text()
        # two clients: they can only reach each other through the router
        client = BusSettings(mode="client", connect=(endpoint(port),))
        with ZenohBus(client) as a, ZenohBus(client) as b:
            inbox = Inbox()
            b.subscribe("adacov/r/**", inbox)

            def through() -> bool:
                a.put("adacov/r/state/x", b"{}")
                return bool(inbox.snapshot())

            assert poll(through, 10.0)
        router.send_signal(signal.SIGTERM)
        assert router.wait(10.0) == 0
        assert "router: stopped" in log.read_text()
    finally:
        if router.poll() is None:
            router.kill()


def test_latest_subscription_is_drained_by_dispatch_on_the_callers_thread(
    pair: tuple[ZenohBus, ZenohBus],
) -> None:
    a, b = pair
    got: list[tuple[str, bytes, int]] = []

    def on(key: str, payload: bytes, arrived: float) -> None:
        got.append((key, payload, threading.get_ident()))
        if payload == b"boom":
            raise ValueError("a buggy callback")

    b.subscribe_latest("adacov/t/state/*", on, clock=lambda: 0.0)

    def delivered() -> bool:
        a.put("adacov/t/state/a", b"x")
        return b.dispatch() > 0

    assert poll(delivered, 5.0)  # nothing runs until dispatch() is called
    a.put("adacov/t/state/b", b"boom", kind="cmd")
    a.put("adacov/t/state/c", b"after", kind="cmd")
    assert poll(lambda: b.dispatch() >= 0 and b"after" in [p for _, p, _ in got], 5.0)
    assert {t for _, _, t in got} == {threading.get_ident()}  # all on this thread
    assert b.errors["subscriber"] == 1  # the raising sample was counted, the next delivered


def test_latest_subscription_stamps_the_drain_before_the_arrival(
    unstamped_pair: tuple[ZenohBus, ZenohBus],
) -> None:
    """Without the stamper no Python runs on arrival, so the time given is the drain before it
    (the sample came after that drain emptied the rings): never later than the arrival, so a
    loop that stalls after the arrival judges the state at least as old as it is."""
    a, b = unstamped_pair
    now = [0.0]
    got: list[tuple[bytes, float]] = []
    sub = b.subscribe_latest(
        "adacov/t/state/*", lambda k, p, t: got.append((p, t)), clock=lambda: now[0]
    )
    sub.slots.pin("adacov/t/state/a")
    drains = 0

    def arrived() -> bool:
        nonlocal drains
        drains += 1
        now[0] = float(drains)  # this drain's time; the stamp is the one before
        a.put("adacov/t/state/a", b"x")
        return b.dispatch() > 0

    assert poll(arrived, 5.0)
    # the clock read at the drain before the one that delivered it (the subscription's own
    # start, 0.0, before the first drain)
    assert got[-1] == (b"x", float(drains - 1))


def test_the_stamper_stamps_at_arrival_not_at_the_loops_drain(
    pair: tuple[ZenohBus, ZenohBus],
) -> None:
    """The stamper thread takes a live peer's state out of zenoh's ring while the clock reads
    10; the loop drains it at 30, after its clock passed 20: its stamp is 10, the stamper pass
    before the one that took it (all at 10), not the loop's drain time or the drain before (0).
    A key without a live token waits in the spare ring for the drain."""
    a, b = pair
    now = [0.0]
    got: list[tuple[str, bytes, float]] = []
    sub = b.subscribe_latest(
        "adacov/t/state/*", lambda k, p, t: got.append((k, p, t)), clock=lambda: now[0]
    )
    slots: Any = sub.slots
    slots.pin("adacov/t/state/a")  # a live peer's key: the stamper takes only those
    # until a knows b's subscriber (puts before that are not sent), on another key; the drain
    # also declares the pinned key's own ring
    assert poll(lambda: a.put("adacov/t/state/warm", b"w") or b.dispatch() > 0, 5.0)
    b.dispatch()  # the drain at 0
    now[0] = 10.0
    passes = slots.passes
    assert poll(lambda: slots.passes >= passes + 2, 5.0)  # passes at 10 only from here on
    a.put("adacov/t/state/a", b"x")
    assert poll(lambda: any(k.endswith("/a") for k in slots.held_keys()), 5.0)
    now[0] = 20.0
    passes = slots.passes
    assert poll(lambda: slots.passes >= passes + 2, 5.0)  # the stamper went on at 20
    a.put("adacov/t/state/other", b"o")  # not pinned: left in the spare ring by the stamper
    assert poll(lambda: slots.passes >= passes + 4, 5.0)
    assert "adacov/t/state/other" not in slots.held_keys()
    now[0] = 30.0
    assert poll(lambda: b.dispatch() >= 0 and any(k.endswith("/other") for k, _, _ in got), 5.0)
    assert [(p, t) for k, p, t in got if k == "adacov/t/state/a"] == [(b"x", 10.0)]


def test_a_flood_on_other_keys_cannot_push_a_pinned_key_out(
    pair: tuple[ZenohBus, ZenohBus],
) -> None:
    """500 samples on made-up keys after a pinned key's one, all reliable on one link: the
    pinned key's sample is delivered, and no drain hands over more than 8 other keys."""
    a, b = pair
    real, marker = "adacov/t/state/real", "adacov/t/state/marker"
    got: list[tuple[str, bytes]] = []
    sub = b.subscribe_latest(
        "adacov/t/state/*", lambda k, p, t: got.append((k, p)), clock=monotonic
    )
    sub.slots.pin(real)
    sub.slots.pin(marker)
    # every put at one priority (kind "cmd": reliable, INTERACTIVE_HIGH), so they stay in order
    assert poll(lambda: a.put(real, b"warm", kind="cmd") or b.dispatch() > 0, 5.0)
    a.put(real, b"r1", kind="cmd")
    for i in range(500):
        a.put(f"adacov/t/state/ghost-{i}", b"junk", kind="cmd")
    a.put(marker, b"end", kind="cmd")  # after every other one on this link
    drains: list[list[tuple[str, bytes]]] = []

    def ended() -> bool:
        start = len(got)
        b.dispatch()
        drains.append(got[start:])
        return (marker, b"end") in got

    assert poll(ended, 10.0)
    assert (real, b"r1") in got
    ghosts = [[k for k, _ in d if k not in (real, marker)] for d in drains]
    assert all(len(g) <= 8 for g in ghosts)
    assert sub.slots.overflowed >= 1  # more than 8 made-up keys were in the spare ring at once
    assert sub.slots.overflowed + sum(map(len, ghosts)) <= 500


def test_oversized_payloads_are_dropped_uncopied(tmp_path: Path) -> None:
    pa, pb = free_ports(2)
    a = ZenohBus(BusSettings(listen=(endpoint(pa),)))
    b = ZenohBus(
        BusSettings(listen=(endpoint(pb),), connect=(endpoint(pa),), max_payload_bytes=4096)
    )
    with a, b:
        got: list[bytes] = []
        sub = b.subscribe_latest(
            "adacov/t/state/*", lambda k, p, t: got.append(p), clock=lambda: 0.0
        )
        big = b"y" * 5000  # over b's limit, under zenoh's (limit + headers)
        assert poll(
            lambda: a.put("adacov/t/state/a", big) or b.dispatch() >= 0 and sub.slots.oversize, 5.0
        )
        assert poll(lambda: a.put("adacov/t/state/a", b"small") or b.dispatch() > 0, 5.0)
        assert big not in got and b"small" in got


def test_zenoh_itself_drops_a_message_beyond_its_limit_from_a_local_sender() -> None:
    """12 MB payloads from a session on the same host (zenoh's defaults: shared memory on) are
    never handed over by a session built from BusSettings: its max_message_size holds (with
    shared memory on at the receiver, zenoh 1.10 delivered them whole)."""
    import zenoh

    (pb,) = free_ports(1)
    sender_cfg = zenoh.Config()
    sender_cfg.insert_json5("connect/endpoints", json.dumps([endpoint(pb)]))
    sender_cfg.insert_json5("listen/endpoints", "[]")
    sender_cfg.insert_json5("scouting/multicast/enabled", "false")
    receiver_cfg = make_config(BusSettings(listen=(endpoint(pb),)))
    with zenoh.open(sender_cfg) as sender, zenoh.open(receiver_cfg) as receiver:
        sizes: list[int] = []
        sub = receiver.declare_subscriber(
            "adacov/t/**", lambda sample: sizes.append(len(sample.payload.to_bytes()))
        )
        assert poll(lambda: sender.put("adacov/t/small", b"s") or bool(sizes), 10.0)
        # BLOCK: the sender queues it whole rather than dropping it under its own congestion
        block = zenoh.CongestionControl.BLOCK
        # (three times: zenoh's sender sets up shared memory on its first large message, and
        # with it on at the receiver the later ones came through whole)
        for _ in range(3):
            sender.put("adacov/t/big", b"z" * 12_000_000, congestion_control=block)
        sender.put("adacov/t/after", b"after", congestion_control=block)
        assert poll(lambda: 5 in sizes, 10.0)  # "after" came, behind the big one
        assert 12_000_000 not in sizes, [n for n in sizes if n > 5]
        sub.undeclare()


def test_network_thread_subscription_runs_on_zenohs_own_thread(
    pair: tuple[ZenohBus, ZenohBus],
) -> None:
    a, b = pair
    got: list[tuple[bytes, int]] = []
    b.subscribe(
        "adacov/t/state/*",
        lambda key, payload: got.append((payload, threading.get_ident())),
        network_thread=True,
    )
    python_threads = {t.ident for t in threading.enumerate()}

    def delivered() -> bool:
        a.put("adacov/t/state/a", b"x")
        return bool(got)

    assert poll(delivered, 5.0)
    assert got[0][0] == b"x"
    assert got[0][1] not in python_threads  # zenoh's receiving thread, not a Python one
