"""The ARCOS emulator's core on an injected clock: handshake, SIP cadence and content, faults.

Oracles: the captured bytes of docs/arcos.md §2.6/§4.2 and an independent checksum. Motion is tested
in test_arcos_emulator_motion.py, the real transports in test_arcos_emulator_io.py.
"""

from __future__ import annotations

import math
import random

import pytest
from helpers.emulator import Clock, arcos_checksum, drive, opened, packets, run_until, send, sips
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.drivers.arcos import protocol as p
from adacov.drivers.arcos.emulator import OPEN, WAIT_SYNC, ArcosEmulator

H = bytes.fromhex


# -- handshake (docs/arcos.md §4.2) ----------------------------------------------------------------


def test_handshake_is_byte_exact() -> None:
    emu = ArcosEmulator(clock=Clock(), name="AMRISim")
    assert emu.receive(H("FAFB03000000")) == [H("FAFB03000000")]
    assert emu.receive(H("FAFB03010001")) == [H("FAFB03010001")]
    (reply,) = emu.receive(H("FAFB03020002"))
    captured = H("FAFB1B02414D524953696D0050696F6E65657200703361742D736800")
    assert reply[:-2] == captured
    assert int.from_bytes(reply[-2:], "big") == arcos_checksum(reply[3:-2])
    assert emu.receive(H("FAFB0601 3B0100 023B")) == []  # OPEN 1 as ARIA sends it
    assert emu.state == OPEN


def test_identity_strings() -> None:
    emu = ArcosEmulator(clock=Clock(), name="robot7")
    emu.receive(p.encode_command(0) + p.encode_command(1))
    (pk,) = packets(emu.receive(p.encode_command(2)))
    assert pk.payload == b"robot7\x00Pioneer\x00p3at-sh\x00"


def test_garbage_before_header_and_fa_fa_fb() -> None:
    emu = ArcosEmulator(clock=Clock())
    assert emu.receive(b"WMS2\r" + H("001234") + H("FAFB03000000")) == [H("FAFB03000000")]
    assert emu.skipped_bytes == 8
    # ARIA's and AMRISim's receivers lose this packet (docs/arcos.md §3.1); ours recovers it
    assert emu.receive(H("FAFAFB03010001")) == [H("FAFB03010001")]


def test_bad_checksum_is_dropped_silently() -> None:
    emu = ArcosEmulator(clock=Clock())
    emu.receive(H("FAFB03000000"))
    assert emu.receive(H("FAFB03010002")) == []  # corrupted SYNC1
    assert emu.bad_packets == 1
    assert emu.receive(H("FAFB03010001")) == [H("FAFB03010001")]


def test_split_packets_are_reassembled() -> None:
    emu = ArcosEmulator(clock=Clock())
    wire = H("FAFB03000000")
    assert emu.receive(wire[:2]) == [] and emu.receive(wire[2:4]) == []
    assert emu.receive(wire[4:]) == [wire]


def test_out_of_order_sync_restarts_at_sync0() -> None:
    emu = ArcosEmulator(clock=Clock())
    emu.receive(p.encode_command(0))
    assert emu.receive(p.encode_command(2)) == []  # SYNC2 after SYNC0: start again
    assert emu.state == WAIT_SYNC
    assert emu.receive(p.encode_command(1)) == []  # SYNC0 is needed first
    emu.receive(p.encode_command(0))
    emu.receive(p.encode_command(1))
    assert emu.receive(p.encode_command(0)) == [H("FAFB03000000")]  # a new SYNC0 is answered
    assert emu.receive(p.encode_command(1)) == [H("FAFB03010001")]
    assert emu.stats["out_of_order_sync"] == 3


def test_handshake_times_out() -> None:
    clock = Clock()
    emu = ArcosEmulator(clock=clock, handshake_timeout_s=5.0)
    emu.receive(p.encode_command(0))
    clock.t += 5.0
    emu.step()
    assert emu.state == WAIT_SYNC
    assert emu.receive(p.encode_command(1)) == []


@pytest.mark.parametrize("open_arg", [None, 1])
@pytest.mark.parametrize("close_arg", [None, 1])
def test_open_and_close_with_or_without_argument(
    open_arg: int | None, close_arg: int | None
) -> None:
    clock = Clock()
    emu = ArcosEmulator(clock=clock)
    for cmd in (0, 1, 2):
        emu.receive(p.encode_command(cmd))
    assert emu.receive(p.encode_command(p.Cmd.OPEN, open_arg)) == []
    assert len(sips(run_until(emu, clock, clock.t + 0.5))) == 5
    send(emu, p.Cmd.CLOSE, close_arg)
    assert emu.state == WAIT_SYNC
    assert run_until(emu, clock, clock.t + 0.5) == []


