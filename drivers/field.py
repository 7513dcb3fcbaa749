"""The ``field`` light sensor: a simulated light over any base, sampled where the base says it is.

It reads the base's odometry, composes it with the robot's ``odom_origin`` (the world pose of
the odometry frame) and samples a density field there, handed in as a callable ``(x, y, t)``; so a
loopback, ARCOS-emulated or simulated base can run the coverage law against a known light.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence

from adacov.drivers.base import BaseDriver, DriverError, LightReading, LightSensor, world_pose

Field = Callable[[float, float, float], float]


class FieldLight(LightSensor):
    """lux = field(world pose of the base's odometry, odometry stamp) · lux_per_unit, plus noise.

    Noise is Gaussian per reading: ``noise_std_rel`` is a fraction of the reading, and
    ``noise_std_lux`` an absolute standard deviation in lux; a reading is never negative. The
    reading carries the odometry's stamp: it is the light where the robot was at that time.
    """

    INJECTED = ("clock", "base", "field", "odom_origin", "lux_per_unit")

    def __init__(
        self,
        *,
        base: BaseDriver,
        field: Field,
        clock: Callable[[], float] = time.monotonic,
        odom_origin: Sequence[float] = (0.0, 0.0, 0.0),
        lux_per_unit: float = 1.0,
        noise_std_rel: float = 0.0,
        noise_std_lux: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not isinstance(base, BaseDriver):
            raise TypeError(f"the field light needs a base driver, got {type(base).__name__}")
        if not callable(field):
            raise TypeError("the field light needs a density field callable (x, y, t)")
        if len(odom_origin) != 3:
            raise ValueError("odom_origin must be (x_m, y_m, heading_rad)")
        for name, value in (("noise_std_rel", noise_std_rel), ("noise_std_lux", noise_std_lux)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not lux_per_unit > 0:
            raise ValueError(f"lux_per_unit must be > 0, got {lux_per_unit}")
        self.base, self.field, self.clock = base, field, clock
        self.odom_origin = (float(odom_origin[0]), float(odom_origin[1]), float(odom_origin[2]))
        self.lux_per_unit = float(lux_per_unit)
        self.noise_std_rel, self.noise_std_lux = float(noise_std_rel), float(noise_std_lux)
        self._rng = random.Random(seed)

    def open(self) -> None:
        self._is_open = True  # the base is opened (and closed) by its owner

    def close(self) -> None:
        self._is_open = False

    def read(self) -> LightReading:
        """The field at the base's newest pose; the base's DriverTimeout (stale) passes through."""
        if not self._is_open:
            raise DriverError("field light sensor is not open")
        odo = self.base.read()
        x, y, _ = world_pose(self.odom_origin, odo)
        lux = self.field(x, y, odo.stamp_s) * self.lux_per_unit
        if self.noise_std_rel:
            lux += abs(lux) * self.noise_std_rel * self._rng.gauss(0.0, 1.0)
        if self.noise_std_lux:
            lux += self.noise_std_lux * self._rng.gauss(0.0, 1.0)
        return LightReading(stamp_s=odo.stamp_s, lux=max(lux, 0.0))
