"""A peer whose liveliness token lives is held on its last state, with its age, up to
``peer_hold_s`` (a transport stall is not a topology change); the safety layer treats a held
peer as anywhere within its possible motion since (docs/protocol.md, docs/safety.md)."""

from __future__ import annotations

import pytest
from test_robot import Clock, make  # type: ignore[import-not-found]

from adacov.runtime.local_bus import LocalHub
from adacov.runtime.peers import GONE_GRACE_S
from adacov.runtime.safety import SafetyLayer, SafetyParams, Surroundings

STALE, HOLD = 0.5, 2.0


@pytest.fixture
def pair() -> tuple[Clock, object, object]:
    clock = Clock()
    hub = LocalHub(clock=clock)
    a = make(hub, clock, "a", (0.2, 0.2, 0.0), stale_after_s=STALE, peer_hold_s=HOLD)
    b = make(hub, clock, "b", (0.8, 0.8, 0.0), stale_after_s=STALE, peer_hold_s=HOLD)
    a.tick()  # a's one state, received by b at t = 0
    yield clock, a, b
    a.close(), b.close()


def test_a_live_peer_is_held_past_stale_after_s_until_peer_hold_s(pair) -> None:  # type: ignore[no-untyped-def]
    clock, _, b = pair
    clock.t = STALE - 0.01
    assert set(b.fresh_peers()) == {"a"} and b.peers_held == 0
    clock.t = HOLD - 0.01  # silent, token alive: kept, and counted as held
    assert set(b.fresh_peers()) == {"a"} and b.peers_held == 1
    report = b.tick()
    assert report.msg.peers == 1 and report.msg.peers_held == 1
    clock.t = HOLD + 0.01
    assert b.fresh_peers() == {} and b.peers_held == 0


def test_a_peer_whose_token_went_away_is_dropped_at_once(pair) -> None:  # type: ignore[no-untyped-def]
    clock, a, b = pair
    a.close()  # withdraws its liveliness token
    assert b.fresh_peers() == {}


def test_without_peer_hold_s_a_stale_peer_is_dropped_as_before() -> None:
    clock = Clock()
    hub = LocalHub(clock=clock)
    a = make(hub, clock, "a", (0.2, 0.2, 0.0), stale_after_s=STALE)
    b = make(hub, clock, "b", (0.8, 0.8, 0.0), stale_after_s=STALE)
    a.tick()
    clock.t = STALE + 0.01
    assert b.fresh_peers() == {}
    a.close(), b.close()


def test_a_held_peer_is_widened_by_its_possible_motion_since(pair) -> None:  # type: ignore[no-untyped-def]
    clock, a, b = pair
    sent = a.last_msg
    v = abs(sent.velocity[0])
    clock.t = 1.5  # 1.0 s beyond stale_after_s
    (_, radii) = b.peers.positions_ahead(["a"], clock.t, 0.1, v_bound_m_s=0.4)
    assert radii == [pytest.approx((v + 0.4) * (1.5 - STALE))]
    clock.t = STALE - 0.1  # not yet stale: extrapolated only, no doubt
    (_, radii) = b.peers.positions_ahead(["a"], clock.t, 0.1, v_bound_m_s=0.4)
    assert radii == [0.0]


ROOM = [(0.0, 0.0), (6.0, 0.0), (6.0, 6.0), (0.0, 6.0)]


@pytest.mark.parametrize(
    ("doubt", "factor"),
    [(0.0, 1.0), (0.5, 1.0), (0.95, 0.5), (1.1, 0.0), (2.0, 0.0)],
)
def test_separation_counts_the_gap_to_the_nearest_point_a_held_peer_may_be_at(
    doubt: float, factor: float
) -> None:
    """Peer 2.0 m ahead (slow 1.2, safe 0.9): the gap is 2.0 - doubt, v scales on it."""
    layer = SafetyLayer(SafetyParams(), ROOM)
    around = Surroundings(pose=(2.0, 3.0, 0.0), peers=[(4.0, 3.0)], peer_doubt_m=[doubt])
    out = layer.apply(0.4, 0.3, around, 0.0)
    assert out.v_m_s == pytest.approx(0.4 * factor, abs=1e-12)
    assert out.omega_rad_s == 0.3  # turning stays free


def test_inside_a_held_peers_doubt_no_direction_is_away() -> None:
    layer = SafetyLayer(SafetyParams(), ROOM)
    behind = Surroundings(pose=(2.0, 3.0, 0.0), peers=[(1.0, 3.0)], peer_doubt_m=[1.5])
    assert layer.apply(0.4, 0.0, behind, 0.0).v_m_s == 0.0  # moving away from its centre too
    fresh = Surroundings(pose=(2.0, 3.0, 0.0), peers=[(1.0, 3.0)])
    assert layer.apply(0.4, 0.0, fresh, 0.0).v_m_s == pytest.approx(0.4)


def test_a_robot_still_sending_after_its_token_went_is_taken_back(pair) -> None:  # type: ignore[no-untyped-def]
    # the bus reported a's token gone and never its return (zenoh may deliver a reconnected
    # session's token before the old session's removal): a's states within GONE_GRACE_S are
    # a dead daemon's in flight; a robot still sending after that is alive and a peer again
    clock, a, b = pair
    b.peers.on_alive("a", False)
    assert b.fresh_peers() == {}
    clock.t = GONE_GRACE_S - 0.1
    a.tick()
    assert b.fresh_peers() == {} and b.dropped_gone == 1
    clock.t = GONE_GRACE_S + 0.1
    a.tick()
    assert set(b.fresh_peers()) == {"a"} and b.peers.revived == 1


def test_fresh_peers_are_the_newest_states_in_arrival_order_and_a_silent_one_goes() -> None:
    # the table keeps each peer's newest state: fresh() hands those positions over in the order
    # the peers first arrived (the cell's clip order follows it), drops a silent one past
    # stale_after_s, and takes it back at the end of the order when it sends again
    clock = Clock()
    hub = LocalHub(clock=clock)
    c, a, b = (make(hub, clock, r, (x, 0.3, 0.0), stale_after_s=STALE) for r, x in
               (("c", 0.7), ("a", 0.2), ("b", 0.5)))  # fmt: skip
    d = make(hub, clock, "d", (0.5, 0.8, 0.0), stale_after_s=STALE)
    for robot in (c, a, b):
        robot.tick()
    peers = d.fresh_peers()
    assert list(peers) == ["c", "a", "b"] and d.peers_held == 0
    clock.t = 0.6 * STALE
    for robot in (a, b):
        robot.tick()
    clock.t = STALE + 0.01  # c sent last at 0, a and b at 0.6 STALE
    peers = d.fresh_peers()
    assert list(peers) == ["a", "b"]
    for name, robot in (("a", a), ("b", b)):
        assert robot.last_msg is not None
        assert tuple(peers[name].position) == robot.last_msg.pose[:2]
    assert "c" not in d.peer_states()
    c.tick()
    assert list(d.fresh_peers()) == ["a", "b", "c"]
    for robot in (a, b, c, d):
        robot.close()
