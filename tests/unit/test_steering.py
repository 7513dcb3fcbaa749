"""Steering law (16): Lyapunov decrease along unicycle paths, convergence, Remark 2, saturation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.coverage.steering import (
    polar_state,
    saturate,
    steer,
    steering_law,
    wrap_angle,
)


@dataclass
class Gains:
    gamma: float = 3.0
    k: float = 1.0
    h: float = 1.0
    rho_min: float = 1e-3
    v_max_m_s: float = math.inf
    omega_max_rad_s: float = math.inf


def unicycle_rhs(s: np.ndarray, goal: tuple[float, float], g: Gains) -> np.ndarray:
    rho, alpha, theta = polar_state(s[0], s[1], s[2], *goal)
    u, omega = steering_law(alpha, rho, theta, g.gamma, g.k, g.h)
    return np.array([u * math.cos(s[2]), u * math.sin(s[2]), omega])


def rk4(s: np.ndarray, dt: float, goal: tuple[float, float], g: Gains) -> np.ndarray:
    k1 = unicycle_rhs(s, goal, g)
    k2 = unicycle_rhs(s + 0.5 * dt * k1, goal, g)
    k3 = unicycle_rhs(s + 0.5 * dt * k2, goal, g)
    k4 = unicycle_rhs(s + dt * k3, goal, g)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@settings(max_examples=200, deadline=None)
@given(st.floats(-50, 50))
def test_wrap_angle_range(angle: float) -> None:
    w = wrap_angle(angle)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(angle), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(angle), abs_tol=1e-9)
    assert wrap_angle(math.pi) == math.pi and wrap_angle(-math.pi) == math.pi
    # the drivers' copy (the core imports no driver code) is the same function, bit for bit
    from adacov.drivers.base import wrap_angle as drivers_wrap

    assert drivers_wrap(angle) == w
    assert drivers_wrap(-math.pi) == math.pi and drivers_wrap(3 * math.pi) == math.pi


@pytest.mark.parametrize(
    ("start", "gains"),
    [
        ((0.0, 0.0, 2.5), Gains()),
        ((1.0, -0.5, -1.0), Gains()),
        ((0.2, 0.9, 0.0), Gains(gamma=1.0, k=2.0, h=0.5)),
        ((-0.3, 0.1, math.pi / 2), Gains(gamma=3.0, k=1.0, h=2.0)),
    ],
)
def test_lyapunov_decreases_at_rate_k_alpha_squared(start: tuple, gains: Gains) -> None:
    """V = (alpha^2 + h theta^2)/2 obeys V' = -k alpha^2 along the closed loop (14)+(16)."""
    goal = (0.5, 0.3)
    dt = 1e-3
    s = np.array(start, dtype=float)
    checked = jumps = 0
    rho, alpha, theta = polar_state(*s, *goal)
    for _ in range(6000):
        s_next = rk4(s, dt, goal, gains)
        rho_n, alpha_n, theta_n = polar_state(*s_next, *goal)
        if rho_n < 1e-6:
            break  # arrived: the polar angles are no longer defined
        if abs(alpha_n - alpha) > 1.0 or abs(theta_n - theta) > 1.0:
            jumps += 1  # a wrap of alpha or theta through +-pi: V jumps, V' is not defined
        else:
            dV = 0.5 * ((alpha_n**2 - alpha**2) + gains.h * (theta_n**2 - theta**2)) / dt
            expected = -gains.k * 0.5 * (alpha**2 + alpha_n**2)
            assert dV == pytest.approx(expected, abs=1e-4 + 1e-3 * abs(expected))
            assert dV <= 1e-6
            checked += 1
        s, alpha, theta = s_next, alpha_n, theta_n
    assert jumps <= 4 and checked > 1000
    assert polar_state(*s, *goal)[0] < 1e-2  # and it got there


def drive_to_goal(heading: float, gains: Gains, goal: tuple[float, float]) -> tuple:
    """10 Hz ticks (command held), unicycle integrated in 10 substeps, like the real loop."""
    x, y, psi, parked = 0.0, 0.0, heading, False
    for _ in range(1200):
        cmd = steer((x, y, psi), goal, gains, parked)
        parked = cmd.parked
        assert abs(cmd.u) <= gains.v_max_m_s + 1e-12
        assert abs(cmd.omega) <= gains.omega_max_rad_s + 1e-12
        for _ in range(10):
            x += cmd.u * math.cos(psi) * 0.01
            y += cmd.u * math.sin(psi) * 0.01
            psi += cmd.omega * 0.01
    return math.hypot(goal[0] - x, goal[1] - y), parked


@pytest.mark.parametrize("limits", [(math.inf, math.inf), (0.4, 1.5)])
def test_reaches_goal_from_every_heading(limits: tuple[float, float]) -> None:
    gains = Gains(v_max_m_s=limits[0], omega_max_rad_s=limits[1])
    for heading in np.arange(16) * 2 * math.pi / 16 - math.pi:
        rho, parked = drive_to_goal(float(heading), gains, (1.2, -0.7))
        assert parked, heading
        assert rho < gains.rho_min


def test_remark2_hysteresis() -> None:
    g = Gains(rho_min=0.01)
    pose = (0.0, 0.0, 0.0)
    assert steer(pose, (0.005, 0.0), g, parked=False).parked  # below rho_min: park
    mid = steer(pose, (0.015, 0.0), g, parked=True)  # between rho_min and 2 rho_min
    assert mid.parked and mid.u == 0.0 and mid.omega == 0.0
    assert mid.rho == pytest.approx(0.015)  # still reported
    assert not steer(pose, (0.015, 0.0), g, parked=False).parked  # keeps moving
    moving = steer(pose, (0.021, 0.0), g, parked=True)  # above 2 rho_min: moves again
    assert not moving.parked and moving.u > 0


