"""The safety layer inside Robot.tick: it limits what reaches the base and what the state says."""

from __future__ import annotations

import dataclasses

import pytest
from test_robot import Clock, make, params

from adacov.drivers.base import Odometry
from adacov.drivers.loopback import LoopbackBase
from adacov.runtime.local_bus import LocalHub
from adacov.runtime.safety import SafetyLayer, SafetyParams

SQUARE = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]


def layer(**kw: object) -> SafetyLayer:
    return SafetyLayer(SafetyParams(**kw), SQUARE)  # type: ignore[arg-type]


def pair(safety: SafetyLayer | None) -> tuple:  # type: ignore[type-arg]
    clock = Clock()
    hub = LocalHub(clock=clock)
    a = make(hub, clock, "a", (0.1, 0.5, 0.0), safety=safety)  # faces b, its centroid ahead
    b = make(hub, clock, "b", (0.9, 0.5, 3.14))
    b.tick()
    return a, clock


def test_a_peer_closer_than_safe_stops_forward_motion_toward_it() -> None:
    free, _ = pair(None)
    report = free.tick()
    assert report.msg.velocity[0] > 0.1 and report.msg.intervention is None  # the law drives on
    held, _ = pair(layer(separation_safe_m=0.9, separation_slow_m=1.2, backoff_m=0.0))
    report = held.tick()
    assert report.msg.velocity[0] == 0.0 and held.base.command[0] == 0.0
    assert report.msg.intervention == "separation" and report.msg.safety == {"separation": 1}


class StallingBase(LoopbackBase):
    """A loopback base whose odometry reports a wheel stall while ``stalled``."""

    stalled = False

    def read(self) -> Odometry:
        return dataclasses.replace(super().read(), stall=self.stalled)


def test_a_stall_stops_the_drive_and_is_in_the_state() -> None:
    clock = Clock()
    hub = LocalHub(clock=clock)
    robot = make(hub, clock, "a", (0.1, 0.5, 0.0), safety=layer(backoff_m=0.0))
    base = StallingBase(clock=clock, start_pose=(0.1, 0.5, 0.0), v_max_m_s=2.0)
    base.open()
    robot.base = base
    assert robot.tick().msg.velocity[0] > 0.0
    base.stalled = True
    for _ in range(3):
        clock.t += 0.1
        report = robot.tick()
    assert base.command == (0.0, 0.0) and report.msg.velocity == (0.0, 0.0)
    assert report.msg.stall and report.msg.intervention == "stall"
    assert report.msg.safety == {"stall": 1}  # one stall, three ticks
    base.stalled = False
    clock.t += 0.1
    report = robot.tick()
    assert report.msg.intervention is None and report.msg.velocity[0] > 0.0
    assert not report.msg.stall


def test_without_a_layer_the_state_still_carries_the_flags() -> None:
    clock = Clock()
    robot = make(LocalHub(clock=clock), clock, "a", (0.5, 0.5, 0.0), p=params())
    msg = robot.tick().msg
    assert (msg.stall, msg.bumpers, msg.intervention, msg.safety) == (False, 0, None, {})


@pytest.mark.parametrize("driver", ["loopback", "arcos"])
def test_on_by_default_for_real_bases_only(driver: str) -> None:
    from adacov.runtime.safety_config import safety_from_config

    on = safety_from_config({}, "safety", real_base=driver != "loopback", radius_m=0.41)
    assert (on is not None) == (driver == "arcos")
    forced = safety_from_config({"enabled": True}, "safety", real_base=False, radius_m=0.41)
    assert forced == SafetyParams()
