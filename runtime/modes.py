"""The daemon's operating modes and the motor interlock every drive command passes through.

Modes (docs/safety.md): ``paused`` (the start-up mode unless autostart), ``running``, ``stopped``,
``estop`` (latched until ``clear``) and ``fault`` (latched until ``clear``). Only ``running``
drives the base, and only while the interlock is released.
"""

from __future__ import annotations

import logging
import threading

from adacov.drivers.base import BaseDriver, DriverError, Odometry
from adacov.runtime.shortfall import ShortfallMonitor

log = logging.getLogger("adacov.daemon")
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
    turns every ``drive`` into ``stop`` while ``inhibited``, and compares commanded with achieved
    velocities (``shortfall``): its speed limits are the base's, lowered to what it achieves.

    ``stop()`` never raises: with the link gone there is nothing to send to, and the firmware
    watchdog stops the robot; failures are counted in ``stop_failures``. Odometry age is not
    judged here but in ``Robot`` (one place, ``daemon.odom_max_age_s``).
    """

    def __init__(self, base: BaseDriver, *, shortfall: ShortfallMonitor | None = None) -> None:
        self.base = base
        self.shortfall = shortfall or ShortfallMonitor(ratio=0.8, floor_ratio=0.25, after_s=2.0)
        self._lock = threading.RLock()
        self._inhibited = threading.Event()
        self.stops = 0
        self.stop_failures = 0
        self._reported: set[str] = set()
        self.last_command: tuple[float, float] = (0.0, 0.0)

    @property
    def v_max_m_s(self) -> float:  # type: ignore[override]
        return min(self.base.v_max_m_s, self.shortfall.limit(0))

    @property
    def omega_max_rad_s(self) -> float:  # type: ignore[override]
        return min(self.base.omega_max_rad_s, self.shortfall.limit(1))

    @property
    def achieved_limits(self) -> tuple[float, float] | None:
        """The limits in force once a shortfall was found (None before)."""
        return (self.v_max_m_s, self.omega_max_rad_s) if self.shortfall.detected else None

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
        self.last_command = (0.0, 0.0)
        try:
            self.base.stop()
        except DriverError as exc:  # link gone: the firmware watchdog is the backstop
            self.stop_failures += 1
            log.debug("stop not sent: %s", exc)
        else:
            self.stops += 1

    def read(self) -> Odometry:
        with self._lock:
            odo = self.base.read()
            command = self.last_command
        axis = self.shortfall.observe(command, odo)
        if axis is not None:
            self._report_shortfall(axis, command)
        return odo

    def _report_shortfall(self, axis: str, command: tuple[float, float]) -> None:
        # a warning the first time per axis; a further lowering is only information
        level = logging.INFO if axis in self._reported else logging.WARNING
        self._reported.add(axis)
        log.log(
            level,
            "base falls short on %s (commanded %.2f, %.2f): steering limits now "
            "v %.2f m/s, omega %.2f rad/s",
            axis, *command, self.v_max_m_s, self.omega_max_rad_s,
        )  # fmt: skip
