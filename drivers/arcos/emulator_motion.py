"""Kinematics of the emulated P3-AT: unicycle odometry, SETA/SETRA ramps and MOVE/HEAD goals.

SI units throughout (m, rad, s). Velocities ramp at a constant rate toward their targets, so one
step is integrated exactly; the heading uses the mid-step angle over sub-steps of at most 5 ms.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from adacov.drivers.base import wrap_angle

#: effective track width of a skid-steer P3-AT, 2 / DiffConvFactor (docs/arcos.md §9: 588 mm)
TRACK_M = 2.0 / 3.4
SUBSTEP_S = 0.005
MOVE_DONE_M = 0.001  # MOVE counts as reached within 1 mm
HEAD_DONE_RAD = math.radians(0.2)
_CRAWL_M_S = 0.005  # goals never creep slower than this, so they finish in finite time
_CRAWL_RAD_S = math.radians(0.5)
_SNAP = 1e-9


@dataclass
class MotionLimits:
    """Speed and acceleration limits: the ``top`` values are absolute, the rest are SETV etc.

    Defaults are P3-AT figures: 0.7 m/s and 140 deg/s top speeds (Pioneer 3-AT datasheet), and the
    accelerations of AMRISim's p3at-sh model (0.3 m/s² up, 0.6 m/s² down, 100 deg/s² ≈ 1.74
    rad/s², docs/arcos.md §9). The accel tops (1 m/s², 300 deg/s²) are the emulator's choice; ESTOP
    brakes at them.
    """

    v_top_m_s: float = 0.7
    omega_top_rad_s: float = math.radians(140.0)
    accel_top_m_s2: float = 1.0
    alpha_top_rad_s2: float = math.radians(300.0)
    v_max_m_s: float = 0.7
    omega_max_rad_s: float = math.radians(140.0)
    accel_m_s2: float = 0.3
    decel_m_s2: float = 0.6
    alpha_rad_s2: float = math.radians(100.0)
    alpha_decel_rad_s2: float = math.radians(100.0)


def ramp(v0: float, target: float, accel: float, decel: float, dt: float) -> tuple[float, float]:
    """Speed after ``dt`` ramping from ``v0`` to ``target`` and the distance covered (exact).

    Speeding up uses ``accel``, slowing down ``decel``; a sign change slows to 0 first.
    """
    v, dist, left = v0, 0.0, dt
    while left > 0.0 and v != target:
        toward = 1.0 if target > v else -1.0
        speeding_up = v == 0.0 or (v > 0.0) == (toward > 0.0)
        rate = accel if speeding_up else decel
        # slowing toward a target on the other side of zero: reach zero first, then speed up
        end = target if speeding_up or target * v >= 0.0 else 0.0
        need = abs(end - v) / rate
        if need <= left:
            dist += 0.5 * (v + end) * need
            v, left = end, left - need
        else:
            v_new = v + toward * rate * left
            dist += 0.5 * (v + v_new) * left
            v, left = v_new, 0.0
        if abs(v - target) < _SNAP:
            v = target  # no 1e-14 m/s residue that would read as "moving"
    return v, dist + v * left


class Motion:
    """Odometry pose, actual and target velocities, and the position goals of one P3-AT."""

    def __init__(self, limits: MotionLimits | None = None) -> None:
        # a copy: SETV/SETA change the limits of this robot only
        self.limits = replace(limits) if limits is not None else MotionLimits()
        self.x_m = self.y_m = self.heading_rad = 0.0
        self.v_m_s = self.omega_rad_s = 0.0
        self.v_target = self.omega_target = 0.0
        self.move_left_m: float | None = None  # MOVE: distance still to go
        self.heading_goal: float | None = None  # HEAD/DHEAD: absolute odometry heading
        self.enabled = False
        self.estopped = False
        self.left_m = self.right_m = 0.0  # cumulative wheel travel, for ENCODER packets
        # obstacles: ``blocked(old_xy, new_xy)`` (odometry frame) refuses a step into a wall or a
        # robot; ``jammed`` holds the wheels (fault injection). ``stalled`` while the motors push
        # against either; ``contact`` +1 (front) or -1 (rear) bumper while blocked
        self.blocked: Callable[[tuple[float, float], tuple[float, float]], bool] | None = None
        self.jammed = False
        self.stalled = False
        self.contact = 0

    @property
    def moving(self) -> bool:
        return self.v_m_s != 0.0 or self.omega_rad_s != 0.0

    def _may_move(self) -> bool:
        return self.enabled and not self.estopped

    # -- commands (each returns whether it was accepted) -------------------------------------

    def set_velocity(self, v_m_s: float) -> bool:
        self.move_left_m = None
        if not self._may_move():
            return False
        self.v_target = _clamp(v_m_s, self.limits.v_max_m_s)
        return True

    def set_rotation(self, omega_rad_s: float) -> bool:
        self.heading_goal = None
        if not self._may_move():
            return False
        self.omega_target = _clamp(omega_rad_s, self.limits.omega_max_rad_s)
        return True

    def set_wheels(self, left_m_s: float, right_m_s: float) -> bool:
        """VEL2: wheel speeds -> v = (l + r)/2, omega = (r - l)/track (docs/arcos.md §9)."""
        ok_v = self.set_velocity((left_m_s + right_m_s) / 2.0)
        ok_w = self.set_rotation((right_m_s - left_m_s) / TRACK_M)
        return ok_v and ok_w

    def move(self, distance_m: float) -> bool:
        if not self._may_move():
            return False
        self.move_left_m = distance_m
        return True

    def head(self, heading_rad: float) -> bool:
        if not self._may_move():
            return False
        self.heading_goal = heading_rad
        return True

    def stop(self) -> None:
        self.v_target = self.omega_target = 0.0
        self.move_left_m = self.heading_goal = None

    def estop(self) -> None:
        self.stop()
        self.estopped = self.moving

    def set_enabled(self, on: bool) -> None:
        if not on:
            self.stop()
        self.enabled = on

    def reset_odometry(self, x_m: float = 0.0, y_m: float = 0.0, heading_rad: float = 0.0) -> None:
        # a HEAD goal in the old frame would send the robot spinning (AMRISim's quirk): drop it
        self.x_m, self.y_m, self.heading_rad = x_m, y_m, heading_rad
        self.heading_goal = None

    # -- integration --------------------------------------------------------------------------

    def advance(self, dt: float) -> None:
        """Integrate ``dt`` seconds in sub-steps of at most SUBSTEP_S."""
        while dt > 1e-12:
            h = min(dt, SUBSTEP_S)
            self._substep(h)
            dt -= h

    def _substep(self, h: float) -> None:
        lim = self.limits
        self._goal_targets()
        braking = self.estopped or not self.enabled
        acc, dec = (lim.accel_top_m_s2,) * 2 if braking else (lim.accel_m_s2, lim.decel_m_s2)
        alp, ald = (
            (lim.alpha_top_rad_s2,) * 2 if braking else (lim.alpha_rad_s2, lim.alpha_decel_rad_s2)
        )
        v_goal = 0.0 if braking else self.v_target
        w_goal = 0.0 if braking else self.omega_target
        self.v_m_s, d = ramp(self.v_m_s, v_goal, acc, dec, h)
        self.omega_rad_s, dth = ramp(self.omega_rad_s, w_goal, alp, ald, h)
        if self.jammed:
            self.v_m_s = self.omega_rad_s = d = dth = 0.0
        mid = self.heading_rad + 0.5 * dth
        d = self._unless_blocked(d, mid)
        self.x_m += d * math.cos(mid)
        self.y_m += d * math.sin(mid)
        self.heading_rad = wrap_angle(self.heading_rad + dth)
        self.left_m += d - 0.5 * TRACK_M * dth
        self.right_m += d + 0.5 * TRACK_M * dth
        if self.move_left_m is not None:
            self.move_left_m -= d
        if self.estopped and not self.moving:
            self.estopped = False

    def _unless_blocked(self, d: float, heading: float) -> float:
        """The step ``d`` along ``heading``, or 0 (wheels stalled) if an obstacle refuses it."""
        pushing = self.v_target != 0.0
        if self.jammed:
            self.stalled, self.contact = pushing or self.omega_target != 0.0, 0
            return 0.0
        old = (self.x_m, self.y_m)
        new = (self.x_m + d * math.cos(heading), self.y_m + d * math.sin(heading))
        if d != 0.0 and self.blocked is not None and self.blocked(old, new):
            self.v_m_s = 0.0
            self.stalled, self.contact = True, (1 if d > 0 else -1)
            return 0.0
        if d != 0.0 or not pushing:
            self.stalled, self.contact = False, 0
        return d

    def _goal_targets(self) -> None:
        """Braking-curve targets, sqrt(2·decel·distance left), for MOVE and HEAD goals."""
        lim = self.limits
        if self.move_left_m is not None:
            rest = self.move_left_m
            if abs(rest) < MOVE_DONE_M:
                self.move_left_m, self.v_target = None, 0.0
            else:
                speed = _braking_speed(abs(rest), abs(self.v_m_s), lim.decel_m_s2)
                speed = max(min(lim.v_max_m_s, speed), _CRAWL_M_S)
                self.v_target = math.copysign(speed, rest)
        if self.heading_goal is not None:
            err = wrap_angle(self.heading_goal - self.heading_rad)
            if abs(err) < HEAD_DONE_RAD:
                self.heading_goal, self.omega_target = None, 0.0
            else:
                rate = _braking_speed(abs(err), abs(self.omega_rad_s), lim.alpha_decel_rad_s2)
                rate = max(min(lim.omega_max_rad_s, rate), _CRAWL_RAD_S)
                self.omega_target = math.copysign(rate, err)


def _braking_speed(rest: float, speed: float, decel: float) -> float:
    """The fastest speed that can still stop in ``rest`` after one more sub-step at ``speed``."""
    return math.sqrt(2.0 * decel * max(rest - speed * SUBSTEP_S, 0.0))


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
