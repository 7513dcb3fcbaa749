"""Nonlinear steering law (16) in the goal frame at the centroid, with Remark 2 and saturation.

Polar kinematics (14): rho' = -u cos(alpha), alpha' = -omega + u sin(alpha)/rho,
theta' = u sin(alpha)/rho. Law (16) makes V = (alpha^2 + h theta^2)/2 decrease as V' = -k alpha^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt


class SteeringGains(Protocol):
    """What steer() needs from CoverageParams (any object with these attributes will do)."""

    @property
    def gamma(self) -> float: ...
    @property
    def k(self) -> float: ...
    @property
    def h(self) -> float: ...
    @property
    def rho_min(self) -> float: ...
    @property
    def v_max_m_s(self) -> float: ...
    @property
    def omega_max_rad_s(self) -> float: ...


@dataclass(frozen=True)
class Steering:
    """Command (u [m/s], omega [rad/s]) and the polar state (14) it was computed from."""

    u: float
    omega: float
    rho: float
    alpha: float
    theta: float
    parked: bool
    rho_min: float = 0.0  # the parking radius this tick was judged by, metres


def wrap_angle(angle: float) -> float:
    """Angle wrapped into (-pi, pi]."""
    w = math.fmod(angle + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def polar_state(
    x: float, y: float, psi: float, goal_x: float, goal_y: float
) -> tuple[float, float, float]:
    """(rho, alpha, theta) of (14)-(15), eq. (22): C - p = rho (cos theta, sin theta)."""
    ex, ey = goal_x - x, goal_y - y
    rho = math.hypot(ex, ey)
    theta = math.atan2(ey, ex) if rho > 0.0 else 0.0
    return rho, wrap_angle(theta - psi), theta


def continue_angle(angle: float, previous: float | None) -> float:
    """``angle`` moved by a multiple of 2 pi to lie within pi of ``previous`` (no jump at the
    +-pi cut); ``angle`` itself without a previous value."""
    if previous is None or not math.isfinite(previous):
        return angle
    return previous + wrap_angle(angle - previous)


def steering_law(
    alpha: float, rho: float, theta: float, gamma: float, k: float, h: float
) -> tuple[float, float]:
    """(u, omega) of law (16); cos(a) sin(a) / a is taken as cos(a) near a = 0."""
    sinc = math.sin(alpha) / alpha if abs(alpha) > 1e-8 else 1.0 - alpha * alpha / 6.0
    u = gamma * math.cos(alpha) * rho
    omega = k * alpha + gamma * math.cos(alpha) * sinc * (alpha + h * theta)
    return u, omega


def saturate(u: float, omega: float, v_max: float, omega_max: float) -> tuple[float, float]:
    """Scale u and omega by one factor so |u| <= v_max, |omega| <= omega_max (curvature kept)."""
    s = max(1.0, abs(u) / v_max, abs(omega) / omega_max)
    return u / s, omega / s


def steer(
    pose: Sequence[float] | npt.NDArray[np.float64],
    goal: Sequence[float] | npt.NDArray[np.float64],
    params: SteeringGains,
    parked: bool,
    *,
    rho_min: float | None = None,
    theta_prev: float | None = None,
) -> Steering:
    """Law (16) towards ``goal`` with the goal frame oriented along the global x axis.

    Remark 2 with hysteresis: a moving robot parks when rho < rho_min (``params.rho_min``
    unless given); a parked one moves again only once rho > 2 rho_min. ``theta_prev``, the
    last tick's theta of a moving robot, keeps theta continuous across the +-pi cut, so the
    h theta term of omega does not jump by 2 pi gamma h; a robot that starts from rest takes
    theta in (-pi, pi].
    """
    x, y, psi = float(pose[0]), float(pose[1]), float(pose[2])
    gx, gy = float(goal[0]), float(goal[1])
    r_min = params.rho_min if rho_min is None else rho_min
    rho, alpha, theta = polar_state(x, y, psi, gx, gy)
    now_parked = rho <= 2.0 * r_min if parked else rho < r_min
    if now_parked:
        return Steering(0.0, 0.0, rho, alpha, theta, True, r_min)
    if not parked:
        theta = continue_angle(theta, theta_prev)
    u, omega = steering_law(alpha, rho, theta, params.gamma, params.k, params.h)
    u, omega = saturate(u, omega, params.v_max_m_s, params.omega_max_rad_s)
    return Steering(u, omega, rho, alpha, theta, False, r_min)
