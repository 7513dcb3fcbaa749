"""A stall through the ARCOS path: the emulator jams its wheels (fault injection) under a Robot
driving it over real TCP; the drive stops, the state carries the stall, the layer counts it,
and the robot backs off and drives on once the wheels are free."""

from __future__ import annotations

import time

import pytest

from adacov.drivers.arcos.client import ArcosBase
from adacov.drivers.arcos.emulator import TcpServer
from adacov.drivers.arcos.emulator_world import World
from adacov.drivers.field import FieldLight
from adacov.runtime.coverage_config import parse_coverage
from adacov.runtime.local_bus import LocalBus, LocalHub
from adacov.runtime.messages import StateMsg
from adacov.runtime.robot import Robot
from adacov.runtime.safety import SafetyLayer, SafetyParams

pytestmark = pytest.mark.integration
ROOM = [(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]


def drove_on_after_a_stall(msgs: list[StateMsg]) -> bool:
    """A stall, a back-off after it, then forward driving again with free wheels."""
    stalled = [i for i, m in enumerate(msgs) if m.stall]
    if not stalled:
        return False
    after = msgs[stalled[-1] + 1 :]
    backoff = next((i for i, m in enumerate(after) if m.intervention == "backoff"), None)
    return backoff is not None and any(
        m.velocity[0] > 0 and not m.stall and m.intervention is None for m in after[backoff:]
    )


def test_an_injected_stall_stops_the_drive_and_is_reported() -> None:
    params = parse_coverage(
        {"region": [list(p) for p in ROOM], "basis": {"grid": [4, 4], "sigma2": 0.3},
         "limits": {"v_m_s": 0.3, "omega_rad_s": 1.0}}
    )  # fmt: skip
    server = TcpServer(port=0, world=World(ROOM), origin=(0.6, 0.6, 0.8), stall_at_s=1.5,
                       stall_for_s=1.5)  # fmt: skip
    with server:
        base = ArcosBase(port=server.url)
        light = FieldLight(
            base=base, field=lambda x, y, t: 1.0 + x + y, odom_origin=(0.6, 0.6, 0.8)
        )
        robot = Robot(
            robot_id="r1", fleet="t", params=params, base=base, light=light,
            bus=LocalBus(LocalHub(clock=time.monotonic)), clock=time.monotonic,
            odom_origin=(0.6, 0.6, 0.8),
            safety=SafetyLayer(SafetyParams(backoff_m=0.05, backoff_v_m_s=0.1), ROOM),
        )  # fmt: skip
        with robot:
            msgs: list[StateMsg] = []
            end = time.monotonic() + 60.0  # generous: the loop ends on the outcome, not a clock
            while time.monotonic() < end and not drove_on_after_a_stall(msgs):
                msgs.append(robot.tick().msg)
                time.sleep(0.1)  # the robot's 10 Hz period
        stalled = [m for m in msgs if m.stall]
        assert stalled, "the stall never reached the state"
        assert all(m.velocity == (0.0, 0.0) and m.intervention == "stall" for m in stalled)
        after = msgs[msgs.index(stalled[-1]) + 1 :]
        assert any(m.intervention == "backoff" and m.velocity[0] < 0 for m in after)
        assert msgs[-1].safety["stall"] == 1 and not msgs[-1].stall
        assert any(m.velocity[0] > 0 for m in msgs[: msgs.index(stalled[0])])  # it was driving
