"""Operating modes and the motor interlock (docs/safety.md), with a recording fake base."""

from __future__ import annotations

import threading

import pytest
from helpers.fakes import RecordingBase

from adacov.drivers.base import DriverLinkLost
from adacov.runtime.modes import ModeMachine, MotorGuard


def test_never_drives_before_start_unless_autostart() -> None:
    assert ModeMachine().mode == "paused" and not ModeMachine().drives
    assert ModeMachine(autostart=True).drives


@pytest.mark.parametrize(
    ("commands", "mode"),
    [
        (["start"], "running"),
        (["start", "pause"], "paused"),
        (["start", "stop"], "stopped"),
        (["start", "stop", "start"], "running"),
        (["start", "estop"], "estop"),
        (["start", "estop", "start"], "estop"),  # latched: start does not release it
        (["start", "estop", "pause", "stop"], "estop"),
        (["start", "estop", "clear"], "paused"),  # clear never resumes driving by itself
        (["start", "estop", "clear", "start"], "running"),
        (["clear"], "paused"),
    ],
)
def test_command_sequences(commands: list[str], mode: str) -> None:
    m = ModeMachine()
    for c in commands:
        m.command(c)
    assert m.mode == mode


def test_fault_latches_until_clear_and_estop_wins() -> None:
    m = ModeMachine(autostart=True)
    m.fault("odometry stale")
    assert m.mode == "fault" and not m.drives and m.fault_reason == "odometry stale"
    assert not m.command("start") and m.refused == {"start": 1}
    assert m.command("clear") and m.mode == "paused" and m.fault_reason == ""
    m.command("estop")
    m.fault("overrun")
    assert m.mode == "estop"


def test_guard_inhibit_turns_drive_into_stop() -> None:
    base = RecordingBase()
    guard = MotorGuard(base)
    guard.open()
    guard.drive(0.3, 0.1)
    guard.inhibit()
    guard.drive(0.3, 0.1)
    assert base.calls == [("drive", 0.3, 0.1), ("stop", 0.0, 0.0), ("stop", 0.0, 0.0)]
    assert guard.last_command == (0.0, 0.0) and guard.inhibited
    guard.release()
    guard.drive(0.2, 0.0)
    assert base.calls[-1] == ("drive", 0.2, 0.0)


def test_guard_passes_odometry_through_with_its_stamp() -> None:
    # the age is judged in one place, Robot._read: the guard must not hide an old stamp
    base = RecordingBase()
    base.stamp_s = 9.6
    odo = MotorGuard(base).read()
    assert (odo.stamp_s, odo.x_m) == (9.6, 1.0)


def test_guard_stop_never_raises_when_the_link_is_gone() -> None:
    class GoneBase(RecordingBase):
        def stop(self) -> None:
            raise DriverLinkLost("ARCOS link 'socket://127.0.0.1:1' is down")

    guard = MotorGuard(GoneBase())
    guard.inhibit()  # the fault path: latches and stops, and must not raise
    guard.stop()
    assert guard.inhibited and guard.stop_failures == 2 and guard.stops == 0


def test_guard_serialises_threads() -> None:
    """A stop from another thread cannot interleave inside a drive call."""
    inside = threading.Event()
    release = threading.Event()

    class SlowBase(RecordingBase):
        def drive(self, v_m_s: float, omega_rad_s: float) -> None:
            inside.set()
            release.wait(5.0)
            super().drive(v_m_s, omega_rad_s)

    base = SlowBase()
    guard = MotorGuard(base)
    t = threading.Thread(target=guard.drive, args=(0.4, 0.0))
    t.start()
    assert inside.wait(5.0)
    stopper = threading.Thread(target=guard.inhibit)
    stopper.start()
    release.set()
    t.join(5.0)
    stopper.join(5.0)
    # the stop came after the drive it waited for: the last word is stop
    assert [c[0] for c in base.calls] == ["drive", "stop"]
