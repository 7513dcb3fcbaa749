"""A daemon on a real ``adacov arcos-emulator`` process over TCP: the start-up waits for odometry
(exit 3 naming the port when none comes), and a killed and restarted emulator (a serial unplug)
is a ``link`` hold that the daemon survives, publishing its state with the reason, reconnecting
and driving again by itself; a link that stays down ends in exit 4 after daemon.link_exit_s."""

from __future__ import annotations

import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from adacov.runtime.config import load_yaml
from adacov.tools.demo.emulated import emulator_cmd, over_emulators, room_of
from adacov.tools.demo.fleet import Processes, daemon_cmd, free_ports
from adacov.tools.ops.observer import Observer, poll

pytestmark = pytest.mark.integration
ROBOT = "loop-1"


def arcos_fleet(
    fleet_file: Any, emu_port: int, base: dict[str, Any] | None = None, **daemon: Any
) -> tuple[Path, dict[str, Any]]:
    """A one-robot fleet file on the emulator at ``emu_port`` with the field light."""
    path, _ = fleet_file(1)
    loopback = load_yaml(path)
    cfg = over_emulators(loopback, [emu_port], {"enabled": False})
    cfg["base"] = {**cfg["base"], **(base or {})}
    cfg["daemon"] = {**cfg.get("daemon", {}), "autostart": True, **daemon}
    path.write_text(yaml.safe_dump(cfg))
    return path, loopback


def start_emulator(procs: Processes, loopback: dict[str, Any], port: int, tmp: Path) -> None:
    pose = loopback["robots"][ROBOT]["base"]["start_pose"]
    procs.start("emu", emulator_cmd(port, ROBOT, pose, room_of(loopback), tmp / "world"))
    assert poll(lambda: "socket://" in procs.log_text("emu"), 20.0), procs.log_text("emu")


def test_no_odometry_at_start_up_exits_3_naming_the_port(tmp_path: Path, fleet_file: Any) -> None:
    # something accepts the connection but never speaks ARCOS: no SIP ever arrives
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    path, _ = arcos_fleet(fleet_file, port, first_odom_timeout_s=1.0)
    cfg = load_yaml(path)
    cfg["base"] = {**cfg["base"], "connect_timeout_s": 1.0, "reconnect": False}
    path.write_text(yaml.safe_dump(cfg))
    try:
        proc = subprocess.run(daemon_cmd(path, ROBOT), capture_output=True, text=True, timeout=60)
    finally:
        srv.close()
    assert proc.returncode == 3, proc.stderr
    assert f"socket://127.0.0.1:{port}" in proc.stderr and "hardware unavailable" in proc.stderr


def test_emulator_killed_and_restarted_is_a_link_hold_the_daemon_survives(
    tmp_path: Path, procs: Processes, observer: Observer, fleet_file: Any
) -> None:
    port = free_ports(1)[0]
    path, loopback = arcos_fleet(
        fleet_file, port, {"reconnect_backoff_max_s": 1.0}, hold_limit_s=60.0, link_exit_s=60.0
    )
    start_emulator(procs, loopback, port, tmp_path)
    procs.start(ROBOT, daemon_cmd(path, ROBOT))
    moving = observer.wait_for(lambda s: ROBOT in s and s[ROBOT].velocity != (0.0, 0.0), 30.0)
    assert moving is not None and moving[ROBOT].link == "up"
    procs.signal("emu", signal.SIGKILL)  # the serial unplug
    t_kill = time.monotonic()
    down = observer.wait_for(lambda s: ROBOT in s and s[ROBOT].link == "down", 15.0, max_age_s=0.5)
    assert down is not None, procs.log_text(ROBOT)[-2000:]
    held = down[ROBOT]
    assert held.hold == "link" and held.velocity == (0.0, 0.0) and held.mode == "running"
    # the daemon keeps publishing while the link is down: the fleet sees it holding
    assert poll(lambda: sum(m.link == "down" for _, _, m in observer.since(t_kill)) >= 10, 15.0)
    assert procs.procs[ROBOT].poll() is None  # alive
    start_emulator(procs, loopback, port, tmp_path)
    t_back = time.monotonic()
    back = observer.wait_for(
        lambda s: ROBOT in s and s[ROBOT].link == "up" and s[ROBOT].velocity != (0.0, 0.0),
        30.0,
        max_age_s=0.5,
    )
    assert back is not None, procs.log_text(ROBOT)[-2000:]
    assert back[ROBOT].hold is None and back[ROBOT].holds.get("link", 0) >= 1
    assert back[ROBOT].mode == "running"  # resumed by itself: no operator clear
    print(f"link hold: down seen, drove again {time.monotonic() - t_back:.1f} s after restart")
    log = procs.log_text(ROBOT)
    assert "hold: link" in log and "hold over: link" in log and "Traceback" not in log


def test_link_down_past_its_limit_exits_4(
    tmp_path: Path, procs: Processes, observer: Observer, fleet_file: Any
) -> None:
    port = free_ports(1)[0]
    path, loopback = arcos_fleet(fleet_file, port, hold_limit_s=1.0, link_exit_s=3.0)
    start_emulator(procs, loopback, port, tmp_path)
    procs.start(ROBOT, daemon_cmd(path, ROBOT))
    assert observer.wait_for(lambda s: ROBOT in s, 30.0) is not None
    procs.signal("emu", signal.SIGKILL)
    faulted = observer.wait_for(lambda s: ROBOT in s and s[ROBOT].mode == "fault", 20.0)
    assert faulted is not None and faulted[ROBOT].link == "down"  # past hold_limit_s: latched
    assert procs.wait(ROBOT, 30.0) == 4
    assert "base link down for" in procs.log_text(ROBOT)
