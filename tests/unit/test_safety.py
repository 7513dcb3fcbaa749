"""The safety layer (runtime/safety.py) against hand-computed limits and one property: it never
commands motion toward a peer closer than the safe distance."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.safety import SafetyLayer, SafetyParams, Surroundings

ROOM = [(0.0, 0.0), (4.7, 0.0), (4.7, 6.6), (0.0, 6.6)]
P = SafetyParams()  # safe 0.9, slow 1.2, sonar 0.2 / 0.5, cone 0.6, margin 0.3, backoff 0.1


def layer(**changes: object) -> SafetyLayer:
    return SafetyLayer(SafetyParams(**changes), ROOM)  # type: ignore[arg-type]


def at(x: float = 2.0, y: float = 3.0, psi: float = 0.0, **kw: object) -> Surroundings:
    return Surroundings(pose=(x, y, psi), **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("gap", "factor"), [(2.0, 1.0), (1.5, 1.0), (1.2, 0.5), (0.95, 1 / 12), (0.9, 0.0), (0.5, 0.0)]
)
def test_a_peer_ahead_scales_v_linearly_to_zero_at_the_safe_distance(gap, factor) -> None:  # type: ignore[no-untyped-def]
    out = layer(separation_slow_m=1.5).apply(0.4, 0.7, at(peers=[(2.0 + gap, 3.0)]), 0.0)
    assert out.v_m_s == pytest.approx(0.4 * factor, abs=1e-12)
    assert out.omega_rad_s == 0.7  # turning is never limited: the law can turn away
    assert out.intervention == (None if factor == 1.0 else "separation")


def test_the_stopping_distance_counts_against_the_gap() -> None:
    # at 0.6 m/s braking at 0.6 m/s^2 the robot still covers 0.3 m: a peer 1.5 m ahead is 1.2 m
    out = layer(separation_slow_m=1.5).apply(0.4, 0.0, at(peers=[(3.5, 3.0)], speed_m_s=0.6), 0.0)
    assert out.v_m_s == pytest.approx(0.4 * (1.2 - 0.9) / 0.6)


def test_motion_away_from_a_close_peer_is_free_and_reversing_toward_it_is_not() -> None:
    s = at(peers=[(1.5, 3.0)])  # 0.5 m behind
    assert layer().apply(0.4, 0.0, s, 0.0).v_m_s == 0.4
    assert layer().apply(-0.3, 0.0, s, 0.0).v_m_s == 0.0


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(0.5, 4.2), y=st.floats(0.5, 6.1), psi=st.floats(-math.pi, math.pi),
    v=st.floats(-0.4, 0.4), px=st.floats(-1.2, 1.2), py=st.floats(-1.2, 1.2),
)  # fmt: skip
def test_never_toward_a_peer_closer_than_safe(x, y, psi, v, px, py) -> None:  # type: ignore[no-untyped-def]
    peer = (x + px, y + py)
    out = layer(sonar=False).apply(v, 0.0, at(x, y, psi, peers=[peer]), 0.0)
    dx, dy = peer[0] - x, peer[1] - y  # the offset as floats hold it
    if math.hypot(dx, dy) <= P.separation_safe_m:
        approach = out.v_m_s * (math.cos(psi) * dx + math.sin(psi) * dy)
        assert approach <= 0.0


def test_sonar_echo_in_the_direction_of_travel_slows_and_stops() -> None:
    sonar = layer(sonar_stop_m=0.3, sonar_slow_m=0.8)
    ahead = {3: 0.55, 4: 2.0, 0: 0.1}  # transducer 0 looks sideways (90 deg): not in the cone
    assert sonar.apply(0.4, 0.0, at(sonar_m=ahead), 0.0).v_m_s == pytest.approx(0.2)
    assert sonar.apply(0.4, 0.0, at(sonar_m={3: 0.25}), 0.0).v_m_s == 0.0
    behind = {11: 0.4, 3: 0.25}  # 11 looks back (-170 deg)
    out = sonar.apply(-0.2, 0.0, at(sonar_m=behind), 0.0)
    assert out.v_m_s == pytest.approx(-0.2 * (0.4 - 0.3) / 0.5) and out.intervention == "sonar"


def test_geofence_stops_outward_motion_and_lets_the_robot_back() -> None:
    outside = at(5.2, 3.0, 0.0)  # 0.5 m past the x = 4.7 wall, margin 0.3, facing out
    out = layer().apply(0.3, 0.2, outside, 0.0)
    assert (out.v_m_s, out.omega_rad_s, out.intervention) == (0.0, 0.2, "geofence")
    assert layer().apply(-0.3, 0.0, outside, 0.0).v_m_s == -0.3  # backing in is allowed
    assert layer().apply(0.3, 0.0, at(4.9, 3.0), 0.0).intervention is None  # within the margin


def test_a_stall_stops_then_backs_off_and_is_counted_once() -> None:
    safety = layer(backoff_m=0.1, backoff_v_m_s=0.1)
    assert safety.apply(0.3, 0.0, at(2.0), 0.0).intervention is None  # driving forward
    for t in (0.1, 0.2):
        out = safety.apply(0.3, 0.5, at(2.0, stall=True), t)
        assert (out.v_m_s, out.omega_rad_s, out.intervention) == (0.0, 0.0, "stall")
    out = safety.apply(0.3, 0.0, at(2.0), 0.3)  # flag gone: back off, opposite to the motion
    assert (out.v_m_s, out.intervention) == (-0.1, "backoff")
    assert safety.apply(0.3, 0.0, at(1.95), 0.8).v_m_s == -0.1
    assert safety.apply(0.3, 0.0, at(1.9), 1.3).intervention is None  # 0.1 m done: free
    assert safety.counts == {"stall": 1, "backoff": 1}


def test_a_front_bumper_backs_off_backward_and_a_rear_one_forward() -> None:
    front, rear = layer(), layer()
    front.apply(0.0, 0.0, at(bumpers=0x0200), 0.0)
    rear.apply(0.0, 0.0, at(bumpers=0x0002), 0.0)
    assert front.apply(0.2, 0.0, at(), 0.1).v_m_s == -0.1
    assert rear.apply(0.2, 0.0, at(), 0.1).v_m_s == 0.1
    assert front.counts["bumper"] == 1


def test_back_off_gives_up_after_its_timeout_and_off_switches_work() -> None:
    safety = layer(backoff_timeout_s=1.0)
    safety.apply(0.3, 0.0, at(stall=True), 0.0)
    assert safety.apply(0.3, 0.0, at(), 0.5).intervention == "backoff"
    assert safety.apply(0.3, 0.0, at(), 1.5).intervention is None  # stuck: give up
    quiet = layer(stall=False, sonar=False, separation=False, geofence=False)
    s = at(5.5, 3.0, stall=True, sonar_m={3: 0.1}, peers=[(5.8, 3.0)])
    assert quiet.apply(0.3, 0.1, s, 0.0).intervention is None


def test_a_flickering_stall_is_one_contact_and_the_back_off_is_retried() -> None:
    """A firmware reports a stall only while the motors push: stop, try backing off, stall
    again... one contact, one count, until the back-off gets its distance."""
    safety = layer(backoff_m=0.1)
    safety.apply(0.3, 0.0, at(2.0), 0.0)
    for k in range(4):  # jammed: every back-off attempt stalls at once
        assert safety.apply(0.3, 0.0, at(2.0, stall=True), 0.1 + 0.2 * k).v_m_s == 0.0
        assert safety.apply(0.3, 0.0, at(2.0), 0.2 + 0.2 * k).intervention == "backoff"
    assert safety.apply(0.3, 0.0, at(1.89), 1.0).intervention is None  # free, and 0.11 m back
    assert safety.counts == {"stall": 1, "backoff": 1}
