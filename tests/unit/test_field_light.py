"""The ``field`` light: the density sampled at the base's odometry composed with odom_origin."""

from __future__ import annotations

import math
import statistics

import pytest

from adacov.drivers import resolve
from adacov.drivers.base import BaseDriver, DriverError, DriverTimeout, Odometry
from adacov.drivers.field import FieldLight
from adacov.drivers.loopback import LoopbackBase


class PoseBase(BaseDriver):
    """A base that reports a set odometry pose (its own frame) and can go stale."""

    def __init__(self, x: float, y: float, psi: float, stamp_s: float = 3.0) -> None:
        self.odo = Odometry(stamp_s=stamp_s, x_m=x, y_m=y, heading_rad=psi)
        self.stale = False

    def open(self) -> None:
        self._is_open = True

    def close(self) -> None:
        self._is_open = False

    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        raise AssertionError("a light sensor never drives")

    def stop(self) -> None:
        raise AssertionError("a light sensor never stops the base")

    def read(self) -> Odometry:
        if self.stale:
            raise DriverTimeout("no odometry")
        return self.odo


def plane(x: float, y: float, t: float) -> float:
    return 1.0 + x + 2.0 * y + 0.5 * t


def test_registered_as_a_light_driver() -> None:
    assert resolve("light", "field") is FieldLight


def test_samples_the_field_at_the_world_pose_of_the_odometry() -> None:
    # odometry frame at (1, 2) turned by +90 deg: 1 m forward in odometry is +y in the world
    base = PoseBase(1.0, 0.5, 0.0, stamp_s=4.0)
    light = FieldLight(base=base, field=plane, odom_origin=(1.0, 2.0, math.pi / 2), lux_per_unit=10)
    with light:
        r = light.read()
    x, y = 1.0 - 0.5, 2.0 + 1.0  # by hand: R(90 deg) (1, 0.5) = (-0.5, 1)
    assert r.stamp_s == 4.0
    assert r.lux == pytest.approx(10.0 * (1.0 + x + 2.0 * y + 0.5 * 4.0), rel=1e-12)


def test_over_a_loopback_base_it_follows_the_motion() -> None:
    t = [0.0]
    base = LoopbackBase(clock=lambda: t[0], start_pose=(0.0, 0.0, 0.0))
    light = FieldLight(base=base, field=lambda x, y, s: x, clock=lambda: t[0])
    with base, light:
        base.drive(0.2, 0.0)
        t[0] = 20.0  # ramped to 0.2 m/s in 2/3 s: 0.2 * 20 - 0.2 * (2/3) / 2
        assert light.read().lux == pytest.approx(4.0 - 0.2 / 3.0, rel=1e-9)


def test_noise_has_the_configured_relative_and_absolute_spread() -> None:
    base = PoseBase(0.0, 0.0, 0.0)
    const = FieldLight(base=base, field=lambda x, y, t: 100.0, noise_std_rel=0.05, seed=2)
    absolute = FieldLight(base=base, field=lambda x, y, t: 100.0, noise_std_lux=3.0, seed=3)
    with const, absolute:
        rel = [const.read().lux for _ in range(4000)]
        ab = [absolute.read().lux for _ in range(4000)]
    assert statistics.fmean(rel) == pytest.approx(100.0, abs=0.5)
    assert statistics.stdev(rel) == pytest.approx(5.0, rel=0.06)
    assert statistics.stdev(ab) == pytest.approx(3.0, rel=0.06)


def test_a_reading_is_never_negative() -> None:
    light = FieldLight(base=PoseBase(0, 0, 0), field=lambda x, y, t: 0.0, noise_std_lux=5.0)
    with light:
        assert min(light.read().lux for _ in range(200)) == 0.0


def test_stale_odometry_and_a_closed_sensor_raise_driver_errors() -> None:
    base = PoseBase(0, 0, 0)
    light = FieldLight(base=base, field=plane)
    with pytest.raises(DriverError, match="not open"):
        light.read()
    base.stale = True
    with light, pytest.raises(DriverTimeout):
        light.read()


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"base": None}, TypeError),
        ({"field": 3.0}, TypeError),
        ({"noise_std_rel": -0.1}, ValueError),
        ({"noise_std_lux": math.nan}, ValueError),
        ({"lux_per_unit": 0.0}, ValueError),
    ],
)
def test_bad_arguments_are_refused(kwargs: dict, error: type) -> None:
    args = {"base": PoseBase(0, 0, 0), "field": plane, **kwargs}
    with pytest.raises(error):
        FieldLight(**args)
