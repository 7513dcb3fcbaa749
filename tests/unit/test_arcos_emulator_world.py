"""The emulated P3-AT's world: stalls at walls and robots, sonar echoes, injected stalls, and
odometry that SETO or a reset at OPEN moves while the robot stays put. Injected clock.

Oracles: the room's geometry by hand (a wall at x = 2 m, a 0.3 m disc) and docs/arcos.md §9's
sonar positions.
"""

from __future__ import annotations

import math

import pytest
from helpers.emulator import Clock, drive, opened, send, sips

from adacov.drivers.arcos import protocol as p
from adacov.drivers.arcos.emulator_world import World

ROOM = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]


def in_room(clock: Clock, origin=(1.0, 1.0, 0.0), **kwargs: object):  # type: ignore[no-untyped-def]
    emu = opened(clock, world=World(ROOM, radius_m=0.3), origin=origin, **kwargs)
    send(emu, p.Cmd.ENABLE, 1)
    return emu


def test_driving_into_a_wall_stalls_at_contact_and_reports_it() -> None:
    clock = Clock()
    emu = in_room(clock)
    send(emu, p.Cmd.VEL, 300)
    last = sips(drive(emu, clock, clock.t + 6.0))[-1]  # 1.8 m of road, 0.4 m to the wall
    x, y, _ = emu.world_pose
    assert x == pytest.approx(2.0 - 0.3, abs=0.003) and y == pytest.approx(1.0, abs=1e-9)
    assert last.left_stall and last.right_stall and last.stall_bumpers & 0x0200  # front bumper
    send(emu, p.Cmd.VEL, 0)  # nothing pushes: no stall
    assert not sips(drive(emu, clock, clock.t + 0.5))[-1].left_stall
    send(emu, p.Cmd.VEL, -200)  # away from the wall is free
    assert not sips(drive(emu, clock, clock.t + 1.0))[-1].left_stall
    assert emu.world_pose[0] < 1.6


def test_another_robot_blocks_like_a_wall() -> None:
    clock = Clock()
    emu = in_room(clock, origin=(1.0, 1.0, math.pi / 2))  # facing +y
    assert emu.world is not None
    emu.world.others = [(1.0, 1.8)]  # straight ahead
    send(emu, p.Cmd.VEL, 300)
    drive(emu, clock, clock.t + 4.0)
    assert emu.world_pose[1] == pytest.approx(1.8 - 0.6, abs=0.003)  # discs touch at 0.6 m
    assert emu.motion.stalled


def test_sonar_sees_the_walls_and_other_robots() -> None:
    clock = Clock()
    emu = in_room(clock, sonar=True)
    (sip,) = sips(drive(emu, clock, clock.t + 0.1))[-1:]
    ranges = dict(sip.sonar)
    # sonar 3 at (245, 27) mm, 10 deg: its beam's rays reach 11.5 deg either side, so the wall at
    # x = 2 m is first met by the ray at -1.46 deg, 0.755 m away
    assert ranges[3] == pytest.approx(755.0 / math.cos(math.radians(10 - 11.459)), abs=1.5)
    # sonar 0 (147, 136) mm, 90 deg: the wall at y = 2 is 0.864 m away on the axis
    assert ranges[0] == pytest.approx(2000 - 1136, abs=1.5)
    assert emu.world is not None
    emu.world.others = [(1.9, 1.0)]  # a robot 0.9 m ahead: its disc begins at 1.6 m
    ranges = dict(sips(drive(emu, clock, clock.t + 0.2))[-1].sonar)
    assert min(ranges[3], ranges[4]) == pytest.approx(1600 - 1245, abs=12)


def test_injected_stall_jams_the_wheels_for_its_window() -> None:
    clock = Clock()
    emu = in_room(clock, stall_at_s=1.0, stall_for_s=1.0)
    send(emu, p.Cmd.VEL, 100)
    sips(drive(emu, clock, clock.t + 1.5))
    x_jammed = emu.world_pose[0]
    during = sips(drive(emu, clock, clock.t + 0.4))
    assert all(s.left_stall and s.right_stall for s in during)
    assert emu.world_pose[0] == pytest.approx(x_jammed, abs=1e-9)
    after = sips(drive(emu, clock, clock.t + 1.0))
    assert not after[-1].left_stall and emu.world_pose[0] > x_jammed + 0.02


@pytest.mark.parametrize("behaviour", ["keep", "reset"])
def test_odometry_at_open_keeps_or_resets_but_the_robot_stays(behaviour: str) -> None:
    clock = Clock()
    emu = in_room(clock, odometry_at_open=behaviour)
    send(emu, p.Cmd.VEL, 200)
    drive(emu, clock, clock.t + 2.0)
    send(emu, p.Cmd.VEL, 0)
    drive(emu, clock, clock.t + 1.0)
    where = emu.world_pose
    send(emu, p.Cmd.CLOSE)
    for cmd in (0, 1, 2):
        send(emu, cmd)
    send(emu, p.Cmd.OPEN, 1)
    assert emu.world_pose == pytest.approx(where, abs=1e-12)
    odo_x = emu.motion.x_m
    assert emu.world is not None and odo_x == (
        0.0 if behaviour == "reset" else pytest.approx(where[0] - 1.0, abs=1e-12)
    )
