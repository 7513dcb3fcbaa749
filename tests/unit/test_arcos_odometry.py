"""Wrap-safe odometry (docs/arcos.md §10.2) across the 15-bit XPOS wrap: more than 33 m driven.

No real time: synthetic SIPs with large steps, and the emulator core on an injected clock.
"""

from __future__ import annotations

import pytest

from adacov.drivers.base import wrap_angle


@pytest.mark.parametrize("subclass", ["p3at-sh", "p3at"])
def test_odometry_across_the_wrap_with_large_synthetic_steps(subclass: str) -> None:
    import random

    from adacov.drivers.arcos.odometry import WrapSafeOdometry
    from adacov.drivers.arcos.protocol import Sip, conv_factors

    f = conv_factors(subclass)
    odo = WrapSafeOdometry(f)
    rng = random.Random(7)
    x = y = th = 0  # true counters, unbounded
    odo.update(Sip(x=0, y=0, th=0))
    for _ in range(400):
        # steps up to 4000 units (the largest ARIA accepts is 4096) and up to half a turn
        x += rng.randint(-1000, 4000)
        y += rng.randint(-4000, 1000)
        th += rng.randint(-2000, 2000)
        sip = Sip(x=x % 0x8000 | (rng.getrandbits(1) << 15), y=y % 0x8000,
                  th=(th + 2048) % 4096 - 2048)  # fmt: skip  # bit 15 of XPOS is junk: masked
        odo.update(sip)
    assert abs(x) > 0x8000 * 4  # wrapped several times
    assert odo.x_m == pytest.approx(x * f.dist_mm / 1000.0, abs=1e-9)
    assert odo.y_m == pytest.approx(y * f.dist_mm / 1000.0, abs=1e-9)
    assert odo.heading_rad == pytest.approx(wrap_angle(th * f.angle_rad), abs=1e-9)


def test_odometry_across_the_wrap_driving_the_emulator_core() -> None:
    """More than 33 m driven by the emulator on an injected clock, read back through the parser."""
    from adacov.drivers.arcos.emulator import ArcosEmulator
    from adacov.drivers.arcos.odometry import WrapSafeOdometry
    from adacov.drivers.arcos.protocol import (
        SIP_TYPES,
        Cmd,
        PacketParser,
        conv_factors,
        decode_sip,
        encode_command,
    )

    now = [0.0]
    emu = ArcosEmulator(clock=lambda: now[0])
    out: list[bytes] = []
    for cmd in (Cmd.SYNC0, Cmd.SYNC1, Cmd.SYNC2):
        out += emu.receive(encode_command(cmd))
    out += emu.receive(encode_command(Cmd.OPEN, 1) + encode_command(Cmd.ENABLE, 1))
    parser, odo = PacketParser(), WrapSafeOdometry(conv_factors("p3at-sh"))
    for k in range(1, 650):
        now[0] = k * 0.1
        out += emu.step()
        if k % 4 == 0:  # a client refreshing its command, well inside the 2 s watchdog
            out += emu.receive(encode_command(Cmd.VEL, 700) + encode_command(Cmd.RVEL, 0))
    sips = [p for p in parser.feed(b"".join(out)) if p.type in SIP_TYPES]
    assert len(sips) > 600 and parser.bad_packets == 0
    for packet in sips:
        odo.update(decode_sip(packet.payload))
    assert emu.motion.x_m > 33.0  # past the 32.768 m wrap of XPOS
    assert odo.x_m == pytest.approx(emu.motion.x_m, abs=0.002)  # XPOS is whole millimetres
    assert odo.y_m == pytest.approx(emu.motion.y_m, abs=0.002)


def test_first_sip_is_the_origin_and_velocities_convert() -> None:
    import math

    from adacov.drivers.arcos.odometry import WrapSafeOdometry
    from adacov.drivers.arcos.protocol import Sip, conv_factors

    odo = WrapSafeOdometry(conv_factors("p3at-sh"))
    # a server that kept its pose from an earlier session: just behind its origin, facing +y
    pose = odo.update(Sip(x=0x7FF0, y=16, th=1024, lvel=-294, rvel=294))
    assert (pose.x_m, pose.y_m, pose.heading_rad) == pytest.approx((0, 0, 0), abs=1e-15)
    # no ROTVEL in the SIP: omega from the wheels, (vR - vL) / 2 * DiffConv (docs/arcos.md §9)
    assert pose.v_m_s == 0.0 and pose.omega_rad_s == pytest.approx(294 * 0.0034)
    # 100 mm along the server's +x (across the XPOS wrap) is 100 mm to the robot's right
    pose = odo.update(Sip(x=84, y=16, th=1024 + 512, lvel=290, rvel=310, rotvel=430))
    assert pose.x_m == pytest.approx(0.0, abs=1e-12) and pose.y_m == pytest.approx(-0.1)
    assert pose.heading_rad == pytest.approx(math.pi / 4)
    assert pose.v_m_s == pytest.approx(0.3) and pose.omega_rad_s == pytest.approx(math.radians(43))
    # p3at (P2OS era): 0.465 mm per XPOS unit
    old = WrapSafeOdometry(conv_factors("p3at"))
    old.update(Sip(x=0))
    assert old.update(Sip(x=1000)).x_m == pytest.approx(0.465)


def test_rebase_keeps_the_pose_across_a_counter_reset() -> None:
    from adacov.drivers.arcos.odometry import WrapSafeOdometry
    from adacov.drivers.arcos.protocol import Sip, conv_factors

    odo = WrapSafeOdometry(conv_factors("p3at-sh"))
    odo.update(Sip(x=0))
    odo.update(Sip(x=1500))
    odo.rebase()  # a reconnect: the new session's counters start again at 0
    assert odo.update(Sip(x=0)).x_m == pytest.approx(1.5)
    assert odo.update(Sip(x=200)).x_m == pytest.approx(1.7)


@pytest.mark.parametrize("kept", [True, False])
def test_rebase_continues_the_pose_whether_the_server_kept_or_reset_its_counters(
    kept: bool,
) -> None:
    """A reconnect after the robot turned: the new session's counters are the old ones (kept)
    or zero (reset at OPEN); either way the reported pose goes on from where it was."""
    import math

    from adacov.drivers.arcos.odometry import WrapSafeOdometry
    from adacov.drivers.arcos.protocol import Sip, conv_factors

    odo = WrapSafeOdometry(conv_factors("p3at-sh"))
    odo.update(Sip(x=0, y=0, th=0))
    odo.update(Sip(x=1000, y=0, th=1024))  # 1 m along x, then turned to face +y
    odo.rebase()
    first = Sip(x=1000, y=0, th=1024) if kept else Sip(x=0, y=0, th=0)
    assert odo.update(first).x_m == pytest.approx(1.0)
    ahead = Sip(x=1000, y=500, th=1024) if kept else Sip(x=500, y=0, th=0)
    pose = odo.update(ahead)  # 0.5 m forward, which is +y in the driver's frame
    assert (pose.x_m, pose.y_m) == (pytest.approx(1.0), pytest.approx(0.5))
    assert pose.heading_rad == pytest.approx(math.pi / 2)