def test_law_values_and_alpha_zero_limit() -> None:
    u, omega = steering_law(0.5, 2.0, -0.3, 3.0, 1.0, 2.0)
    assert u == pytest.approx(3 * math.cos(0.5) * 2.0)
    assert omega == pytest.approx(0.5 + 3 * math.cos(0.5) * math.sin(0.5) / 0.5 * (0.5 - 0.6))
    u0, w0 = steering_law(0.0, 1.0, 0.4, 3.0, 1.0, 1.0)
    u1, w1 = steering_law(1e-7, 1.0, 0.4, 3.0, 1.0, 1.0)
    assert math.isfinite(w0) and w0 == pytest.approx(3 * 0.4) and w1 == pytest.approx(w0)
    assert u0 == pytest.approx(u1)


def test_goal_frame_angles() -> None:
    # Robot at origin facing +y, goal straight ahead: theta = pi/2, alpha = 0.
    rho, alpha, theta = polar_state(0.0, 0.0, math.pi / 2, 0.0, 2.0)
    assert (rho, alpha, theta) == pytest.approx((2.0, 0.0, math.pi / 2))
    # Goal behind: alpha = pi (the wrap takes +pi), and u < 0 drives backwards.
    _, alpha, _ = polar_state(0.0, 0.0, 0.0, -1.0, 0.0)
    assert alpha == pytest.approx(math.pi)
    assert steer((0.0, 0.0, 0.0), (-1.0, 0.0), Gains(), False).u < 0


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-math.pi, math.pi),
    st.floats(0.002, 5.0),
    st.floats(-math.pi, math.pi),
    st.floats(0.05, 2.0),
    st.floats(0.1, 3.0),
)
def test_saturation_keeps_curvature(
    alpha: float, rho: float, psi: float, v_max: float, w_max: float
) -> None:
    g = Gains(v_max_m_s=v_max, omega_max_rad_s=w_max)
    goal = (rho * math.cos(alpha + psi), rho * math.sin(alpha + psi))
    cmd = steer((0.0, 0.0, psi), goal, g, parked=False)
    u, omega = steering_law(cmd.alpha, cmd.rho, cmd.theta, g.gamma, g.k, g.h)
    assert abs(cmd.u) <= v_max * (1 + 1e-12) and abs(cmd.omega) <= w_max * (1 + 1e-12)
    s = max(1.0, abs(u) / v_max, abs(omega) / w_max)
    assert cmd.u == pytest.approx(u / s) and cmd.omega == pytest.approx(omega / s)
    # same direction and the same turning ratio omega/u (the path's curvature)
    assert cmd.u * u >= 0 and cmd.omega * omega >= 0
    assert cmd.omega * u == pytest.approx(omega * cmd.u, rel=1e-9, abs=1e-12)
    assert saturate(1.0, 0.5, 2.0, 2.0) == (1.0, 0.5)  # inside the limits: untouched


def test_omega_is_continuous_across_the_theta_cut() -> None:
    # goal at the origin, robot just above / below the negative x axis' mirror: the bearing of
    # the goal, atan2(-y, -x), crosses +-pi between the two poses
    g = Gains(rho_min=1e-6)
    before = steer((1.0, -1e-4, 3.0), (0.0, 0.0), g, parked=False)
    assert before.theta == pytest.approx(math.pi, abs=1e-3)
    raw = steer((1.0, 1e-4, 3.0), (0.0, 0.0), g, parked=False)
    kept = steer((1.0, 1e-4, 3.0), (0.0, 0.0), g, parked=False, theta_prev=before.theta)
    assert raw.theta == pytest.approx(-math.pi, abs=1e-3)  # atan2 alone jumps by 2 pi
    assert kept.theta == pytest.approx(math.pi + 1e-4, abs=1e-6)  # continued past pi
    assert abs(raw.omega - before.omega) > 2.0  # ~2 pi gamma h cos(alpha) sinc(alpha)
    assert abs(kept.omega - before.omega) < 1e-2  # the O(1e-4) change of the pose
    assert kept.alpha == raw.alpha  # alpha stays wrapped: only theta is continued
    # a robot that starts from rest takes theta in (-pi, pi] again
    restart = steer((1.0, 1e-4, 3.0), (0.0, 0.0), g, parked=True, theta_prev=before.theta)
    assert -math.pi < restart.theta <= math.pi


def test_a_robot_circling_its_goal_has_no_omega_jump() -> None:
    # unicycle steps of law (16) with theta carried over, through several +-pi crossings of
    # the goal bearing: omega changes by at most a small amount per 10 ms step
    g = Gains(gamma=1.0, k=0.2, h=0.5, rho_min=1e-6)
    s = np.array([1.0, -0.05, 2.0])  # goal to the -x side, moving up across y = 0
    goal = (0.0, 0.0)
    prev, omegas, crossings = None, [], 0
    for _ in range(3000):
        cmd = steer(tuple(s), goal, g, parked=False, theta_prev=prev)
        if prev is not None and abs(wrap_angle(cmd.theta) - wrap_angle(prev)) > math.pi:
            crossings += 1
        prev = cmd.theta
        omegas.append(cmd.omega)
        s = s + 0.01 * np.array([cmd.u * math.cos(s[2]), cmd.u * math.sin(s[2]), cmd.omega])
    assert crossings >= 1
    assert np.max(np.abs(np.diff(omegas))) < 0.2
