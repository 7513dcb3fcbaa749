"""The Supervisor's rules on explicit times (docs/safety.md "Holds and faults"): a hold stops the
motors when it begins, a flapping condition is one persisting hold, waiting holds never latch,
and the report and STATUS text carry the reasons."""

from __future__ import annotations

from helpers.fakes import RecordingBase

from adacov.runtime.daemon_config import DaemonOptions
from adacov.runtime.modes import MotorGuard
from adacov.runtime.supervisor import Supervisor


def supervisor(**options: object) -> tuple[Supervisor, RecordingBase]:
    base = RecordingBase()
    opts = DaemonOptions(autostart=True, resume_after_s=1.0, hold_limit_s=5.0, **options)  # type: ignore[arg-type]
    return Supervisor(MotorGuard(base), opts), base


def test_a_hold_stops_the_motors_when_it_begins_and_only_then() -> None:
    sup, base = supervisor()
    sup.observe("odometry", True, 0.0, "0.6 s old")
    sup.observe("odometry", True, 0.1, "0.7 s old")
    assert base.calls == [("stop", 0.0, 0.0)] and not sup.may_drive()
    assert sup.report().hold == "odometry" and sup.report().holds == {"odometry": 1}
    sup.observe("odometry", False, 1.05)  # 0.95 s after the last stale reading: still held
    assert not sup.may_drive()
    sup.observe("odometry", False, 1.1)
    assert sup.may_drive() and sup.modes.mode == "running" and sup.report().hold is None


def test_a_flapping_condition_is_one_hold_that_latches_when_it_persists() -> None:
    sup, _ = supervisor()
    t = 0.0
    while t < 6.0:  # stale every 0.5 s, fresh in between: never 1 s clean
        sup.observe("odometry", int(t * 10) % 5 == 0, t, "stale")
        t = round(t + 0.1, 1)
    assert sup.counts == {"odometry": 1}
    assert sup.modes.mode == "fault" and sup.modes.fault_reason.startswith("odometry held 5.0 s")
    assert sup.guard.inhibited


def test_waiting_holds_never_latch_and_end_at_once() -> None:
    sup, _ = supervisor(quorum=1)
    for k in range(100):  # 10 s alone: longer than hold_limit_s
        sup.observe_peers([], k / 10)
    assert sup.modes.mode == "running" and sup.hold_reason == "quorum"
    assert sup.status_text(0) == "running, 0 peers, holding: quorum (0 of 1 seen)"
    sup.observe_peers(["r2"], 10.0)
    assert sup.may_drive()
    sup.observe_peers([], 10.1)  # seen once, now gone: the peer-loss hold
    assert sup.hold_reason == "peers" and sup.counts == {"quorum": 1, "peers": 1}


def test_link_down_past_its_limit_is_the_exit_reason() -> None:
    sup, _ = supervisor(link_exit_s=3.0)
    sup.observe("link", True, 0.0, "socket disconnected")
    assert sup.report().link == "down" and sup.exit_reason(2.9) is None
    sup.observe("link", True, 3.1, "socket disconnected")
    assert sup.exit_reason(3.1) == "base link down for 3.1 s (socket disconnected)"


def test_status_names_the_peers_held_on_an_old_state() -> None:
    """docs/operations.md (daemon.peer_hold_s): STATUS says how many peers are held."""
    sup, _ = supervisor()
    sup.observe_peers(["r2", "r3", "r4"], 0.0)
    assert sup.status_text(3) == "running, 3 peers"
    assert sup.status_text(3, 1) == "running, 3 peers (1 held on an old state)"
