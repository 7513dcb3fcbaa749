"""``adacov probe``: against the ARCOS emulator over TCP, with nothing listening, and light sensors.

The emulator's own odometry is the oracle for the pose the probe reports after driving.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import tty
from typing import Any

import pytest

from adacov.drivers.arcos.emulator import TcpServer
from adacov.drivers.base import DriverTimeout
from adacov.drivers.phidgets import PhidgetsLight
from adacov.tools.cli import main
from adacov.tools.ops.probe import probe_light

pytestmark = pytest.mark.integration


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_probe_base_json_against_the_emulator(capsys: pytest.CaptureFixture[str]) -> None:
    with TcpServer("127.0.0.1", 0, name="bench-p3at", battery_v=12.4) as server:
        server.emulator.stall_bumpers = 0x0101 | (0b11 << 9)  # both wheels stalled, 2 front bumps
        argv = ["probe", "base", "--port", server.url, "--drive", "0.3", "--seconds", "1.0"]
        assert main([*argv, "--json"]) == 0
        with server.lock:
            truth = server.emulator.motion
            truth_xy = (truth.x_m, truth.y_m, truth.heading_rad)
    report = json.loads(capsys.readouterr().out)
    assert report["identity"] == {"name": "bench-p3at", "class": "Pioneer", "subclass": "p3at-sh"}
    limits = report["limits"]
    assert (limits["v_top_m_s"], limits["watchdog_s"], limits["sip_cycle_s"]) == (0.7, 2.0, 0.1)
    assert limits["accel_m_s2"] == 0.3 and limits["decel_m_s2"] == 0.6
    assert report["battery_v"] == pytest.approx(12.4)
    assert report["motors_enabled"] is True
    assert report["stall"] is True and report["bumpers"] == {"front": 3, "rear": 0}
    assert report["pose_before"] == {"x_m": 0.0, "y_m": 0.0, "heading_rad": 0.0}
    after = report["pose_after"]
    # the emulator stood still when the probe read its last SIP: mm resolution of XPOS
    assert after["x_m"] == pytest.approx(truth_xy[0], abs=0.0015)
    assert after["y_m"] == pytest.approx(truth_xy[1], abs=0.0015)
    assert after["x_m"] > 0.05
    motion = report["motion"]
    assert motion["distance_m"] == pytest.approx(after["x_m"], abs=1e-9)
    assert 0.0 < motion["peak_v_m_s"] <= 0.3 + 1e-9


def test_probe_base_text_report(capsys: pytest.CaptureFixture[str]) -> None:
    with TcpServer("127.0.0.1", 0) as server:
        assert main(["probe", "base", "--port", server.url]) == 0
    text = capsys.readouterr().out
    assert "subclass 'p3at-sh'" in text and "battery    13.0 V" in text
    assert "motors enabled" in text and "v_top_m_s 0.7" in text


def test_probe_base_closed_port_exits_3(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"socket://127.0.0.1:{free_port()}"
    assert main(["probe", "base", "--port", url, "--timeout", "1"]) == 3
    err = capsys.readouterr().err
    assert f"nothing answers on {url}" in err and "refused" in err


def test_probe_base_silent_pty_exits_3(capsys: pytest.CaptureFixture[str]) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        path = os.ttyname(slave)
        assert main(["probe", "base", "--port", path, "--timeout", "1.5"]) == 3
        err = capsys.readouterr().err
        assert f"nothing answers on {path}" in err and "handshake" in err
    finally:
        os.close(slave)
        os.close(master)


def test_probe_bad_options_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["probe", "base", "--port", "x", "--driver", "arcoss"]) == 2
    assert "did you mean 'arcos'" in capsys.readouterr().err
    assert main(["probe", "light", "--model", "1128"]) == 2
    assert "model must be one of" in capsys.readouterr().err


class FakeLux:
    """A LUX1000 channel whose library thread is simulated by the test's sleep()."""

    initial_lux: float | None = None  # a reading the library delivers right after attach

    def __init__(self, class_name: str) -> None:
        self.handlers: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        if name.startswith("setOn"):
            return lambda fn: self.handlers.__setitem__(name[5:-7], fn)
        return lambda *a: None

    def openWaitForAttachment(self, ms: int) -> None:
        self.handlers["Attach"](self)
        if self.initial_lux is not None:
            self.handlers["IlluminanceChange"](self, self.initial_lux)

    def close(self) -> None:
        return None


def test_probe_light_samples_the_sensor() -> None:
    t = [0.0]
    channels: list[FakeLux] = []

    def factory(name: str) -> FakeLux:
        channels.append(FakeLux(name))
        channels[-1].initial_lux = 100.0
        return channels[-1]

    def sleep(dt: float) -> None:
        t[0] += dt
        channels[0].handlers["IlluminanceChange"](channels[0], 100.0 + 10.0 * round(t[0] * 10))

    sensor = PhidgetsLight(model="lux1000", clock=lambda: t[0], channel_factory=factory)
    report = probe_light(sensor, seconds=1.0, sleep=sleep)
    # readings at t = 0, 0.1, ..., 1.0 s carry 100, 110, ..., 200 lux
    assert report["readings"] == 11 and report["stale"] == 0
    assert report["lux"] == pytest.approx(
        {"min": 100.0, "mean": 150.0, "max": 200.0, "last": 200.0}
    )
    assert not sensor.is_open


def test_probe_light_without_readings_is_a_timeout() -> None:
    t = [0.0]

    def sleep(dt: float) -> None:
        t[0] += dt

    sensor = PhidgetsLight(model="lux1000", clock=lambda: t[0], channel_factory=FakeLux)
    with pytest.raises(DriverTimeout, match="no reading"):
        probe_light(sensor, seconds=0.5, sleep=sleep)


def _libusb_loads() -> bool:
    try:
        from Phidget22._phidget_support import PhidgetSupport

        PhidgetSupport.getDll()
    except (ImportError, OSError):
        return False
    return True


@pytest.mark.skipif(not _libusb_loads(), reason="phidget22 or libusb-1.0-0 missing")
def test_probe_light_with_no_device_exits_3(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["probe", "light", "--model", "1127", "--timeout", "0.2"]) == 3
    assert "plug in the sensor" in capsys.readouterr().err


def test_probe_cli_against_the_emulator_process() -> None:
    cli = [sys.executable, "-m", "adacov.tools.cli"]
    emu = subprocess.Popen([*cli, "arcos-emulator", "--tcp", "127.0.0.1:0"], stdout=subprocess.PIPE)
    try:
        assert emu.stdout is not None
        assert select.select([emu.stdout], [], [], 20.0)[0], "the emulator printed nothing"
        url = emu.stdout.readline().decode().strip()
        result = subprocess.run(
            [*cli, "probe", "base", "--port", url, "--turn", "0.5", "--seconds", "1", "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert result.returncode == 0, result.stderr
        report = json.loads(result.stdout)
        assert report["identity"]["subclass"] == "p3at-sh"
        assert report["motion"]["turned_rad"] > 0.1  # a CCW turn: the heading grew
        assert abs(report["motion"]["distance_m"]) < 0.01
    finally:
        emu.terminate()
        assert emu.wait(timeout=10) == 0