def test_pulse_once_open_keeps_sips_coming() -> None:
    clock = Clock()
    emu = opened(clock)
    assert send(emu, p.Cmd.PULSE) == []  # no SYNC0 echo once open
    assert len(sips(run_until(emu, clock, clock.t + 1.0))) == 10


# -- SIP cadence and content (docs/arcos.md §6, §10.3, §11 item 4) ---------------------------------


def test_sip_cadence_is_absolute_even_when_step_runs_late() -> None:
    clock = Clock(0.0)
    emu = opened(clock)
    t_open = clock.t
    rng = random.Random(1)
    for k in range(1, 3001):
        clock.t = t_open + k * 0.1 + rng.uniform(0.0, 0.095)  # late by up to 95 ms
        assert len(sips(emu.step())) == 1
        assert emu.next_sip_at == pytest.approx(t_open + (k + 1) * 0.1, abs=1e-9)
        if k % 500 == 0:
            send(emu, p.Cmd.PULSE)
        assert emu.step() == []  # nothing more in the same slot
    assert emu.stats["sips_missed"] == 0
    clock.t = t_open + 300.1 + 0.35  # 3.5 periods late: one SIP, the missed slots counted
    assert len(sips(emu.step())) == 1
    assert emu.stats["sips_missed"] == 3
    assert emu.next_sip_at == pytest.approx(t_open + 300.5, abs=1e-9)


def test_sip_fields_when_stopped() -> None:
    clock = Clock()
    emu = opened(clock)
    out = run_until(emu, clock, clock.t + 0.1)
    assert len(out) == 1 and len(out[0]) == 41  # AMRISim's sonar-off SIP is 41 bytes
    (sip,) = sips(out)
    assert sip.type == 0x32
    assert (sip.x, sip.y, sip.th, sip.lvel, sip.rvel) == (0, 0, 0, 0, 0)
    assert sip.battery == 130 and sip.battery_x10 == 130
    assert sip.flags == 0 and sip.sonar == ()
    assert (sip.digin, sip.digout, sip.rotvel, sip.temperature) == (0xFF, 0xFF, 0, -128)


def test_sonar_on_gives_amrisim_sized_sip() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    send(emu, p.Cmd.SONAR, 1)
    out = run_until(emu, clock, clock.t + 0.1)
    assert len(out[0]) == 89 and out[0][2] == 0x56  # the captured p3at-sh SIP
    (sip,) = sips(out)
    assert sip.flags == 0x1F
    assert sip.sonar == tuple((i, 5000) for i in range(16))
    send(emu, p.Cmd.SONAR, 0)
    assert sips(run_until(emu, clock, clock.t + 0.1))[0].flags == 0x01


def test_odometry_encoding_wraps() -> None:
    clock = Clock()
    emu = opened(clock)
    emu.motion.reset_odometry(40.0, -1.5, math.radians(179.0))
    sip = emu.sip()
    assert sip.x == 40000 % 0x8000
    assert sip.y == (-1500) % 0x8000
    assert sip.th == round(179.0 / 360.0 * 4096)
    emu.motion.reset_odometry(0.0, 0.0, math.radians(-179.0))
    assert emu.sip().th == -round(179.0 / 360.0 * 4096)
    assert -2048 <= emu.sip().th <= 2047


def test_p3at_subclass_uses_its_dist_factor() -> None:
    emu = opened(Clock(), subclass="p3at")
    emu.motion.reset_odometry(0.93, 0.0, 0.0)
    assert emu.sip().x == 2000  # 930 mm / 0.465


def test_encoder_packets_follow_each_sip() -> None:
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    emu.receive(H("FAFB06133B0200153B"))  # ENCODER 2
    send(emu, p.Cmd.VEL, 300)
    found = packets(drive(emu, clock, clock.t + 2.0))
    kinds = [pk.type for pk in found]
    assert kinds.count(p.PacketType.ENCODER) == kinds.count(0x33) + kinds.count(0x32) == 20
    counts = p.decode_encoder(found[-1].payload)
    assert counts.left == counts.right == round(emu.motion.x_m * 128_000)


def test_never_aborts_on_reset_or_unknown_commands() -> None:
    clock = Clock()
    emu = opened(clock)
    for cmd in (253, 255, 200, p.Cmd.HOSTBAUD, p.Cmd.IOREQUEST):
        send(emu, cmd, 2)
    send(emu, p.Cmd.VEL, b"\x01\x02")  # a string where an int belongs: counted
    assert emu.stats["malformed"] == 1
    assert emu.state == OPEN and len(sips(run_until(emu, clock, clock.t + 0.3))) == 3


