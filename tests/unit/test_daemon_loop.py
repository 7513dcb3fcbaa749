"""The daemon's loop logic on a fake clock with a scripted robot: faults, overruns, the peer-loss
hold, commands and the estop fast path (docs/safety.md). No process, no network, no sleeping."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from helpers.fakes import RecordingBase

from adacov.drivers.base import DriverTimeout
from adacov.runtime.commands import CommandMsg, encode_command
from adacov.runtime.config import CONFIG_DIR
from adacov.runtime.daemon import Daemon
from adacov.runtime.daemon_config import DaemonConfig, DaemonOptions, load_daemon_config
from adacov.runtime.daemon_loop import run_loop
from adacov.runtime.messages import cmd_key
from adacov.runtime.modes import MotorGuard


@dataclass
class ScriptedRobot:
    """Stands in for runtime.robot.Robot: records each tick, can raise or lose its peers."""

    d: Any
    clock: Any
    script: Callable[[int], None] = lambda k: None
    peers: dict = field(default_factory=lambda: {"r2": object()})
    peers_seen: bool = True
    ticks: list[tuple[bool, str]] = field(default_factory=list)
    stop_after: int = 50
    validator: Any = field(default_factory=lambda: type("V", (), {"foreign": {}})())
    received: int = 0

    def receive(self) -> int:
        self.received += 1
        return 0

    def fresh_peers(self) -> dict:
        assert self.received == len(self.ticks) + 1  # drained once, before this period's peers
        return self.peers

    def tick(self, *, drive: bool, mode: str, loop_stats: dict, peers: dict) -> None:
        assert peers is self.peers  # the loop took this period's peers once and handed them on
        k = len(self.ticks)
        self.ticks.append((drive, mode))
        if k + 1 >= self.stop_after:
            self.d.stop_requested.set()
        self.script(k)


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> bool:
        self.t += dt
        return False


def make(script: Callable[[int], None] = lambda k: None, **options: Any) -> tuple[Any, ...]:
    cfg = load_daemon_config(CONFIG_DIR / "robots" / "loopback.yaml", "loop-1")
    opts = DaemonOptions(**{**cfg.options.__dict__, **options})
    cfg = DaemonConfig(**{**cfg.__dict__, "options": opts})
    d = Daemon(cfg)
    clock = FakeClock()
    d.clock, d.sleep, d.wall_clock = clock, clock.sleep, clock
    base = RecordingBase()
    d.guard = MotorGuard(base, odom_max_age_s=opts.odom_max_age_s, clock=clock)
    d.robot = ScriptedRobot(d, clock, script)
    from adacov.runtime.commands import CommandValidator

    d.cmd_validator = CommandValidator(cfg.fleet)
    return d, base, clock


def command(d: Any, name: str, target: str | None = None) -> None:
    payload = encode_command(d.cfg.fleet, CommandMsg(name, target, "test", 1, time.time()))
    d._on_command(cmd_key(d.cfg.fleet, target), payload)


def test_autostart_drives_and_never_without_it() -> None:
    d, _, _ = make(autostart=True)
    assert run_loop(d) == 0
    assert all(t == (True, "running") for t in d.robot.ticks)
    d, _, _ = make(autostart=False)
    run_loop(d)
    assert all(t == (False, "paused") for t in d.robot.ticks)


def test_start_command_is_applied_at_the_next_tick() -> None:
    def script(k: int) -> None:
        if k == 4:
            command(d, "start")

    d, _, _ = make(script, autostart=False)
    run_loop(d)
    assert d.robot.ticks[4] == (False, "paused") and d.robot.ticks[5] == (True, "running")


def test_commands_for_other_robots_are_ignored() -> None:
    d, _, _ = make(autostart=False)
    command(d, "start", "loop-2")
    run_loop(d)
    assert d.modes.mode == "paused" and not d.commands


def test_estop_stops_the_base_from_the_command_path() -> None:
    d, base, _ = make(autostart=True)
    d.guard.drive(0.3, 0.0)
    command(d, "estop")
    # latched before any tick ran; the safety worker (not started here) would stop the base,
    # and so does every drive attempt from now on
    assert d.guard.inhibited and d.estop_now.is_set()
    d.guard.drive(0.3, 0.0)
    assert base.calls[-1] == ("stop", 0.0, 0.0)
    run_loop(d)
    assert d.modes.mode == "estop" and all(not drive for drive, _ in d.robot.ticks)
    assert all(mode == "estop" for _, mode in d.robot.ticks)


def test_exception_in_tick_faults_until_clear() -> None:
    def script(k: int) -> None:
        if k == 3:
            raise DriverTimeout("odometry is 0.80 s old")
        if k == 10:
            command(d, "start")  # refused while faulted
        if k == 20:
            command(d, "clear")
        if k == 25:
            command(d, "start")

    d, base, _ = make(script, autostart=True)
    assert run_loop(d) == 0
    drives = [drive for drive, _ in d.robot.ticks]
    assert drives[:4] == [True] * 4 and not any(drives[4:26]) and all(drives[26:])
    assert d.robot.ticks[5][1] == "fault" and d.robot.ticks[22][1] == "paused"
    assert ("stop", 0.0, 0.0) in base.calls and d.modes.refused == {"start": 1}


def test_persistent_failure_exits_4() -> None:
    def script(k: int) -> None:
        if k >= 5:
            raise DriverTimeout("link lost")

    d, _, _ = make(script, autostart=True, fault_exit_s=2.0)
    d.robot.stop_after = 10_000
    assert run_loop(d) == 4
    # failing since tick 5, gave up after 2 s of failures: about 20 more ticks at 10 Hz
    assert len(d.robot.ticks) == pytest.approx(5 + 21, abs=1)


def test_overrun_beyond_limit_is_a_fault() -> None:
    def script(k: int) -> None:
        if k == 7:
            clock.t += 0.7  # the loop hung for 700 ms (limit 0.5 s)

    d, _, clock = make(script, autostart=True, overrun_limit_s=0.5)
    run_loop(d)
    assert d.modes.mode == "fault" and "overrun" in d.modes.fault_reason
    assert d.robot.ticks[7] == (True, "running") and d.robot.ticks[8] == (False, "fault")


def test_small_overrun_is_tolerated() -> None:
    def script(k: int) -> None:
        if k == 7:
            clock.t += 0.3

    d, _, clock = make(script, autostart=True, overrun_limit_s=0.5)
    run_loop(d)
    assert d.modes.mode == "running" and all(drive for drive, _ in d.robot.ticks)


def test_hold_when_every_peer_is_lost_and_resume_when_back() -> None:
    status: dict[int, str] = {}

    def script(k: int) -> None:
        if k == 5:
            d.robot.peers = {}
        if k == 15:
            d.robot.peers = {"r3": object()}
        status[k] = d.status_text()

    d, _, _ = make(script, autostart=True)
    run_loop(d)
    drives = [drive for drive, _ in d.robot.ticks]
    assert drives[:6] == [True] * 6 and not any(drives[6:16]) and all(drives[16:])
    assert all(mode == "running" for _, mode in d.robot.ticks)  # a hold is not a fault
    assert status[10] == "running, 0 peers, holding (every peer lost)"
    assert status[20] == "running, 1 peers"


def test_alone_from_the_start_drives() -> None:
    d, _, _ = make(autostart=True)
    d.robot.peers, d.robot.peers_seen = {}, False
    run_loop(d)
    assert all(drive for drive, _ in d.robot.ticks)


def test_epoch_converts_wall_time_to_the_monotonic_clock() -> None:
    from adacov.runtime.daemon import monotonic_epoch

    ago = monotonic_epoch(time.time() - 5.0)
    assert time.monotonic() - ago == pytest.approx(5.0, abs=0.05)
    assert monotonic_epoch(None) == pytest.approx(time.monotonic(), abs=0.05)


def test_loopback_light_reads_the_truth_relative_to_the_shared_epoch() -> None:
    import numpy as np

    cfg = load_daemon_config(CONFIG_DIR / "robots" / "loopback.yaml", "loop-1")
    # the lab's light (section V): beta + 10 exp(-|mu_j - s|^2 / (2 * 0.7)) on the 8 x 8 grid
    cx, cy = (np.arange(8) + 0.5) * 4.7 / 8, (np.arange(8) + 0.5) * 6.6 / 8
    means = np.array([(x, y) for y in cy for x in cx])

    def phi(q: tuple[float, float], source: tuple[float, float]) -> float:
        a = 0.1 + 10.0 * np.exp(-((means - source) ** 2).sum(axis=1) / (2 * 0.7))
        K = np.exp(-((means - q) ** 2).sum(axis=1) / (2 * 0.7))
        return float(K @ a)

    for ago, source in ((10.0, (1.2, 1.6)), (200.0, (3.5, 5.0))):  # the switch is at 108 s
        d = Daemon(cfg, epoch_unix=time.time() - ago)
        base, light = d.build_drivers()
        base.open()
        light.open()
        assert light.read().lux == pytest.approx(phi((0.6, 0.6), source), rel=1e-9)
