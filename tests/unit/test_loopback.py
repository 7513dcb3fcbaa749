"""Loopback base and light sensor on an injected clock, against closed-form kinematics."""

from __future__ import annotations

import math

import pytest

from adacov.drivers.base import DriverError
from adacov.drivers.loopback import LoopbackBase, LoopbackLight
from adacov.runtime.config import driver_spec


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def run(self, seconds: float, step: float = 0.1, base: LoopbackBase | None = None) -> None:
        for _ in range(round(seconds / step)):
            self.t += step
            if base is not None:
                base.read()


FAST = dict(accel_m_s2=1e6, decel_m_s2=1e6, alpha_rad_s2=1e6)


def test_full_circle_returns_to_start() -> None:
    clock = Clock()
    with LoopbackBase(clock=clock, start_pose=(1.0, 2.0, 0.5), **FAST) as base:
        base.drive(0.3, 0.6)
        clock.run(2 * math.pi / 0.6, step=2 * math.pi / 0.6 / 40, base=base)
        x, y, psi = base.true_pose
        assert (x, y) == pytest.approx((1.0, 2.0), abs=1e-6)
        # a quarter later the robot is one diameter from the start, across the circle's centre
        clock.run(math.pi / 0.6, step=math.pi / 0.6 / 20, base=base)
        odo = base.read()
        assert math.hypot(odo.x_m - 1.0, odo.y_m - 2.0) == pytest.approx(2 * 0.3 / 0.6, rel=1e-6)
        assert odo.v_m_s == pytest.approx(0.3) and odo.omega_rad_s == pytest.approx(0.6)


def test_acceleration_ramp_and_clamp() -> None:
    clock = Clock()
    with LoopbackBase(clock=clock, v_max_m_s=0.75, accel_m_s2=0.3, decel_m_s2=0.6) as base:
        base.drive(5.0, 0.0)
        assert base.command == (0.75, 0.0)
        clock.run(1.0, base=base)
        odo = base.read()
        assert odo.v_m_s == pytest.approx(0.3)
        assert odo.x_m == pytest.approx(0.5 * 0.3 * 1.0**2)  # x = a t^2 / 2
        base.stop()
        clock.run(0.3, base=base)
        assert base.read().v_m_s == pytest.approx(0.3 - 0.6 * 0.3)
        clock.run(1.0, base=base)
        assert base.read().v_m_s == 0.0


def test_a_ramp_then_cruise_within_one_tick_follows_the_closed_form() -> None:
    """accel 50 m/s^2 reaches 2 m/s in 0.04 s of a 0.1 s tick; the rest of the tick is one
    exact arc (a quiet base), so x = v^2 / 2a + v (dt - v / a), as with the 0.02 s steps."""
    clock = Clock()
    with LoopbackBase(clock=clock, v_max_m_s=2.0, accel_m_s2=50.0, decel_m_s2=50.0) as base:
        base.drive(2.0, 0.0)
        clock.run(0.1, base=base)
        odo = base.read()
        assert odo.v_m_s == 2.0
        assert odo.x_m == pytest.approx(2.0**2 / 100.0 + 2.0 * (0.1 - 0.04), rel=1e-12)
        assert base.true_pose[0] == pytest.approx(odo.x_m, rel=1e-12)
        assert base.distance_m == pytest.approx(odo.x_m, rel=1e-12)


def test_drift_separates_odometry_from_truth() -> None:
    clock = Clock()
    with LoopbackBase(clock=clock, drift_rad_m=0.1, **FAST) as base:
        base.drive(0.5, 0.0)
        clock.run(2.0, base=base)
        odo = base.read()
        assert base.true_pose[2] == pytest.approx(0.0)
        assert odo.heading_rad == pytest.approx(0.1 * 1.0, rel=1e-6)  # 1 m travelled
        assert base.distance_m == pytest.approx(1.0)


def test_noise_is_seeded() -> None:
    poses = []
    for _ in range(2):
        clock = Clock()
        with LoopbackBase(
            clock=clock, noise_v_m_s=0.05, noise_omega_rad_s=0.05, seed=3, **FAST
        ) as base:
            base.drive(0.3, 0.0)
            clock.run(2.0, base=base)
            poses.append(base.true_pose)
            odo = base.read()
    assert poses[0] == poses[1]
    assert poses[0] != pytest.approx((odo.x_m, odo.y_m, odo.heading_rad), abs=1e-9)


def test_frozen_base_goes_stale() -> None:
    clock = Clock()
    with LoopbackBase(clock=clock) as base:
        base.freeze()
        frozen_at = clock.t
        clock.run(0.6)
        assert base.read().stamp_s == pytest.approx(frozen_at)  # the age is the caller's to judge
        base.freeze(False)
        clock.run(0.1)
        assert base.read().stamp_s == pytest.approx(clock.t)


def test_closed_base_refuses_and_close_is_idempotent() -> None:
    base = LoopbackBase(clock=Clock())
    with pytest.raises(DriverError):
        base.drive(0.1, 0.0)
    base.open()
    base.drive(0.2, 0.1)
    base.close()
    base.close()
    assert base.command == (0.0, 0.0)


def test_light_samples_field_at_true_pose() -> None:
    clock = Clock()
    base = LoopbackBase(clock=clock, start_pose=(0.2, 0.3, 0.0), **FAST)

    def field(x: float, y: float, t: float) -> float:
        return 2.0 * x + 3.0 * y + t

    light = LoopbackLight(clock=clock, base=base, field=field, lux_per_unit=50.0)
    with base, light:
        base.drive(0.1, 0.0)
        clock.run(1.0, base=base)
        reading = light.read()
        x, y, _ = base.true_pose
        assert x == pytest.approx(0.3)
        assert reading.lux == pytest.approx(50.0 * (2 * x + 3 * y + 1.0))
        assert reading.stamp_s == clock.t
        light.freeze()
        clock.run(1.0)
        assert light.read().stamp_s == reading.stamp_s


def test_light_noise_and_config_injection() -> None:
    clock = Clock()
    base = LoopbackBase(clock=clock)
    light = LoopbackLight(clock=clock, base=base, field=lambda x, y, t: 1.0, noise_std=0.1, seed=1)
    with base, light:
        values = []
        for _ in range(400):
            clock.t += 0.1
            values.append(light.read().lux)
    mean = sum(values) / len(values)
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))
    assert mean == pytest.approx(1.0, abs=0.03) and std == pytest.approx(0.1, rel=0.2)
    cls, kwargs = driver_spec("light", {"driver": "loopback", "lux_per_unit": 2.0}, "light")
    assert cls is LoopbackLight and kwargs == {"lux_per_unit": 2.0}
    cls, _ = driver_spec("base", {"driver": "loopback", "v_max_m_s": 0.4}, "base")
    assert cls is LoopbackBase
