"""Robot: drivers + LocalBus + coverage tick on an injected clock (docs/protocol.md, safety.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from adacov.drivers.loopback import LoopbackBase, LoopbackLight
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage_config import parse_coverage
from adacov.runtime.local_bus import LocalBus, LocalHub
from adacov.runtime.messages import encode_state, state_key
from adacov.runtime.robot import Robot, RobotFault
from adacov.runtime.validation import StateValidator

REGION = [[0, 0], [1, 0], [1, 1], [0, 1]]


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def params(**steering: float) -> CoverageParams:
    cfg = {
        "region": REGION,
        "basis": {"grid": [8, 8], "sigma2": 0.05},
        "steering": {"gamma": 3.0, **steering},
        "limits": {"v_m_s": 2.0, "omega_rad_s": 10.0},
    }
    return parse_coverage(cfg)


def field(x: float, y: float, t: float) -> float:
    return 1.0 + x + 2.0 * y


def make(
    hub: LocalHub,
    clock: Clock,
    rid: str,
    pose: tuple[float, float, float],
    p: CoverageParams | None = None,
    lux_per_unit: float = 1.0,
    **kw: object,
) -> Robot:
    base = LoopbackBase(clock=clock, start_pose=pose, v_max_m_s=2.0, omega_max_rad_s=10.0)
    light = LoopbackLight(clock=clock, base=base, field=field, lux_per_unit=lux_per_unit)
    robot = Robot(
        robot_id=rid,
        fleet="t",
        params=p or params(),
        base=base,
        light=light,
        bus=LocalBus(hub),
        clock=clock,
        lux_per_unit=lux_per_unit,
        **kw,  # type: ignore[arg-type]
    )
    robot.open()
    return robot


@pytest.fixture
def world() -> tuple[LocalHub, Clock]:
    clock = Clock()
    return LocalHub(clock=clock), clock


def test_peers_are_fresh_by_local_time_and_dropped_when_stale(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    a = make(hub, clock, "a", (0.2, 0.2, 0.0), stale_after_s=0.5)
    b = make(hub, clock, "b", (0.8, 0.8, 0.0), stale_after_s=0.5)
    assert not b.peers_seen
    a.tick()
    assert set(b.fresh_peers()) == {"a"} and b.peers_seen
    np.testing.assert_allclose(b.fresh_peers()["a"].position, [0.2, 0.2])
    report = b.tick()
    assert set(report.peers) == {"a"} and report.result.neighbours == ["a"]
    clock.t = 0.6  # a said nothing for 0.6 s of *local* time: gone, whatever its stamps say
    assert b.fresh_peers() == {}
    assert b.peers_seen
    a.close(), b.close()


def test_publication_lag_runs_from_the_stamp_to_the_puts_return(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    wall = Clock()
    wall.t = 1.7e9
    a = make(hub, clock, "a", (0.2, 0.2, 0.0), wall_clock=wall)
    publish = a.bus.publish

    def slow_publish(key: str, msg: object, encode: object) -> None:  # a put taking 0.25 s
        wall.t += 0.25
        publish(key, msg, encode)  # type: ignore[arg-type]

    a.bus.publish = slow_publish  # type: ignore[method-assign]
    report = a.tick()
    assert report.msg.stamp_s == 1.7e9 and a.publish_lag_s == pytest.approx(0.25)
    a.close()


def test_cell_is_the_bisector_half(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    a = make(hub, clock, "a", (0.25, 0.5, 0.0))
    b = make(hub, clock, "b", (0.75, 0.5, 0.0))
    a.tick()
    cell = b.tick().result.cell
    xs = np.asarray(cell)[:, 0]
    assert xs.min() == pytest.approx(0.5) and xs.max() == pytest.approx(1.0)
    a.close(), b.close()


def test_liveliness_loss_drops_peer_and_restart_is_accepted(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    a = make(hub, clock, "a", (0.2, 0.2, 0.0))
    b = make(hub, clock, "b", (0.8, 0.8, 0.0))
    for k in range(5):
        clock.t = 0.1 * k
        a.tick()
    assert "a" in b.fresh_peers()
    a.close()  # its token vanishes
    assert b.fresh_peers() == {}
    a2 = make(hub, clock, "a", (0.3, 0.3, 0.0))  # restarted daemon: seq starts again at 1
    a2.tick()
    assert a2.seq == 1 and "a" in b.fresh_peers()
    assert b.validator.rejected["seq"] == 0
    a2.close(), b.close()


def test_foreign_fingerprint_is_ignored_and_counted(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    a = make(hub, clock, "a", (0.2, 0.2, 0.0), p=params(k=2.0))
    b = make(hub, clock, "b", (0.8, 0.8, 0.0))
    a.tick()
    assert b.fresh_peers() == {}
    assert b.validator.rejected["fingerprint"] == 1
    assert b.validator.foreign == {"a": a.fingerprint}
    a.close(), b.close()


def test_garbage_on_the_bus_is_counted_never_raised(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.8, 0.8, 0.0))
    rogue = LocalBus(hub)
    rogue.open()
    rogue.put(state_key("t", "x"), b"\x00garbage")
    rogue.put(state_key("t", "x"), b'{"schema": "adacov/state/1", "fleet": "t"}')
    report = b.tick()
    assert report.peers == {}
    assert b.validator.rejected == {"json": 1, "type": 1}
    assert report.msg.rejected == {"json": 1, "type": 1}  # reported to the fleet
    rogue.close(), b.close()


def test_published_state_matches_the_tick(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, 0.5), lux_per_unit=200.0)
    got: list = []
    listener = LocalBus(hub)
    listener.open()
    listener.subscribe("adacov/t/state/*", lambda k, p: got.append((k, p)))
    report = b.tick(loop_stats={"period_p50_ms": 100.0})
    validator = StateValidator("t", 64, (0, 0, 1, 1), 0.1, b.fingerprint)
    key, handed = got[0]
    assert handed is report.msg  # in-process: the message object itself, nothing encoded
    msg = validator.validate(key, encode_state("t", handed))
    assert msg == report.msg  # over a network: every field exactly, the estimate too
    assert msg is not None and msg.pose == pytest.approx((0.3, 0.6, 0.5))
    assert msg.a_hat == tuple(report.result.state.a_hat.tolist())
    assert msg.phi_meas == pytest.approx(field(0.3, 0.6, 0.0))  # lux / lux_per_unit
    assert msg.velocity == (report.result.steering.u, report.result.steering.omega)
    assert msg.loop == {"period_p50_ms": 100.0} and msg.battery_v == 13.0
    assert b.base.command == pytest.approx(msg.velocity)
    listener.close(), b.close()


def test_no_drive_stops_the_base(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, 0.0))
    b.tick()
    assert b.base.command != (0.0, 0.0)
    report = b.tick(drive=False, mode="paused")
    assert b.base.command == (0.0, 0.0)
    assert report.msg.velocity == (0.0, 0.0) and report.msg.mode == "paused"
    b.close()


def test_stale_odometry_faults_and_stops(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, 0.0), reading_max_age_s=0.5)
    b.tick()
    b.base.freeze()
    clock.t = 0.4
    b.tick()  # 0.4 s old: still usable
    clock.t = 0.6
    with pytest.raises(RobotFault) as err:
        b.tick()
    assert err.value.reason == "odometry" and "0.60 s old" in str(err.value)
    assert b.base.command == (0.0, 0.0)
    b.close()


def test_stale_light_faults_and_stops(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, 0.0), stale_after_s=0.5)
    b.tick()
    b.light.freeze()
    clock.t = 0.3
    b.tick()  # 0.3 s old: still usable
    clock.t = 0.7
    with pytest.raises(RobotFault) as err:
        b.tick()
    assert err.value.reason == "light" and isinstance(err.value, RuntimeError)
    assert b.base.command == (0.0, 0.0)
    b.close()


def test_reading_age_limit_is_separate_from_peer_freshness(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    a = make(hub, clock, "a", (0.7, 0.7, 0.0))
    b = make(hub, clock, "b", (0.3, 0.6, 0.0), stale_after_s=1.0, reading_max_age_s=0.3)
    a.tick()
    b.tick()
    b.light.freeze()
    clock.t = 0.5  # a's state is 0.5 s old: a fresh peer; b's light reading too: too old
    assert set(b.fresh_peers()) == {"a"}
    with pytest.raises(RobotFault) as err:
        b.tick()
    assert err.value.reason == "light" and b.base.command == (0.0, 0.0)
    a.close(), b.close()


def test_exception_in_the_tick_stops_the_base(world, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, 0.0))
    b.tick()
    assert b.base.command != (0.0, 0.0)

    def broken(*args: object) -> None:
        raise ZeroDivisionError("boom")

    monkeypatch.setattr("adacov.runtime.robot.coverage_tick", broken)
    with pytest.raises(ZeroDivisionError):
        b.tick()
    assert b.base.command == (0.0, 0.0)
    b.close()


def test_odometry_origin_is_composed(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.1, 0.0, 0.0), odom_origin=(0.5, 0.2, math.pi / 2))
    report = b.tick()
    assert report.pose == pytest.approx((0.5, 0.3, math.pi / 2))
    b.close()


def test_lone_robot_drives_to_its_centroid(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.1, 0.9, -2.0))
    for k in range(300):
        clock.t = 0.1 * k
        report = b.tick()
    steer = report.result.steering
    assert steer.parked and steer.rho < 2 * steer.rho_min  # the radius of its own cell
    centroid = report.result.integrals.centroid
    assert np.hypot(*(np.array(report.pose[:2]) - centroid)) < 2 * steer.rho_min
    b.close()
    b.close()  # idempotent


def test_deferred_peers_wait_for_receive_and_a_dead_peers_queued_state_stays_dead(
    world,  # type: ignore[no-untyped-def]
) -> None:
    hub, clock = world
    a = make(hub, clock, "a", (0.2, 0.2, 0.0))
    b = make(hub, clock, "b", (0.8, 0.8, 0.0), deferred=True)
    a.tick()
    assert b.fresh_peers() == {}  # queued on the bus, not yet handled
    assert b.receive() == 1 and set(b.fresh_peers()) == {"a"}
    # a publishes once more, then its daemon dies (token gone) before b's next tick: the
    # queued state is valid but must not bring a back (it would linger until stale)
    a.tick()
    a.close()
    assert "a" not in b.fresh_peers()
    assert b.receive() == 1 and b.fresh_peers() == {} and b.dropped_gone == 1
    # a restarts (a new token, seq from 1 again): accepted again
    a2 = make(hub, clock, "a", (0.2, 0.2, 0.0))
    a2.tick()
    assert b.receive() == 1 and set(b.fresh_peers()) == {"a"}
    assert sum(b.validator.rejected.values()) == 0


def test_command_is_saturated_to_the_bases_limits_keeping_the_curvature(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, math.pi / 2))  # facing away from most of the region
    b.base.v_max_m_s, b.base.omega_max_rad_s = 0.05, 0.2  # what its CONFIG says, say
    report = b.tick()
    st = report.result.steering  # the law saturated to coverage.limits only (2, 10)
    u, omega = report.msg.velocity
    assert max(abs(u) / 0.05, abs(omega) / 0.2) == pytest.approx(1.0)  # on the tighter limit
    assert u * st.omega == pytest.approx(omega * st.u)  # same direction: curvature kept
    assert b.base.command == pytest.approx((u, omega))
    b.close()


def test_a_held_tick_republishes_the_last_state_stopped_with_its_reason(world) -> None:  # type: ignore[no-untyped-def]
    from adacov.runtime.supervisor import Supervision

    hub, clock = world
    b = make(hub, clock, "b", (0.3, 0.6, 0.0))
    heard = StateValidator("t", b.params.basis.m, b.params.region.bounds, 1.0, b.fingerprint)
    got: list = []
    hub_bus = LocalBus(hub)
    hub_bus.open()
    hub_bus.subscribe("adacov/t/state/*", lambda k, p: got.append(heard.validate(k, p)))
    first = b.tick().msg
    sup = Supervision(holds={"link": 1}, hold="link", link="down", quorum=0, shortfall=None)
    assert b.publish_held(mode="running", supervision=sup)
    assert got[-1] is not None and got[-1].seq == first.seq + 1
    assert got[-1].velocity == (0.0, 0.0) and got[-1].pose == first.pose
    assert (got[-1].hold, got[-1].link, got[-1].holds) == ("link", "down", {"link": 1})
    b.close()


def test_after_a_freeze_states_held_on_the_bus_are_judged_by_their_arrival(
    world,  # type: ignore[no-untyped-def]
) -> None:
    """The loop of b stalls for 8 s (stale_after_s 1 s); its peers published just before and
    then went silent (token still there): their states arrived 8 s ago, so b's first tick
    after the stall has no fresh peer, although the states were only drained now."""
    hub, clock = world
    peers = [make(hub, clock, r, (0.2 + 0.3 * i, 0.3, 0.0)) for i, r in enumerate("pqr")]
    b = make(hub, clock, "b", (0.8, 0.8, 0.0), deferred=True, stale_after_s=1.0)
    for robot in peers:
        robot.tick()
    clock.t = 8.0  # the stall: nothing drained meanwhile
    assert b.receive() == 3 and b.fresh_peers() == {}
    clock.t = 8.1
    peers[0].tick()  # arrives now: fresh
    assert b.receive() == 1 and set(b.fresh_peers()) == {"p"}


def test_a_peer_estimate_outside_the_bounds_is_dropped_and_counted(world) -> None:  # type: ignore[no-untyped-def]
    hub, clock = world
    p = dataclasses.replace(params(), a_max=5.0)
    b = make(hub, clock, "b", (0.8, 0.8, 0.0), p=p, deferred=True)
    with LocalBus(hub) as rogue:
        a = make(hub, clock, "a", (0.2, 0.2, 0.0), p=p)
        a.tick()
        assert b.receive() == 1 and set(b.fresh_peers()) == {"a"}
        rogue.put(
            state_key("t", "a"),
            b'{"schema":"adacov/state/1","fleet":"t","robot":"a","seq":99,"stamp":1.0,'
            b'"pose":[0.2,0.2,0.0],"velocity":[0,0],"a_hat":[' + b",".join([b"1e6"] * 64) + b"],"
            b'"centroid":[0.2,0.2],"rho":0.0,"alpha":0.0,"theta":0.0,"mode":"running",'
            b'"fingerprint":"' + b.fingerprint.encode() + b'"}',
        )
        assert b.receive() == 1 and b.validator.rejected["estimate"] == 1
    assert np.all(b.peer_states()["a"].a_hat_array <= 5.0)
