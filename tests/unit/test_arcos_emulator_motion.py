"""The emulated P3-AT's motion on an injected clock: ramps, VEL2, goals, watchdog and ESTOP.

Oracle: the analytic kinematics of constant-acceleration ramps (½at², v²/2a) and the VEL2 wire
examples of docs/arcos.md §2.6.
"""

from __future__ import annotations

import math

import pytest
from helpers.emulator import Clock, drive, opened, packets, run_until, send, sips

from adacov.drivers.arcos import protocol as p

H = bytes.fromhex


def test_vel_ramps_at_the_configured_accel() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    t0 = clock.t
    assert emu.receive(H("FAFB060B3B2C01373C")) == []  # VEL 300 (docs/arcos.md §2.6)
    a = 0.3  # default SETA, m/s²
    for t in (0.2, 0.6, 0.8):
        drive(emu, clock, t0 + t)
        assert emu.motion.x_m == pytest.approx(0.5 * a * t * t, abs=1e-9)
        assert emu.sip().x == round(500.0 * a * t * t)
    drive(emu, clock, t0 + 2.0)
    assert emu.motion.x_m == pytest.approx(0.15 + 0.3 * 1.0, abs=1e-9)  # 1 s ramp + 1 s cruise
    sip = emu.sip()
    assert (sip.lvel, sip.rvel, sip.type) == (300, 300, 0x33)
    emu.receive(H("FAFB060B1B2C01371C"))  # VEL -300: decel 0.6 to 0, then accel 0.3
    drive(emu, clock, t0 + 2.5)
    assert emu.motion.v_m_s == pytest.approx(0.0, abs=1e-12)
    assert emu.motion.x_m == pytest.approx(0.45 + 0.3**2 / (2 * 0.6), abs=1e-9)
    drive(emu, clock, t0 + 3.0)
    assert emu.motion.v_m_s == pytest.approx(-0.15, abs=1e-12)


def test_setv_seta_limit_and_ramp() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    send(emu, p.Cmd.SETV, 200)
    send(emu, p.Cmd.SETA, 500)
    send(emu, p.Cmd.SETA, -250)  # negative: decel
    t0 = clock.t
    send(emu, p.Cmd.VEL, 1000)
    drive(emu, clock, t0 + 1.0)
    assert emu.motion.v_m_s == pytest.approx(0.2)  # SETV caps VEL
    assert emu.motion.x_m == pytest.approx(0.2**2 / (2 * 0.5) + 0.2 * 0.6, abs=1e-9)
    send(emu, p.Cmd.STOP)
    drive(emu, clock, t0 + 1.4)
    assert emu.motion.v_m_s == pytest.approx(0.2 - 0.25 * 0.4, abs=1e-9)
    send(emu, p.Cmd.VEL, 5000)
    send(emu, p.Cmd.SETV, 5000)  # clamped to the 700 mm/s top speed
    cfg = p.decode_config(packets(send(emu, p.Cmd.CONFIG, 1))[0].payload)
    assert (cfg.trans_vel_max, cfg.trans_accel, cfg.trans_decel) == (700, 500, 250)


def test_rvel_turns_at_the_rot_accel() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    t0 = clock.t
    send(emu, p.Cmd.RVEL, 30)
    drive(emu, clock, t0 + 1.0)
    # 100 deg/s² for 0.3 s, then 30 deg/s for 0.7 s
    assert math.degrees(emu.motion.heading_rad) == pytest.approx(4.5 + 21.0, abs=1e-9)
    sip = emu.sip()
    assert sip.rotvel == 300
    assert sip.th == round(25.5 / 360.0 * 4096)
    wheel = math.radians(30.0) / 0.0034  # §10.3: L/R = v ∓ ω/DiffConv
    assert (sip.lvel, sip.rvel) == (round(-wheel), round(wheel))
    assert emu.receive(H("FAFB06151B0A001F1B")) == []  # RVEL -10 (docs/arcos.md §2.6)
    drive(emu, clock, t0 + 2.0)
    assert emu.sip().rotvel == -100


@pytest.mark.parametrize(
    ("wire", "left", "right"),
    [("FAFB06203BF60A1645", 200, -200), ("FAFB06201BF6091624", -200, 200)],
)
def test_vel2_examples_set_the_wheel_speeds(wire: str, left: int, right: int) -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    emu.receive(H(wire))
    drive(emu, clock, clock.t + 1.0)
    sip = emu.sip()
    assert (sip.lvel, sip.rvel) == (left, right)
    # ω = (R − L)/2 · DiffConv rad/s; AMRISim measured −38 deg/s for the first example
    omega = (right - left) / 2 * 0.0034
    assert sip.rotvel == round(math.degrees(omega) * 10)
    assert emu.motion.v_m_s == 0.0


