"""Commanded against achieved velocity: a base that keeps falling short of its commands gets the
limits it achieves. One axis at a time (forward speed, turn rate), on the odometry's own stamps.

A command counts as *short* when the velocity measured along it lies in
[``floor_ratio`` * |command|, ``ratio`` * |command|): below the floor the base is blocked or
stalled (a safety matter, not a limit), above ``ratio`` it is only ramping or noisy. Short for
``after_s`` without a break: the axis's limit becomes the highest velocity achieved meanwhile.
Limits only ever go down, so a base that turns slower than its CONFIG says is steered within
what it really does from then on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from adacov.drivers.base import Odometry

AXES = ("v_m_s", "omega_rad_s")


@dataclass
class _Axis:
    since_s: float | None = None  # start of the current short run (odometry stamp)
    peak: float = 0.0  # highest velocity achieved along the command during the run
    limit: float = math.inf  # the achieved limit, once a run lasted after_s


class ShortfallMonitor:
    """``observe(command, odometry)`` per read; ``achieved`` is None until a shortfall is found."""

    def __init__(self, *, ratio: float, floor_ratio: float, after_s: float) -> None:
        if not 0.0 < floor_ratio < ratio <= 1.0 or not after_s > 0:
            raise ValueError("need 0 < floor_ratio < ratio <= 1 and after_s > 0")
        self.ratio, self.floor_ratio, self.after_s = ratio, floor_ratio, after_s
        self._axes = (_Axis(), _Axis())
        self.detected: list[str] = []  # axes found short, in order

    def observe(self, command: tuple[float, float], odo: Odometry) -> str | None:
        """Compare the command in force with this odometry; the axis newly limited, if any."""
        measured = (odo.v_m_s, odo.omega_rad_s)
        for name, axis, c, m in zip(AXES, self._axes, command, measured, strict=True):
            if self._update(axis, c, m, odo.stamp_s, odo.stall):
                if name not in self.detected:
                    self.detected.append(name)
                return name
        return None

    def _update(self, axis: _Axis, c: float, m: float, stamp_s: float, stall: bool) -> bool:
        along = math.copysign(1.0, c) * m  # the velocity in the commanded direction
        short = c != 0.0 and not stall and self.floor_ratio * abs(c) <= along < self.ratio * abs(c)
        if not short:
            axis.since_s, axis.peak = None, 0.0
            return False
        if axis.since_s is None:
            axis.since_s = stamp_s
        axis.peak = max(axis.peak, along)
        if stamp_s - axis.since_s < self.after_s or axis.peak >= axis.limit:
            return False
        axis.limit, axis.since_s, axis.peak = axis.peak, None, 0.0
        return True

    def limit(self, axis: int) -> float:
        """The achieved limit of axis 0 (v) or 1 (omega); infinity while none was found."""
        return self._axes[axis].limit