def test_config_reply_decodes() -> None:
    emu = opened(Clock(), name="bench1")
    (pk,) = packets(emu.receive(H("FAFB06123B0100133B")))  # CONFIG request (docs/arcos.md §2.6)
    assert pk.type == 0x20
    cfg = p.decode_config(pk.payload)
    assert (cfg.robot_class, cfg.subclass, cfg.name) == ("Pioneer", "p3at-sh", "bench1")
    assert (cfg.sip_cycle, cfg.watchdog, cfg.reset_baud, cfg.host_baud) == (100, 2000, 0, 0)
    assert (cfg.trans_vel_top, cfg.rot_vel_top) == (700, 140)
    assert (cfg.trans_vel_max, cfg.rot_vel_max) == (700, 140)
    assert (cfg.trans_accel, cfg.trans_decel, cfg.rot_accel, cfg.rot_decel) == (300, 600, 100, 100)


# -- fault injection ------------------------------------------------------------------------------


def test_drop_and_corrupt_rates_are_seeded() -> None:
    def faulty_run() -> list[bytes]:
        clock = Clock()
        emu = opened(clock, seed=4)
        emu.drop_rate, emu.corrupt_rate = 0.3, 0.2
        out = drive(emu, clock, clock.t + 200.05)
        assert emu.stats["sips_sent"] == 2000
        assert emu.stats["dropped_out"] + len(out) == 2000
        assert 540 < emu.stats["dropped_out"] < 660  # binomial(2000, 0.3): mean 600, sd 20
        parser = p.PacketParser()
        good = [pk for chunk in out for pk in parser.feed(chunk)]
        corrupted = emu.stats["corrupted_out"]
        assert 200 < corrupted < 360  # binomial(1400, 0.2): mean 280, sd 15
        assert len(good) == len(out) - corrupted  # every corrupted packet is caught
        assert parser.bad_packets >= corrupted
        return out

    assert faulty_run() == faulty_run()  # seeded: the same faults every time


def test_delay_and_silence() -> None:
    clock = Clock()
    emu = opened(clock)
    emu.delay_s = 0.25
    t_open = clock.t
    assert run_until(emu, clock, t_open + 0.3) == []
    clock.t = t_open + 0.35  # the first SIP (due at +0.1) arrives 0.25 s late
    assert len(emu.step()) == 1
    assert emu.next_deadline() == pytest.approx(t_open + 0.4)
    emu.silent = True
    assert run_until(emu, clock, t_open + 2.0) == []
    emu.silent = False
    assert len(run_until(emu, clock, t_open + 3.0)) == 7  # SIPs of 2.1…2.7 s, 0.25 s late
    emu.delay_s = 0.0
    assert len(run_until(emu, clock, t_open + 4.0)) == 10 + 3  # and the 3 still delayed


def test_partial_packet_times_out() -> None:
    clock = Clock()
    emu = ArcosEmulator(clock=clock)
    emu.receive(H("FAFB060B3B"))  # half a VEL
    clock.t += 0.1
    emu.step()
    assert emu.receive(H("FAFB03000000")) == [H("FAFB03000000")]


def test_a_session_left_open_recovers_the_aria_way() -> None:
    """docs/arcos.md §4.1: SYNC0 to an open robot gets SIPs, so ARIA sends CLOSE 1 and resyncs."""
    clock = Clock()
    emu = opened(clock)
    assert send(emu, 0) == []  # PULSE, not SYNC0: no echo
    assert len(sips(run_until(emu, clock, clock.t + 0.1))) == 1
    assert emu.receive(H("FAFB06023B0100033B")) == []  # CLOSE 1
    assert emu.receive(H("FAFB03000000")) == [H("FAFB03000000")]


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.binary(max_size=40),
            st.tuples(st.integers(0, 255), st.integers(-0xFFFF, 0xFFFF)).map(
                lambda c: p.encode_command(*c)
            ),
            st.tuples(st.integers(0, 255), st.binary(max_size=20)).map(
                lambda c: p.encode_command(*c)
            ),
        ),
        max_size=40,
    ),
    st.floats(0.0, 0.5),
)
def test_any_input_is_survived(chunks: list[bytes], dt: float) -> None:
    """Fuzz: whatever arrives, the emulator never raises and only emits valid packets."""
    clock = Clock()
    emu = opened(clock)
    send(emu, p.Cmd.ENABLE, 1)
    out: list[bytes] = []
    for chunk in chunks:
        out += emu.receive(chunk)
        clock.t += dt
        out += emu.step()
    for pk in packets(out):
        assert len(pk.raw) <= 200
        if pk.type in p.SIP_TYPES:
            sip = p.decode_sip(pk.payload, pk.type)
            assert 0 <= sip.x < 0x8000 and -2048 <= sip.th <= 2047
    m = emu.motion
    assert all(math.isfinite(v) for v in (m.x_m, m.y_m, m.heading_rad, m.v_m_s, m.omega_rad_s))
    assert abs(m.v_m_s) <= m.limits.v_top_m_s + 1e-9
    assert abs(m.omega_rad_s) <= m.limits.omega_top_rad_s + 1e-9