def test_motion_is_ignored_while_disabled() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.VEL, 300)
    send(emu, p.Cmd.RVEL, 20)
    drive(emu, clock, clock.t + 1.0)
    assert not emu.motion.moving and emu.stats["motion_ignored"] == 2
    send(emu, p.Cmd.ENABLE, 1)
    assert sips(drive(emu, clock, clock.t + 0.2))[-1].flags & 1
    send(emu, p.Cmd.VEL, 300)
    drive(emu, clock, clock.t + 0.5)
    assert emu.motion.v_m_s > 0.1
    send(emu, p.Cmd.ENABLE, 0)
    drive(emu, clock, clock.t + 1.0)
    assert not emu.motion.moving and not emu.sip().flags & 1


def test_watchdog_zeroes_velocity_two_seconds_after_the_last_packet() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    send(emu, p.Cmd.VEL, 300)
    drive(emu, clock, clock.t + 1.5)
    t_last = clock.t
    send(emu, p.Cmd.PULSE)  # the last packet
    run_until(emu, clock, t_last + 1.99)
    assert emu.motion.v_target == 0.3 and emu.motion.v_m_s == pytest.approx(0.3)
    run_until(emu, clock, t_last + 2.2)
    assert emu.motion.v_target == 0.0
    assert emu.motion.v_m_s == pytest.approx(0.3 - 0.6 * 0.2, abs=1e-9)  # braking since t+2.0
    run_until(emu, clock, t_last + 3.0)
    assert not emu.motion.moving
    assert emu.stats["watchdog_trips"] == 1
    assert emu.sip().flags & 1  # the motors stay enabled
    send(emu, p.Cmd.VEL, 200)
    drive(emu, clock, clock.t + 1.0)
    assert emu.motion.v_m_s == pytest.approx(0.2)


def test_estop_brakes_hard_and_ignores_motion_until_stopped() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    send(emu, p.Cmd.VEL, 600)
    drive(emu, clock, clock.t + 2.5)
    assert emu.motion.v_m_s == pytest.approx(0.6)
    assert emu.receive(H("FAFB03370037")) == []  # E-STOP
    drive(emu, clock, clock.t + 0.2)
    send(emu, p.Cmd.VEL, 600)  # ignored while braking
    drive(emu, clock, clock.t + 0.45)
    assert emu.motion.v_m_s == 0.0  # 0.6 m/s at the 1 m/s² top decel: 0.6 s
    assert emu.stats["motion_ignored"] == 1
    send(emu, p.Cmd.VEL, 100)
    drive(emu, clock, clock.t + 1.0)
    assert emu.motion.v_m_s == pytest.approx(0.1)


def test_move_head_dhead_and_seto() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    emu.receive(H("FAFB06083BE803F03E"))  # MOVE 1000
    drive(emu, clock, clock.t + 6.0)
    assert emu.motion.x_m == pytest.approx(1.0, abs=0.002) and not emu.motion.moving
    emu.receive(H("FAFB060C3B5A00663B"))  # HEAD 90
    drive(emu, clock, clock.t + 4.0)
    assert math.degrees(emu.motion.heading_rad) == pytest.approx(90.0, abs=0.3)
    emu.receive(H("FAFB060D1B2D003A1B"))  # DHEAD -45
    drive(emu, clock, clock.t + 4.0)
    assert math.degrees(emu.motion.heading_rad) == pytest.approx(45.0, abs=0.3)
    assert not emu.motion.moving
    emu.receive(H("FAFB03070007"))  # SETO
    assert (emu.sip().x, emu.sip().y, emu.sip().th) == (0, 0, 0)


def test_setrv_setra_limit_and_ramp_the_turn() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    send(emu, p.Cmd.SETRV, 20)
    send(emu, p.Cmd.SETRA, 50)
    send(emu, p.Cmd.SETRA, -200)  # negative: rotational decel
    t0 = clock.t
    send(emu, p.Cmd.RVEL, -90)  # capped at the 20 deg/s of SETRV
    drive(emu, clock, t0 + 1.0)
    # 50 deg/s² for 0.4 s to reach 20 deg/s (4 deg), then 0.6 s at 20 deg/s (12 deg)
    assert math.degrees(emu.motion.heading_rad) == pytest.approx(-16.0, abs=1e-9)
    assert emu.sip().rotvel == -200
    send(emu, p.Cmd.RVEL, 0)
    drive(emu, clock, t0 + 1.05)
    assert math.degrees(emu.motion.omega_rad_s) == pytest.approx(-20.0 + 200.0 * 0.05, abs=1e-9)
    cfg = p.decode_config(packets(send(emu, p.Cmd.CONFIG, 1))[0].payload)
    assert (cfg.rot_vel_max, cfg.rot_accel, cfg.rot_decel) == (20, 50, 200)
