"""Commanded vs achieved velocity: a base that turns slower than it says gets the achieved limit,
ramps and stalls do not, and the Robot saturates v and omega together to the base's limits."""

from __future__ import annotations

import math

import pytest
from helpers.fakes import RecordingBase

from adacov.drivers.base import Odometry
from adacov.drivers.loopback import LoopbackBase
from adacov.runtime.modes import MotorGuard
from adacov.runtime.shortfall import ShortfallMonitor


class CappedBase(RecordingBase):
    """Reports CONFIG-like limits (0.75 m/s, 1.74 rad/s) but turns at most ``omega_cap``."""

    v_max_m_s = 0.75
    omega_max_rad_s = 1.74

    def __init__(self, omega_cap: float, stall: bool = False) -> None:
        super().__init__()
        self.omega_cap, self.stall_flag = omega_cap, stall
        self.cmd = (0.0, 0.0)

    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        super().drive(v_m_s, omega_rad_s)
        self.cmd = (v_m_s, omega_rad_s)

    def read(self) -> Odometry:
        v, w = self.cmd
        w = math.copysign(min(abs(w), self.omega_cap), w)
        if self.stall_flag:
            v = w = 0.0
        return Odometry(self.stamp_s, 0.0, 0.0, 0.0, v_m_s=v, omega_rad_s=w, stall=self.stall_flag)


def monitor() -> ShortfallMonitor:
    return ShortfallMonitor(ratio=0.8, floor_ratio=0.25, after_s=2.0)


def run(guard: MotorGuard, base: RecordingBase, cmd: tuple[float, float], seconds: float) -> None:
    for k in range(round(seconds * 10)):
        base.stamp_s = k / 10
        guard.drive(*cmd)
        guard.read()


def test_a_base_turning_slower_than_its_config_gets_the_achieved_limit() -> None:
    base = CappedBase(omega_cap=0.75)
    guard = MotorGuard(base, shortfall=monitor())
    run(guard, base, (0.1, -1.5), 1.9)
    assert guard.achieved_limits is None and guard.omega_max_rad_s == 1.74  # not yet 2 s
    run(guard, base, (0.1, -1.5), 2.2)
    assert guard.omega_max_rad_s == pytest.approx(0.75) and guard.v_max_m_s == 0.75
    assert guard.achieved_limits == pytest.approx((0.75, 0.75))
    run(guard, base, (0.1, 0.75), 3.0)  # commands within what it achieves: nothing new
    assert guard.shortfall.detected == ["omega_rad_s"]


def test_a_stalled_base_is_not_a_lower_limit() -> None:
    base = CappedBase(omega_cap=10.0, stall=True)
    guard = MotorGuard(base, shortfall=monitor())
    run(guard, base, (0.3, 0.0), 5.0)
    assert guard.achieved_limits is None


@pytest.mark.parametrize("fraction, short", [(0.79, True), (0.81, False), (0.24, False)])
def test_the_ratio_and_the_floor(fraction: float, short: bool) -> None:
    m = monitor()
    for k in range(25):
        odo = Odometry(k / 10, 0.0, 0.0, 0.0, v_m_s=0.4 * fraction)
        m.observe((0.4, 0.0), odo)
    assert (m.limit(0) == pytest.approx(0.4 * fraction)) if short else m.limit(0) == math.inf


def test_accelerating_from_rest_is_not_a_shortfall() -> None:
    # P3-AT-like ramp, 0.3 m/s^2: 1.3 s below 0.4 m/s, of which < 1 s between 25 % and 80 %
    t = [0.0]
    base = LoopbackBase(clock=lambda: t[0], v_max_m_s=0.75, accel_m_s2=0.3)
    base.open()
    guard = MotorGuard(base, shortfall=monitor())
    for k in range(60):
        t[0] = k / 10
        guard.drive(0.4, 0.0)
        guard.read()
    assert guard.achieved_limits is None and guard.v_max_m_s == 0.75
