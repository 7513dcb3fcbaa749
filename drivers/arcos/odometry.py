"""Wrap-safe ARCOS odometry: raw SIP counters in, metres and radians out (docs/arcos.md §10.2).

XPOS/YPOS are 15-bit counters (32.768 m at DistConv 1.0) and THPOS is 4096 per turn; the pose
integrated here from their wrapped differences is unbounded in x and y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from adacov.drivers.arcos.protocol import ConvFactors, Sip
from adacov.drivers.base import Odometry, wrap_angle

_XY_MOD = 0x8000  # only the low 15 bits of XPOS/YPOS are valid
_XY_HALF = 0x4000
_TH_MOD = 4096
_TH_HALF = 2048


def wrap_delta_xy(new: int, last: int) -> int:
    """Step of a 15-bit position counter, correct for any true step under 16 384 units."""
    return ((new - last + _XY_HALF) % _XY_MOD) - _XY_HALF


def wrap_delta_th(new: int, last: int) -> int:
    """Step of the heading counter (4096 units per turn), taking the shorter way round."""
    return ((new - last + _TH_HALF) % _TH_MOD) - _TH_HALF


@dataclass(frozen=True, slots=True)
class Pose:
    """Integrated odometry in the robot's odometry frame, SI units."""

    x_m: float
    y_m: float
    heading_rad: float
    v_m_s: float
    omega_rad_s: float


def compose(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Pose ``b`` given in the frame whose pose is ``a``: a ∘ b (heading wrapped)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2])


def inverse(a: tuple[float, float, float]) -> tuple[float, float, float]:
    """The pose ``a⁻¹`` with a ∘ a⁻¹ = identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return -c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle(-a[2])


class WrapSafeOdometry:
    """Integrates SIP counters (§10.2) with the conversion factors of the reported subclass.

    The pose is reported in the *driver's* frame: the first SIP ever reads (0, 0, 0), whatever the
    server's counters say, so a server that keeps its pose across sessions and one that resets it
    at OPEN look the same, and ``odom_origin`` is where the robot stood when the driver opened.
    ``rebase()`` (a reconnect: the counters may have been reset, or kept) makes the next SIP a new
    baseline that continues the reported pose. Within a session x and y accumulate wrapped
    deltas, so the pose is unbounded.
    """

    def __init__(self, factors: ConvFactors) -> None:
        self.factors = factors
        self._last: tuple[int, int, int] | None = None
        # the session's server pose (unwrapped x, y) and the server frame in the driver frame
        self._server = (0.0, 0.0, 0.0)
        self._frame = (0.0, 0.0, 0.0)
        self.x_m = 0.0
        self.y_m = 0.0
        self.heading_rad = 0.0
        self.v_m_s = 0.0
        self.omega_rad_s = 0.0

    def rebase(self) -> None:
        self._last = None

    def update(self, sip: Sip) -> Pose:
        f = self.factors
        x, y, th = sip.x & 0x7FFF, sip.y & 0x7FFF, sip.th
        m_per_unit = f.dist_mm / 1000.0
        heading = wrap_angle(wrap_delta_th(th, 0) * f.angle_rad)
        if self._last is None:  # a session's first SIP: signed counters, frame kept continuous
            self._server = (wrap_delta_xy(x, 0) * m_per_unit, wrap_delta_xy(y, 0) * m_per_unit,
                            heading)  # fmt: skip
            here = (self.x_m, self.y_m, self.heading_rad)
            self._frame = compose(here, inverse(self._server))
        else:
            lx, ly, _ = self._last
            sx, sy, _ = self._server
            self._server = (sx + wrap_delta_xy(x, lx) * m_per_unit,
                            sy + wrap_delta_xy(y, ly) * m_per_unit, heading)  # fmt: skip
        self._last = (x, y, th)
        self.x_m, self.y_m, self.heading_rad = compose(self._frame, self._server)
        left = sip.lvel * f.vel_mm_s
        right = sip.rvel * f.vel_mm_s
        self.v_m_s = (left + right) / 2000.0
        if sip.rotvel is not None:
            self.omega_rad_s = math.radians(sip.rotvel / 10.0)
        else:
            self.omega_rad_s = (right - left) / 2.0 * f.diff
        return Pose(self.x_m, self.y_m, self.heading_rad, self.v_m_s, self.omega_rad_s)


def odometry_from_sip(
    stamp_s: float, sip: Sip, pose: Pose, factors: ConvFactors, sonar_mm: dict[int, float]
) -> Odometry:
    """The driver-level snapshot; ``sonar_mm`` (updated in place) keeps ranges of earlier SIPs."""
    sonar_mm.update((num, r * factors.range_mm) for num, r in sip.sonar)
    battery = sip.battery_x10 if sip.battery_x10 is not None else sip.battery
    return Odometry(
        stamp_s=stamp_s,
        x_m=pose.x_m,
        y_m=pose.y_m,
        heading_rad=pose.heading_rad,
        v_m_s=pose.v_m_s,
        omega_rad_s=pose.omega_rad_s,
        battery_v=battery / 10.0,  # §10.1 item 7: real volts from BATTERYX10 when present
        stall=sip.left_stall or sip.right_stall,
        motors_enabled=sip.motors_enabled,
        bumpers=sip.stall_bumpers & 0xFEFE,  # the bump-switch bits, without the stall bits
        extra={"sonar_mm": sonar_mm, "sip_type": sip.type, "flags": sip.flags},
    )
