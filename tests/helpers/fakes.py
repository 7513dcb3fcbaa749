"""A fake base that records every call: for the mode machine, the motor interlock and the loop."""

from __future__ import annotations

from adacov.drivers.base import BaseDriver, Odometry


class RecordingBase(BaseDriver):
    """Records ("drive", v, omega), ("stop", 0, 0) and ("close", 0, 0); odometry at ``stamp``."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, float, float]] = []
        self.stamp_s = 0.0

    def open(self) -> None:
        self._is_open = True

    def close(self) -> None:
        self.calls.append(("close", 0.0, 0.0))
        self._is_open = False

    def drive(self, v_m_s: float, omega_rad_s: float) -> None:
        self.calls.append(("drive", v_m_s, omega_rad_s))

    def stop(self) -> None:
        self.calls.append(("stop", 0.0, 0.0))

    def read(self) -> Odometry:
        return Odometry(stamp_s=self.stamp_s, x_m=1.0, y_m=2.0, heading_rad=0.0)
