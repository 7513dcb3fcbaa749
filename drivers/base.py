"""Driver interfaces, typed errors and the value types drivers return (docs/architecture.md).

Constructors take keyword-only settings and do no I/O; ``open()`` does the I/O; ``close()`` is
idempotent (a base stops its motors first); every driver is a context manager.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self


class DriverError(Exception):
    """Any failure of a driver."""


class DriverTimeout(DriverError, TimeoutError):
    """The device did not answer in time, or its newest data is older than allowed."""


class DriverUnavailable(DriverError, ConnectionError):
    """The device, its link or a native library it needs is not there."""


class DriverLinkLost(DriverError, ConnectionError):
    """An open link went away (cable pulled, emulator killed, socket closed)."""


@dataclass(frozen=True, slots=True)
class Odometry:
    """The base's pose and motion, SI units, in the base's odometry frame."""

    stamp_s: float  # monotonic seconds at which the data arrived
    x_m: float
    y_m: float
    heading_rad: float
    v_m_s: float = 0.0
    omega_rad_s: float = 0.0
    battery_v: float = math.nan
    stall: bool = False
    motors_enabled: bool = True
    bumpers: int = 0
    extra: dict[str, object] = field(default_factory=dict, compare=False)


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi]: the one convention of headings and angle
    differences in drivers, runtime and tools. (The pure core keeps its own copy,
    ``coverage.steering.wrap_angle``, since it imports nothing else; a test holds them equal.)"""
    w = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def world_pose(origin: tuple[float, float, float], odo: Odometry) -> tuple[float, float, float]:
    """The odometry pose composed with ``origin``, the world pose of the odometry frame's origin
    (a robot's ``odom_origin``); heading wrapped to (-pi, pi]."""
    ox, oy, opsi = origin
    c, s = math.cos(opsi), math.sin(opsi)
    psi = opsi + odo.heading_rad
    return (
        ox + c * odo.x_m - s * odo.y_m,
        oy + s * odo.x_m + c * odo.y_m,
        wrap_angle(psi),
    )


@dataclass(frozen=True, slots=True)
class LightReading:
    """One light measurement."""

    stamp_s: float  # monotonic seconds
    lux: float


class Driver(abc.ABC):
    """Life cycle shared by all drivers: construct (no I/O), ``open``, ``close``, ``with``."""

    _is_open: bool = False

    @property
    def is_open(self) -> bool:
        return self._is_open

    @abc.abstractmethod
    def open(self) -> None:
        """Do the I/O that makes the device usable."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device; safe to call more than once."""

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class BaseDriver(Driver):
    """A mobile base driven by forward speed and turn rate (unicycle commands)."""

    #: the base's speed limits, known after ``open()``
    v_max_m_s: float = 0.4
    omega_max_rad_s: float = 1.5

    @abc.abstractmethod
    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        """Command forward speed and turn rate; the driver clamps to the base's limits."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop both wheels now."""

    @abc.abstractmethod
    def read(self) -> Odometry:
        """The newest odometry, with the stamp of its arrival; the caller judges its age (the
        daemon in one place, ``daemon.odom_max_age_s``). DriverTimeout when there is none yet."""


class LightSensor(Driver):
    """A scalar light sensor."""

    @abc.abstractmethod
    def read(self) -> LightReading:
        """The newest reading; raises DriverTimeout when it is stale."""
