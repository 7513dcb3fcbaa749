"""Loopback drivers: a unicycle base and a light sensor on an injected clock (docs/architecture.md).

The base has P3-AT-like speed and acceleration limits and optional velocity noise and odometry
heading drift; the sensor samples a density field, handed in as a callable (x, y, t), at the base's
true pose. ``freeze()`` makes either one go quiet so that stale-data handling can be tested.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable

from adacov.drivers.base import (
    BaseDriver,
    DriverError,
    LightReading,
    LightSensor,
    Odometry,
    wrap_angle,
)

Clock = Callable[[], float]
#: longest integration step while a speed is still ramping (the arc is exact once it is not)
_RAMP_STEP_S = 0.02


def _approach(
    value: float, target: float, up: float, down: float, dt: float
) -> tuple[float, float]:
    """Ramp ``value`` toward ``target`` for dt (rate ``up`` speeding up, ``down`` slowing down).

    Returns (new value, mean value over the interval): the mean is what moves the robot.
    """
    rate = up if abs(target) > abs(value) and target * value >= 0 else down
    gap = target - value
    t_reach = abs(gap) / rate
    if t_reach >= dt:
        new = value + math.copysign(rate * dt, gap)
        return new, 0.5 * (value + new)
    mean = (0.5 * (value + target) * t_reach + target * (dt - t_reach)) / dt
    return target, mean


def _arc(
    x: float, y: float, psi: float, v: float, w: float, dt: float
) -> tuple[float, float, float]:
    """Exact unicycle motion at constant (v, w) for dt seconds."""
    if abs(w) < 1e-9:
        return x + v * dt * math.cos(psi), y + v * dt * math.sin(psi), psi
    psi2 = psi + w * dt
    r = v / w
    return x + r * (math.sin(psi2) - math.sin(psi)), y - r * (math.cos(psi2) - math.cos(psi)), psi2


class LoopbackBase(BaseDriver):
    """Unicycle kinematics with speed and acceleration limits; odometry in the world frame.

    The true pose moves with the ramped commanded speeds plus Gaussian noise (``noise_v_m_s``
    and ``noise_omega_rad_s``, standard deviations per step); odometry integrates the noiseless
    speeds and its heading drifts by ``drift_rad_m`` per metre travelled (a slipping skid-steer).
    """

    INJECTED = ("clock",)

    def __init__(
        self,
        *,
        clock: Clock = time.monotonic,
        start_pose: tuple[float, float, float] | list[float] = (0.0, 0.0, 0.0),
        v_max_m_s: float = 0.75,
        omega_max_rad_s: float = 1.74,
        accel_m_s2: float = 0.3,
        decel_m_s2: float = 0.6,
        alpha_rad_s2: float = 1.74,
        noise_v_m_s: float = 0.0,
        noise_omega_rad_s: float = 0.0,
        drift_rad_m: float = 0.0,
        seed: int = 0,
        battery_v: float = 13.0,
    ) -> None:
        if len(start_pose) != 3:
            raise ValueError("start_pose must be (x_m, y_m, heading_rad)")
        for name, value in (
            ("v_max_m_s", v_max_m_s),
            ("omega_max_rad_s", omega_max_rad_s),
            ("accel_m_s2", accel_m_s2),
            ("decel_m_s2", decel_m_s2),
            ("alpha_rad_s2", alpha_rad_s2),
        ):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.clock = clock
        self.v_max_m_s = float(v_max_m_s)
        self.omega_max_rad_s = float(omega_max_rad_s)
        self.accel_m_s2, self.decel_m_s2 = float(accel_m_s2), float(decel_m_s2)
        self.alpha_rad_s2 = float(alpha_rad_s2)
        self.noise_v_m_s, self.noise_omega_rad_s = float(noise_v_m_s), float(noise_omega_rad_s)
        self.drift_rad_m = float(drift_rad_m)
        self.battery_v = float(battery_v)
        self._rng = random.Random(seed)
        x, y, psi = (float(c) for c in start_pose)
        self._true: tuple[float, float, float] = (x, y, psi)
        self._odom = (x, y, psi)
        self._v = self._w = 0.0
        self._v_cmd = self._w_cmd = 0.0
        self._t: float | None = None
        self._stamp = 0.0
        self.frozen = False
        self.distance_m = 0.0

    def open(self) -> None:
        self._t = self._stamp = self.clock()
        self._is_open = True

    def close(self) -> None:
        if self._is_open:
            self.stop()
            self._is_open = False

    @property
    def true_pose(self) -> tuple[float, float, float]:
        """Where the robot really is (world frame), heading wrapped to (-pi, pi]."""
        x, y, psi = self._true
        return x, y, wrap_angle(psi)

    @property
    def command(self) -> tuple[float, float]:
        """The last commanded (v_m_s, omega_rad_s) after clamping."""
        return self._v_cmd, self._w_cmd

    def freeze(self, frozen: bool = True) -> None:
        """Stop producing odometry (a silent link): ``read()`` keeps returning the last stamp."""
        self.step()
        self.frozen = frozen

    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        if not self._is_open:
            raise DriverError("loopback base is not open")
        if not (math.isfinite(v_m_s) and math.isfinite(omega_rad_s)):
            raise ValueError(f"non-finite command ({v_m_s}, {omega_rad_s})")
        self.step()
        self._v_cmd = max(-self.v_max_m_s, min(self.v_max_m_s, v_m_s))
        self._w_cmd = max(-self.omega_max_rad_s, min(self.omega_max_rad_s, omega_rad_s))

    def stop(self) -> None:
        self.step()
        self._v_cmd = self._w_cmd = 0.0

    def step(self) -> None:
        """Integrate the motion up to ``clock()``."""
        now = self.clock()
        if self._t is None or now <= self._t:  # not open yet, or no time has passed
            return
        dt, self._t = now - self._t, now
        ramping = self._v != self._v_cmd or self._w != self._w_cmd
        n = max(1, math.ceil(dt / _RAMP_STEP_S)) if ramping else 1
        h = dt / n
        quiet = not (self.noise_v_m_s or self.noise_omega_rad_s)  # noise is drawn per step
        for i in range(n):
            self._advance(h)
            if quiet and i + 1 < n and self._v == self._v_cmd and self._w == self._w_cmd:
                self._advance((n - 1 - i) * h)  # the command reached: the rest is one exact arc
                break

    def _advance(self, h: float) -> None:
        self._v, v = _approach(self._v, self._v_cmd, self.accel_m_s2, self.decel_m_s2, h)
        self._w, w = _approach(self._w, self._w_cmd, self.alpha_rad_s2, self.alpha_rad_s2, h)
        vt, wt = v, w
        if v or w:  # noise only while moving: a parked robot does not creep
            vt += self.noise_v_m_s * self._rng.gauss(0.0, 1.0) if self.noise_v_m_s else 0.0
            wt += (
                self.noise_omega_rad_s * self._rng.gauss(0.0, 1.0)
                if self.noise_omega_rad_s
                else 0.0
            )
        self._true = _arc(*self._true, vt, wt, h)
        if self.frozen:
            return
        self._odom = _arc(*self._odom, v, w + self.drift_rad_m * abs(v), h)
        self.distance_m += abs(v) * h
        self._stamp = self._t if self._t is not None else self._stamp

    def read(self) -> Odometry:
        if not self._is_open:
            raise DriverError("loopback base is not open")
        self.step()
        stamp = self._stamp
        x, y, psi = self._odom
        return Odometry(
            stamp_s=stamp,
            x_m=x,
            y_m=y,
            heading_rad=wrap_angle(psi),
            v_m_s=self._v,
            omega_rad_s=self._w,
            battery_v=self.battery_v,
        )


class LoopbackLight(LightSensor):
    """Reads ``field(x, y, t)`` at the base's true pose: lux = (field + noise) * lux_per_unit.

    Gaussian noise per reading: ``noise_std`` in density units (absolute) and ``noise_std_rel``
    a fraction of the true value (as the field light's option); a reading is never negative.
    """

    INJECTED = ("clock", "base", "field")

    def __init__(
        self,
        *,
        clock: Clock = time.monotonic,
        base: LoopbackBase,
        field: Callable[[float, float, float], float],
        noise_std: float = 0.0,
        lux_per_unit: float = 1.0,
        seed: int = 0,
        noise_std_rel: float = 0.0,
    ) -> None:
        if noise_std < 0 or noise_std_rel < 0 or not lux_per_unit > 0:
            raise ValueError("noise_std and noise_std_rel must be >= 0 and lux_per_unit > 0")
        if not isinstance(base, LoopbackBase):
            raise TypeError(
                "the loopback light reads the loopback base's true pose, and this base is "
                f"{type(base).__name__}: over any other base use light: {{driver: field}}"
            )
        self.clock = clock
        self.base = base
        self.field = field
        self.noise_std = float(noise_std)
        self.noise_std_rel = float(noise_std_rel)
        self.lux_per_unit = float(lux_per_unit)
        self._rng = random.Random(seed)
        self.frozen = False
        self._last: LightReading | None = None

    def open(self) -> None:
        self._is_open = True

    def close(self) -> None:
        self._is_open = False

    def freeze(self, frozen: bool = True) -> None:
        """Keep returning the last reading with its old stamp (a sensor that stopped updating)."""
        self.frozen = frozen

    def read(self) -> LightReading:
        if not self._is_open:
            raise DriverError("loopback light sensor is not open")
        if self.frozen and self._last is not None:
            return self._last
        now = self.clock()
        self.base.step()
        x, y, _ = self.base.true_pose
        value = self.field(x, y, now)
        if self.noise_std_rel:
            value += abs(value) * self.noise_std_rel * self._rng.gauss(0.0, 1.0)
        if self.noise_std:
            value += self.noise_std * self._rng.gauss(0.0, 1.0)
        self._last = LightReading(stamp_s=now, lux=max(value, 0.0) * self.lux_per_unit)
        return self._last
