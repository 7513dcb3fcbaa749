"""The daemon's operating modes and the motor interlock every drive command passes through.

Modes (docs/safety.md): ``paused`` (the start-up mode unless autostart), ``running``, ``stopped``,
``estop`` (latched until ``clear``) and ``fault`` (latched until ``clear``). Only ``running``
drives the base, and only while the interlock is released.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from adacov.drivers.base import BaseDriver, DriverTimeout, Odometry

MODES = ("paused", "running", "stopped", "estop", "fault")


class ModeMachine:
    """Operator commands and faults -> mode. Pure state, no I/O; the daemon applies the result."""

    def __init__(self, autostart: bool = False) -> None:
        self.mode = "running" if autostart else "paused"
        self.fault_reason = ""
        self.refused: dict[str, int] = {}

    @property
    def drives(self) -> bool:
        return self.mode == "running"

    def command(self, name: str) -> bool:
        """Apply an operator command; False (and counted) when the mode does not allow it."""
        target = {
            "start": "running" if self.mode in ("paused", "stopped", "running") else None,
            "pause": "paused" if self.mode in ("running", "paused") else None,
            "stop": "stopped" if self.mode in ("running", "paused", "stopped") else None,
            "estop": "estop",
            "clear": "paused" if self.mode in ("estop", "fault") else None,
        }.get(name)
        if target is None:
            self.refused[name] = self.refused.get(name, 0) + 1
            return False
        if name == "clear":
            self.fault_reason = ""
        self.mode = target
        return True

    def fault(self, reason: str) -> None:
        """Enter ``fault``; an estop stays an estop (both hold the motors, estop is stricter)."""
        if self.mode != "estop":
            self.mode = "fault"
        self.fault_reason = self.fault_reason or reason


class MotorGuard(BaseDriver):
    """Wraps the real base: serialises calls from the loop and the safety path under one lock,
    turns every ``drive`` into ``stop`` while ``inhibited``, and rejects stale odometry.

    ``inhibit()`` may be called from any thread (command callback, signal handler's thread): it
    stops the motors at once instead of waiting for the next tick.
    """

    def __init__(
        self,
        base: BaseDriver,
        *,
        odom_max_age_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.base = base
        self.odom_max_age_s = odom_max_age_s
        self.clock = clock
        self._lock = threading.RLock()
        self._inhibited = threading.Event()
        self.stops = 0
        self.last_command: tuple[float, float] = (0.0, 0.0)

    @property
    def v_max_m_s(self) -> float:  # type: ignore[override]
        return self.base.v_max_m_s

    @property
    def omega_max_rad_s(self) -> float:  # type: ignore[override]
        return self.base.omega_max_rad_s

    @property
    def inhibited(self) -> bool:
        return self._inhibited.is_set()

    def open(self) -> None:
        with self._lock:
            self.base.open()
            self._is_open = True

    def close(self) -> None:
        with self._lock:
            self.base.close()  # a base's close() stops its motors first
            self._is_open = False

    def latch(self) -> None:
        """Latch the interlock without touching the base: never blocks (signal handlers and
        zenoh callbacks use it; the caller arranges the stop)."""
        self._inhibited.set()

    def inhibit(self) -> None:
        """Latch the interlock and stop now; every later ``drive`` becomes ``stop``."""
        self._inhibited.set()
        self.stop()

    def release(self) -> None:
        self._inhibited.clear()

    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        with self._lock:
            if self._inhibited.is_set():
                self._stop_locked()
                return
            self.base.drive(v_m_s, omega_rad_s)
            self.last_command = (v_m_s, omega_rad_s)

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        self.base.stop()
        self.stops += 1
        self.last_command = (0.0, 0.0)

    def read(self) -> Odometry:
        with self._lock:
            odom = self.base.read()
        age = self.clock() - odom.stamp
        if age > self.odom_max_age_s:
            raise DriverTimeout(f"odometry is {age:.2f} s old (limit {self.odom_max_age_s} s)")
        return odom
