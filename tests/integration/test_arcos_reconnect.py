"""The ``arcos`` base driver when its link goes away: the emulator killed and restarted, a
dropped connection without auto-reconnect, and the pose kept continuous across a reconnect.

Real-time tests against the ARCOS emulator (a process, or a TCP server in this process).
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers.arcos import drive_for, fresh_read, wait_for

from adacov.drivers.arcos.client import ArcosBase
from adacov.drivers.arcos.emulator import TcpServer
from adacov.drivers.base import DriverLinkLost, wrap_angle

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def tcp() -> Iterator[TcpServer]:
    with TcpServer(port=0) as server:
        yield server


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_emulator_process(port: int) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "adacov.tools.cli", "arcos-emulator", "--tcp", f"127.0.0.1:{port}"],
        cwd=REPO, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline()  # the process prints its URL once it listens
    assert line.strip() == f"socket://127.0.0.1:{port}", line
    return proc


def test_emulator_killed_and_restarted_client_reconnects() -> None:
    port = free_port()
    proc = start_emulator_process(port)
    try:
        with ArcosBase(port=f"socket://127.0.0.1:{port}") as base:
            _, before = drive_for(base, 0.3, 0.0, 0.6)
            proc.kill()
            proc.wait(5)
            with pytest.raises(DriverLinkLost):
                wait_for(lambda: base.read() is None, 2.0, "the link loss")
            with pytest.raises(DriverLinkLost):
                base.drive(0.1, 0.0)
            proc = start_emulator_process(port)
            wait_for(lambda: base.stats["reconnects"] >= 1, 8.0, "the reconnect")
            resumed = fresh_read(base)
            # the new emulator starts at 0; the client re-bases, so the pose continues
            assert resumed.x_m == pytest.approx(before.x_m, abs=0.05)
            _, after = drive_for(base, 0.3, 0.0, 1.5)
            assert after.x_m - resumed.x_m > 0.1
    finally:
        proc.kill()
        proc.wait(5)


def test_manual_reconnect_without_auto(tcp: TcpServer) -> None:
    with ArcosBase(port=tcp.url, reconnect=False) as base:
        fresh_read(base)
        tcp.drop_connection()
        wait_for(lambda: base._link_error is not None, 3.0, "the link loss")
        with pytest.raises(DriverLinkLost):
            base.read()
        # without auto-reconnect the reader thread ends at the loss instead of retrying
        reader = base._thread
        assert reader is not None
        wait_for(lambda: not reader.is_alive(), 10.0, "the reader thread to end")
        assert base.stats["reconnects"] == 0 and base.stats["reconnect_failures"] == 0
        assert tcp.emulator.stats["sessions"] == 1  # nothing happens by itself
        base.reconnect()
        assert fresh_read(base).stamp_s > 0 and tcp.emulator.stats["sessions"] == 2


def _relative(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple:
    from adacov.drivers.arcos.odometry import compose, inverse

    return compose(inverse(a), b)


@pytest.mark.parametrize("behaviour", ["keep", "reset"])
def test_pose_at_open_is_the_origin_and_a_reconnect_keeps_it_continuous(behaviour: str) -> None:
    """docs/arcos.md §10.2: a server that keeps its odometry across sessions and one that resets
    it at OPEN both give pose (0, 0, 0) at the driver's open, and the pose goes on through a
    dropped link. Oracle: the emulator's own world pose, which no session changes."""
    with TcpServer(port=0, odometry_at_open=behaviour) as tcp:
        emu = tcp.emulator
        with ArcosBase(port=tcp.url) as first:
            drive_for(first, 0.3, 0.4, 1.5)  # the robot leaves its power-up pose
        wait_for(lambda: not emu.motion.moving, 2.0, "the robot to stop after CLOSE")
        with ArcosBase(port=tcp.url, reconnect=True) as base:
            odo = fresh_read(base)
            with tcp.lock:
                at_open = emu.world_pose
            assert (odo.x_m, odo.y_m, odo.heading_rad) == pytest.approx((0, 0, 0), abs=2e-3)
            drive_for(base, 0.3, -0.3, 1.0)
            # Stopped before the unplug: motion while the link is down is seen by no SIP, so a
            # server that resets at OPEN cannot report it (the driver re-bases on the new
            # session's first SIP); what must hold is that the reconnect does not jump the pose.
            base.stop()
            wait_for(lambda: not emu.motion.moving, 10.0, "the robot to stop after stop()")
            fresh_read(base)
            tcp.drop_connection()  # a serial unplug: the session ends, the driver reconnects
            wait_for(lambda: base.stats["reconnects"] >= 1, 5.0, "the reconnect")
            odo = fresh_read(base)
            with tcp.lock:
                truth = _relative(at_open, emu.world_pose)
            assert emu.stats["sessions"] >= 3
            assert (odo.x_m, odo.y_m) == pytest.approx(truth[:2], abs=5e-3)
            assert wrap_angle(odo.heading_rad - truth[2]) == pytest.approx(0.0, abs=5e-3)
            assert math.hypot(*truth[:2]) > 0.15  # it did move between open and the end
