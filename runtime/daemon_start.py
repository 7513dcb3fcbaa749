"""The daemon's start-up checks, before the bus opens: the time zero, the motor interlock and
supervisor around the base, and the wait for the base's first odometry (docs/operations.md).

A failure here is exit 3 (hardware unavailable) with a line naming the port; nothing has been
published yet.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from adacov.drivers.base import DriverTimeout

if TYPE_CHECKING:
    from adacov.drivers.base import BaseDriver
    from adacov.runtime.daemon_config import DaemonConfig, DaemonOptions
    from adacov.runtime.modes import MotorGuard
    from adacov.runtime.supervisor import Supervisor

FIRST_ODOM_POLL_S = 0.02  # how often the start-up wait asks the base (a SIP period is 0.1 s)


def monotonic_epoch(epoch_unix: float | None) -> float:
    """A wall-clock time zero converted once to the monotonic clock the drivers run on."""
    now_mono = time.monotonic()
    return now_mono if epoch_unix is None else now_mono - (time.time() - epoch_unix)


def base_name(cfg: DaemonConfig) -> str:
    """The base as an operator knows it: its port when it has one."""
    port = cfg.base_kwargs.get("port")
    name = cfg.base_cls.__name__
    return f"{name} on port {port}" if port else name


def supervise(base: BaseDriver, options: DaemonOptions) -> tuple[MotorGuard, Supervisor]:
    """The motor interlock around ``base`` (with its shortfall monitor, ``daemon.shortfall_*``)
    and the Supervisor deciding over it."""
    from adacov.runtime.modes import MotorGuard
    from adacov.runtime.shortfall import ShortfallMonitor
    from adacov.runtime.supervisor import Supervisor

    shortfall = ShortfallMonitor(
        ratio=options.shortfall_ratio,
        floor_ratio=options.shortfall_floor_ratio,
        after_s=options.shortfall_after_s,
    )
    guard = MotorGuard(base, shortfall=shortfall)
    return guard, Supervisor(guard, options)


def wait_first_odometry(
    guard: MotorGuard,
    cfg: DaemonConfig,
    *,
    clock: Callable[[], float],
    sleep: Callable[[float], object],
    stop_requested: threading.Event,
) -> None:
    """Poll until the base delivers odometry; DriverTimeout naming the port after
    ``daemon.first_odom_timeout_s`` (the first tick must not run before the first SIP)."""
    limit = cfg.options.first_odom_timeout_s
    deadline = clock() + limit
    while not stop_requested.is_set():
        try:
            guard.read()
            return
        except DriverTimeout as exc:
            if clock() >= deadline:
                raise DriverTimeout(
                    f"no odometry from {base_name(cfg)} within {limit:g} s ({exc})"
                ) from exc
        sleep(FIRST_ODOM_POLL_S)
