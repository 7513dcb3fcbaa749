"""The ``arcos`` base driver against the ARCOS emulator over a real pty and over TCP.

Real-time tests (each a few seconds). The tests named in PORTABLE take only ``arcos_target`` and
rerun against a real robot from tests/hardware/ when ADACOV_ARCOS_PORT is set; they check the
emulator's side only when ``target.server`` is there.
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Iterator

import pytest
from helpers.arcos import (
    ACCEL_M_S2,
    Target,
    drive_for,
    fresh_read,
    ramp_distance,
    wait_for,
)

from adacov.drivers.arcos.client import ArcosBase
from adacov.drivers.arcos.emulator import GOT_SYNC0, GOT_SYNC1, SYNCED, PtyServer, TcpServer
from adacov.drivers.base import (
    DriverUnavailable,
    wrap_angle,
)

pytestmark = pytest.mark.integration


@pytest.fixture(params=["pty", "tcp"])
def arcos_target(request: pytest.FixtureRequest) -> Iterator[Target]:
    server: PtyServer | TcpServer = PtyServer() if request.param == "pty" else TcpServer(port=0)
    with server:
        yield Target(server.path if isinstance(server, PtyServer) else server.url, server)


# --- portable tests (emulator here, a real robot in tests/hardware) --------------------------


def test_handshake(arcos_target: Target) -> None:
    with ArcosBase(port=arcos_target.url) as base:
        name, cls, subclass = base.status.identity
        assert cls == "Pioneer" and subclass in ("p3at-sh", "p3at") and name
        assert base.limits["from_config"] and base.limits["v_max_m_s"] > 0
        odo = fresh_read(base)
        assert odo.motors_enabled and base.status.motors_enabled
        assert 9.0 < odo.battery_v < 16.0 and not odo.stall
        assert 0 < base.v_max_m_s <= 0.75
        assert base.status.link_stats["packets"] > 0 and base.status.link_stats["bad_packets"] == 0
        if arcos_target.server is not None:
            emu = arcos_target.server.emulator
            assert base.status.identity == ("adacov-emu", "Pioneer", "p3at-sh")
            assert base.limits["accel_m_s2"] == ACCEL_M_S2 and base.limits["watchdog_s"] == 2.0
            assert emu.is_open and emu.motion.enabled
            assert base.status.battery_v == 13.0


def test_straight_line_follows_the_ramp(arcos_target: Target) -> None:
    with ArcosBase(port=arcos_target.url) as base:
        accel = base.limits["accel_m_s2"]
        o0 = fresh_read(base)
        t_cmd, o1 = drive_for(base, 0.3, 0.0, 2.0)
        moved = math.hypot(o1.x_m - o0.x_m, o1.y_m - o0.y_m)
        predicted = ramp_distance(0.3, accel, o1.stamp_s - t_cmd)
        # a SIP period of timing slack at 0.3 m/s is 0.03 m; a real robot also lags its profile
        emulated = arcos_target.server is not None
        assert moved == pytest.approx(predicted, abs=0.035 if emulated else 0.08)
        if emulated:
            assert 0.4 < moved < 0.5  # 0.45 m for 2 s at 0.3 m/s² (issue 3)
        assert o1.v_m_s == pytest.approx(0.3, abs=0.005 if emulated else 0.03)
        assert abs(wrap_angle(o1.heading_rad - o0.heading_rad)) < 0.05


def test_turning_follows_the_ramp(arcos_target: Target) -> None:
    with ArcosBase(port=arcos_target.url) as base:
        alpha = base.limits["alpha_rad_s2"]
        w = math.radians(30.0)  # RVEL is in whole deg/s
        o0 = fresh_read(base)
        t_cmd, o1 = drive_for(base, 0.0, w, 1.5)
        turned = wrap_angle(o1.heading_rad - o0.heading_rad)
        emulated = arcos_target.server is not None
        predicted = ramp_distance(w, alpha, o1.stamp_s - t_cmd)
        assert turned == pytest.approx(predicted, abs=0.03 if emulated else 0.1)
        assert o1.omega_rad_s == pytest.approx(w, abs=0.01 if emulated else 0.05)
        assert math.hypot(o1.x_m - o0.x_m, o1.y_m - o0.y_m) < 0.03  # on the spot


def test_close_stops_the_robot(arcos_target: Target) -> None:
    base = ArcosBase(port=arcos_target.url)
    base.open()
    drive_for(base, 0.3, 0.2, 1.0)
    base.close()
    base.close()  # idempotent
    assert not base.is_open
    if arcos_target.server is not None:
        emu = arcos_target.server.emulator
        wait_for(lambda: not emu.is_open, 10.0, "the emulator to end the session")
        assert emu.motion.v_target == 0.0 and emu.motion.omega_target == 0.0
        assert not emu.motion.enabled
    with ArcosBase(port=arcos_target.url) as again:
        # the decel ramp (0.6 m/s² on the P3-AT) runs on: wait for the base to stand still
        if arcos_target.server is not None:
            wait_for(lambda: not emu.motion.moving, 10.0, "the decel ramp to end")
        else:
            wait_for(lambda: abs(fresh_read(again).v_m_s) < 0.005, 10.0, "the robot at rest")
        assert fresh_read(again).v_m_s == pytest.approx(0.0, abs=0.005)


PORTABLE = (
    "test_handshake",
    "test_straight_line_follows_the_ramp",
    "test_turning_follows_the_ramp",
    "test_close_stops_the_robot",
)


# --- emulator-only tests ----------------------------------------------------------------------


@pytest.fixture
def tcp() -> Iterator[TcpServer]:
    with TcpServer(port=0) as server:
        yield server


@pytest.fixture
def pty() -> Iterator[PtyServer]:
    with PtyServer() as server:
        yield server


def test_drive_is_clamped_to_robot_and_configured_limits(tcp: TcpServer) -> None:
    motion = tcp.emulator.motion
    with ArcosBase(port=tcp.url) as base:
        assert base.v_max_m_s == 0.7  # the emulator's CONFIG TransVelMax beats the 0.75 default
        base.drive(5.0, -10.0)
        wait_for(lambda: motion.v_target > 0, 10.0, "VEL to arrive")
        assert motion.v_target == pytest.approx(0.7)
        assert motion.omega_target == pytest.approx(-math.radians(round(math.degrees(1.74))))
    with ArcosBase(port=tcp.url, v_max_m_s=0.25, omega_max_rad_s=0.5) as base:
        base.drive(1.0, 1.0)
        wait_for(lambda: motion.v_target > 0, 10.0, "VEL to arrive")
        assert motion.v_target == pytest.approx(0.25)
        assert motion.omega_target == pytest.approx(math.radians(29))
        with pytest.raises(ValueError):
            base.drive(math.nan, 0.0)


def test_sensors_are_exposed() -> None:
    with PtyServer(sonar=True) as pty:
        with pty.lock:
            pty.emulator.stall_bumpers = 0x0101 | (1 << 10)  # both wheels stalled, front bumper 2
        with ArcosBase(port=pty.path) as base:
            odo = fresh_read(base)
            assert odo.stall and base.status.stall
            assert base.status.bumpers == (0b10, 0) and odo.bumpers == 1 << 10
            assert base.status.sonar_mm == {i: 5000.0 for i in range(16)}
            assert base.status.last_sip is not None and base.status.last_sip.flags & 0x1E


def test_corrupt_and_dropped_packets_are_counted_not_raised() -> None:
    tcp = TcpServer(port=0, corrupt_rate=0.2, drop_rate=0.1, seed=3)
    with tcp, ArcosBase(port=tcp.url) as base:
        o0 = fresh_read(base)
        stats = base.status  # link_stats is a fresh snapshot per read
        wait_for(lambda: stats.link_stats["bad_packets"] > 0, 30.0, "a corrupted packet")
        o1 = fresh_read(base)
        assert o1.stamp_s > o0.stamp_s and base.status.link_stats["bad_packets"] > 0
        assert tcp.emulator.stats["corrupted_out"] > 0


def test_silent_stream_keeps_the_last_arrival_stamp(pty: PtyServer) -> None:
    # the driver stamps SIPs on arrival and leaves their age to the caller (Robot judges it)
    now = [100.0]
    with ArcosBase(port=pty.path, clock=lambda: now[0]) as base:
        wait_for(lambda: base.status.latest is not None, 10.0, "a SIP")
        assert base.read().stamp_s == 100.0
        pty.silent = True  # the setter holds the server's lock
        dropped = pty.emulator.stats["dropped_out"]
        # three SIP periods of silence on the emulator's side: a SIP it wrote before has landed
        wait_for(lambda: pty.emulator.stats["dropped_out"] >= dropped + 3, 10.0, "silence")
        now[0] = 100.6
        assert base.read().stamp_s == 100.0


def test_deadman_and_keepalive(tcp: TcpServer) -> None:
    emu = tcp.emulator
    with ArcosBase(port=tcp.url, command_timeout_s=0.5) as base:
        base.drive(0.3, 0.0)
        wait_for(lambda: emu.motion.v_target > 0, 10.0, "VEL to arrive")
        wait_for(lambda: emu.motion.v_target == 0.0, 30.0, "the dead-man STOP")
        # the driver's own dead-man stopped it, not the 2 s firmware watchdog (events, not time)
        assert base.stats["deadman_stops"] == 1 and emu.stats["watchdog_trips"] == 0
        # idle past the 2 s firmware watchdog: 13 keep-alives (PULSE every 0.2 s when nothing
        # else goes out) are 2.6 s of idling as the emulator received them
        pulses = emu.stats["packets_in"]
        wait_for(lambda: emu.stats["packets_in"] >= pulses + 13, 30.0, "13 keep-alives")
        assert emu.stats["watchdog_trips"] == 0 and emu.is_open
        assert fresh_read(base).stamp_s > 0


def raw_handshake(sock: socket.socket) -> None:
    from adacov.drivers.arcos.protocol import Cmd, PacketParser, encode_command

    parser = PacketParser()
    for cmd in (Cmd.SYNC0, Cmd.SYNC1, Cmd.SYNC2):
        sock.sendall(encode_command(cmd))
        got: list[int] = []
        while cmd not in got:
            got += [p.type for p in parser.feed(sock.recv(4096))]
    sock.sendall(encode_command(Cmd.OPEN, 1) + encode_command(Cmd.ENABLE, 1))


def came_to_rest(speeds: list[tuple[float, int]]) -> bool:
    """Got going (>= 295 mm/s of the 300 commanded), then a SIP at 0 mm/s."""
    going = next((i for i, (_, v) in enumerate(speeds) if v >= 295), None)
    return going is not None and any(v == 0 for _, v in speeds[going:])


def test_silent_client_trips_the_emulator_watchdog(tcp: TcpServer) -> None:
    from adacov.drivers.arcos.protocol import Cmd, PacketParser, decode_sip, encode_command

    with socket.create_connection((tcp.host, tcp.port), timeout=2.0) as sock:
        raw_handshake(sock)
        sock.sendall(encode_command(Cmd.VEL, 300))
        t_last = time.monotonic()  # the client goes silent after this packet
        parser = PacketParser()
        speeds: list[tuple[float, int]] = []
        # read until the robot got going and came back to rest (a generous cap, not a bound)
        while time.monotonic() - t_last < 60.0 and not came_to_rest(speeds):
            for packet in parser.feed(sock.recv(4096)):
                if packet.type in (0x32, 0x33):
                    sip = decode_sip(packet.payload)
                    speeds.append((time.monotonic() - t_last, (sip.lvel + sip.rvel) // 2))
    assert came_to_rest(speeds) and tcp.emulator.stats["watchdog_trips"] == 1
    # watchdog at 2.0 s (timed exactly on an injected clock in test_arcos_emulator_motion), then
    # 0.3 m/s at 0.6 m/s² decel takes 0.5 s: a load can only make the stop come later
    assert next(t for t, v in speeds if v == 0 and t > 0.5) > 2.3


def test_robot_left_open_is_closed_and_resynced(pty: PtyServer) -> None:
    fd = os.open(pty.path, os.O_RDWR | os.O_NOCTTY)
    try:
        from adacov.drivers.arcos.protocol import Cmd, encode_command

        for cmd, state in ((Cmd.SYNC0, GOT_SYNC0), (Cmd.SYNC1, GOT_SYNC1), (Cmd.SYNC2, SYNCED)):
            os.write(fd, encode_command(cmd))
            wait_for(lambda s=state: pty.emulator.state == s, 5.0, f"the emulator in {state}")
        os.write(fd, encode_command(Cmd.OPEN, 1))
        wait_for(lambda: pty.emulator.is_open, 10.0, "the first session to open")
    finally:
        os.close(fd)  # a client that went away without CLOSE: SIPs keep coming
    with ArcosBase(port=pty.path) as base:
        assert base.status.identity[2] == "p3at-sh"
        fresh_read(base)
    assert pty.emulator.stats["sessions"] == 2


def test_unknown_subclass_is_refused(pty: PtyServer) -> None:
    with pty.lock:
        pty.emulator.identity = ("x", "Pioneer", "p3dx-sh")
    with pytest.raises(DriverUnavailable, match="unknown ARCOS robot subclass 'p3dx-sh'"):
        ArcosBase(port=pty.path).open()
    assert not pty.emulator.is_open


def test_nothing_answers(pty: PtyServer) -> None:
    pty.silent = True
    base = ArcosBase(port=pty.path, connect_timeout_s=1.0)
    with pytest.raises(DriverUnavailable, match="timed out|did not complete"):
        base.open()
    assert not base.is_open
    with pytest.raises(DriverUnavailable, match="cannot open"):
        ArcosBase(port="/dev/nonexistent-arcos").open()


def test_bench_records_a_clean_sip_stream() -> None:
    from adacov.drivers.arcos.protocol import SIP_TYPES, PacketParser
    from adacov.tools.bench.arcos import parser_throughput, record_sip_stream

    stream = record_sip_stream(50)
    packets = PacketParser().feed(stream)
    assert len(stream) == 50 * 89 and len(packets) == 50
    assert all(p.type in SIP_TYPES for p in packets)
    assert parser_throughput(stream, 4096, 1)["mb_s"] > 0


def test_constructor_validates_and_does_no_io() -> None:
    from adacov.drivers import resolve
    from adacov.drivers.base import DriverError

    assert resolve("base", "arcos") is ArcosBase
    base = ArcosBase(port="/dev/nonexistent-arcos")  # no I/O: constructing cannot fail on it
    assert (
        not base.is_open
        and base.status.identity == ("", "", "")
        and math.isnan(base.status.battery_v)
    )
    with pytest.raises(DriverError, match="before open"):
        base.drive(0.1, 0.0)
    with pytest.raises(DriverError, match="before open"):
        base.read()
    base.close()  # closing a driver never opened is fine
    with pytest.raises(ValueError, match="command_timeout_s"):
        ArcosBase(port="socket://127.0.0.1:1", command_timeout_s=0)
    with pytest.raises(ValueError, match="pyserial URL"):
        ArcosBase(port="")
