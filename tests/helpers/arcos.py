"""Helpers of the ARCOS client tests (integration and hardware): the target a test drives,
polling with a deadline, fresh odometry and the acceleration-ramp oracle of docs/arcos.md §9."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from adacov.drivers.arcos.client import ArcosBase
from adacov.drivers.arcos.emulator import PtyServer, TcpServer
from adacov.drivers.base import DriverLinkLost, DriverTimeout, Odometry

# docs/arcos.md §9: AMRISim's p3at-sh model (so the emulator) accelerates at 0.3 m/s², 100 deg/s²
ACCEL_M_S2 = 0.3
ALPHA_RAD_S2 = math.radians(100.0)


@dataclass
class Target:
    url: str
    server: PtyServer | TcpServer | None  # None: a real robot


def wait_for(predicate: Callable[[], object], timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def fresh_read(base: ArcosBase, timeout_s: float = 2.0) -> Odometry:
    """The next odometry newer than now (polls with a deadline)."""
    t0 = base._clock()
    box: list[Odometry] = []

    def got() -> bool:
        try:
            odo = base.read()
        except (DriverTimeout, DriverLinkLost):
            return False
        if odo.stamp_s > t0:
            box.append(odo)
        return bool(box)

    wait_for(got, timeout_s, "a fresh SIP")
    return box[0]


def drive_for(base: ArcosBase, v: float, w: float, seconds: float) -> tuple[float, Odometry]:
    """Run a 10 Hz loop of drive + read; returns the time of the first command and the last read."""
    t_cmd = base._clock()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        base.drive(v, w)
        time.sleep(0.1)
    return t_cmd, fresh_read(base)


def ramp_distance(v: float, accel: float, t: float) -> float:
    """Distance after t seconds ramping from rest to v at a constant acceleration, then cruising."""
    t_ramp = v / accel
    return 0.5 * accel * t * t if t < t_ramp else v * (t - t_ramp / 2.0)
