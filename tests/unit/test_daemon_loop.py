"""The daemon's loop on a fake clock with a scripted robot: commands, faults, holds for
transient conditions (stale odometry, a late tick, a lost link), the peer-loss hold and the quorum
(docs/safety.md). No process, no network, no sleeping."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from helpers.fakes import RecordingBase

from adacov.runtime.commands import CommandMsg, encode_command
from adacov.runtime.config import CONFIG_DIR
from adacov.runtime.daemon import Daemon
from adacov.runtime.daemon_config import DaemonConfig, DaemonOptions, load_daemon_config
from adacov.runtime.messages import cmd_key
from adacov.runtime.robot import RobotFault
from adacov.runtime.supervisor import Supervision


@dataclass
class ScriptedRobot:
    """Stands in for runtime.robot.Robot: records each tick and each held publication; its
    script may raise (a failed tick) or change its peers."""

    d: Any
    script: Callable[[int], None] = lambda k: None
    peers: dict = field(default_factory=lambda: {"r2": object()})
    ticks: list[tuple[bool, str]] = field(default_factory=list)
    published: list[Supervision] = field(default_factory=list)  # every state sent, in order
    stop_after: int = 50
    validator: Any = field(default_factory=lambda: type("V", (), {"foreign": {}})())
    disagreement: Any = field(default_factory=lambda: type("D", (), {"suspects": ()})())
    received: int = 0
    bus_status: dict = field(default_factory=dict)
    peers_held: int = 0  # of the last fresh_peers(), those kept on an old state
    publish_lag_s: float = 0.0  # the last state's stamp to its put's return
    loops: list[dict] = field(default_factory=list)  # the loop statistics of every tick

    def receive(self) -> int:
        self.received += 1
        return 0

    def fresh_peers(self) -> dict:
        assert self.received == len(self.ticks) + 1  # drained once, before this period's peers
        return self.peers

    def tick(self, *, drive: bool, mode: str, loop_stats: dict, peers: dict, supervision: Any):
        assert peers is self.peers  # the loop took this period's peers once and handed them on
        k = len(self.ticks)
        self.ticks.append((drive, mode))
        self.loops.append(loop_stats)
        if k + 1 >= self.stop_after:
            self.d.stop_requested.set()
        self.script(k)  # raising here is a tick that failed after its decision
        self.published.append(supervision)

    def publish_held(self, *, mode: str, supervision: Supervision, loop_stats: dict) -> bool:
        self.published.append(supervision)
        return True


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
    d.supervise(base)
    d.robot = ScriptedRobot(d, script)
    loop = d.control_loop(d.robot)
    return d, loop, base, clock


def command(d: Any, name: str, target: str | None = None) -> None:
    payload = encode_command(d.cfg.fleet, CommandMsg(name, target, "test", 1, time.time()))
    d._on_command(cmd_key(d.cfg.fleet, target), payload)


def drives(d: Any) -> list[bool]:
    return [drive for drive, _ in d.robot.ticks]


def test_autostart_drives_and_never_without_it() -> None:
    d, loop, _, _ = make(autostart=True)
    assert loop.run() == 0
    assert all(t == (True, "running") for t in d.robot.ticks)
    d, loop, _, _ = make(autostart=False)
    loop.run()
    assert all(t == (False, "paused") for t in d.robot.ticks)


def test_each_state_reports_the_publication_lag_of_the_one_before() -> None:
    def script(k: int) -> None:  # tick k's put returned (k + 1) ms after its state's stamp
        d.robot.publish_lag_s = (k + 1) / 1000.0

    d, loop, _, _ = make(script, autostart=True)
    loop.run()
    lags = [stats["publish_ms"] for stats in d.robot.loops]
    assert lags == [0.0, *(float(k + 1) for k in range(len(lags) - 1))]


def test_start_command_is_applied_at_the_next_tick() -> None:
    def script(k: int) -> None:
        if k == 4:
            command(d, "start")

    d, loop, _, _ = make(script, autostart=False)
    loop.run()
    assert d.robot.ticks[4] == (False, "paused") and d.robot.ticks[5] == (True, "running")


def test_commands_for_other_robots_are_ignored() -> None:
    d, loop, _, _ = make(autostart=False)
    command(d, "start", "loop-2")
    loop.run()
    assert d.supervisor.modes.mode == "paused" and not d.commands


def test_estop_stops_the_base_from_the_command_path() -> None:
    d, loop, base, _ = make(autostart=True)
    d.guard.drive(0.3, 0.0)
    command(d, "estop")
    # latched before any tick ran; the safety worker (not started here) would stop the base,
    # and so does every drive attempt from now on
    assert d.guard.inhibited and d.estop_now.is_set()
    d.guard.drive(0.3, 0.0)
    assert base.calls[-1] == ("stop", 0.0, 0.0)
    loop.run()
    assert d.supervisor.modes.mode == "estop" and not any(drives(d))
    assert all(mode == "estop" for _, mode in d.robot.ticks)


def test_exception_in_tick_faults_until_clear() -> None:
    def script(k: int) -> None:
        if k == 3:
            raise ZeroDivisionError("a bug")
        if k == 10:
            command(d, "start")  # refused while faulted
            reasons.append(d.supervisor.modes.fault_reason)
        if k == 20:
            command(d, "clear")
        if k == 25:
            command(d, "start")

    reasons: list[str] = []
    d, loop, base, _ = make(script, autostart=True)
    assert loop.run() == 0
    assert drives(d)[:4] == [True] * 4 and not any(drives(d)[4:26]) and all(drives(d)[26:])
    assert d.robot.ticks[5][1] == "fault" and d.robot.ticks[22][1] == "paused"
    assert ("stop", 0.0, 0.0) in base.calls and d.supervisor.modes.refused == {"start": 1}
    assert reasons == ["ZeroDivisionError: a bug"]


def test_persistent_failure_exits_4() -> None:
    def script(k: int) -> None:
        if k >= 5:
            raise ValueError("non-finite command")

    d, loop, _, _ = make(script, autostart=True, fault_exit_s=2.0)
    d.robot.stop_after = 10_000
    assert loop.run() == 4
    # failing since tick 5, gave up after 2 s of failures: about 20 more ticks at 10 Hz
    assert len(d.robot.ticks) == pytest.approx(5 + 21, abs=1)


def test_a_late_tick_holds_then_resumes_by_itself() -> None:
    """SIGSTOP for 0.8 s: the tick after it is late; a hold, not a latched fault."""

    def script(k: int) -> None:
        if k == 7:
            clock.t += 0.8

    d, loop, base, clock = make(script, autostart=True, overrun_limit_s=0.5, resume_after_s=0.95)
    assert loop.run() == 0
    held = [i for i, drive in enumerate(drives(d)) if not drive]
    # tick 8 is the late one; the 10 on-time ticks after it (1 s) are held, then it drives
    assert held == list(range(8, 18))
    assert d.supervisor.modes.mode == "running" and d.supervisor.counts == {"overrun": 1}
    assert d.robot.published[8].hold == "overrun" and d.robot.published[8].holds == {"overrun": 1}
    assert d.robot.published[-1].hold is None


def test_small_overrun_is_tolerated() -> None:
    def script(k: int) -> None:
        if k == 7:
            clock.t += 0.3

    d, loop, _, clock = make(script, autostart=True, overrun_limit_s=0.5)
    loop.run()
    assert all(drives(d)) and not d.supervisor.counts


def stale_between(first: int, last: int, reason: str = "odometry") -> Callable[[int], None]:
    def script(k: int) -> None:
        if first <= k <= last:
            raise RobotFault(reason, f"{reason} is 0.53 s old")

    return script


def test_stale_odometry_holds_publishes_the_reason_and_resumes() -> None:
    d, loop, _, _ = make(stale_between(5, 9), autostart=True, resume_after_s=0.95)
    assert loop.run() == 0
    # failing at 5..9; the robot drives again 1 s (10 ticks) after the last stale read (9)
    assert drives(d)[:6] == [True] * 6 and not any(drives(d)[6:20]) and all(drives(d)[20:])
    assert d.supervisor.modes.mode == "running" and d.supervisor.counts == {"odometry": 1}
    held = d.robot.published[5]  # the state sent while the tick could not read
    assert held.hold == "odometry" and held.link == "up" and held.holds == {"odometry": 1}


def test_stale_odometry_persisting_past_the_limit_latches_a_fault() -> None:
    d, loop, _, _ = make(stale_between(5, 60), autostart=True, hold_limit_s=3.0)
    d.robot.stop_after = 80
    assert loop.run() == 0
    assert d.supervisor.modes.mode == "fault" and "odometry held 3.0 s" in (
        d.supervisor.modes.fault_reason
    )
    assert not any(drives(d)[6:])  # latched: fresh data again at 61 does not resume


def test_link_loss_holds_reports_down_and_exits_only_past_its_limit() -> None:
    d, loop, _, _ = make(
        stale_between(5, 34, "link"), autostart=True, hold_limit_s=10.0, link_exit_s=5.0
    )
    d.robot.stop_after = 60
    assert loop.run() == 0  # 3 s down: survived
    assert d.robot.published[20].link == "down" and d.robot.published[20].hold == "link"
    assert d.robot.published[-1].link == "up" and all(drives(d)[45:])
    d, loop, _, _ = make(
        stale_between(5, 10_000, "link"), autostart=True, hold_limit_s=10.0, link_exit_s=5.0
    )
    d.robot.stop_after = 10_000
    assert loop.run() == 4
    assert len(d.robot.ticks) == pytest.approx(5 + 51, abs=1)


def test_hold_when_every_peer_is_lost_and_resume_when_back() -> None:
    status: dict[int, str] = {}

    def script(k: int) -> None:
        if k == 5:
            d.robot.peers = {}
        if k == 15:
            d.robot.peers = {"r3": object()}
        status[k] = loop.status_text()

    d, loop, _, _ = make(script, autostart=True)
    loop.run()
    assert drives(d)[:6] == [True] * 6 and not any(drives(d)[6:16]) and all(drives(d)[16:])
    assert all(mode == "running" for _, mode in d.robot.ticks)  # a hold is not a fault
    assert status[10] == "running, 0 peers, holding: peers (every peer seen so far is gone)"
    assert status[20] == "running, 1 peers"
    assert d.supervisor.counts == {"peers": 1}


def test_alone_from_the_start_drives_without_a_quorum() -> None:
    d, loop, _, _ = make(autostart=True, quorum=0)
    d.robot.peers = {}
    loop.run()
    assert all(drives(d))


def test_quorum_keeps_a_lone_robot_still_until_peers_were_seen() -> None:
    status: dict[int, str] = {}

    def script(k: int) -> None:
        if k == 10:
            d.robot.peers = {"r2": object()}
        if k == 20:
            d.robot.peers = {"r2": object(), "r3": object()}
        status[k] = loop.status_text()

    d, loop, _, _ = make(script, autostart=True, quorum=2)
    d.robot.peers = {}
    loop.run()
    assert not any(drives(d)[:21]) and all(drives(d)[21:])
    assert status[5] == "running, 0 peers, holding: quorum (0 of 2 seen)"
    assert status[15] == "running, 1 peers, holding: quorum (1 of 2 seen)"
    assert d.robot.published[5].hold == "quorum" and d.robot.published[5].quorum == 2


def test_epoch_converts_wall_time_to_the_monotonic_clock() -> None:
    from adacov.runtime.daemon_start import monotonic_epoch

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


def test_a_command_is_logged_with_its_sender_and_shown_in_the_state(
    caplog: pytest.LogCaptureFixture,
) -> None:
    d, _, _, _ = make(autostart=False)
    payload = encode_command(d.cfg.fleet, CommandMsg("start", None, "claims-x", 1, time.time()))
    with caplog.at_level("INFO", logger="adacov.daemon"):
        d._on_command(cmd_key(d.cfg.fleet), payload, "operator-7")
    assert d.robot.bus_status == {"last_command": "start", "command_sender": "operator-7"}
    assert "command start from operator-7 (says it is 'claims-x')" in caplog.text
