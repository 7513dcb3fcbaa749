"""ARCOS protocol module against the wire examples and captured packets of docs/arcos.md §2.6-§7."""

from __future__ import annotations

import math

import pytest

from adacov.drivers.arcos.protocol import (
    ArcosConfig,
    Cmd,
    EncoderCounts,
    IoState,
    Packet,
    PacketParser,
    Sip,
    checksum,
    conv_factors,
    decode_command,
    decode_config,
    decode_encoder,
    decode_io,
    decode_sip,
    decode_sync2_reply,
    decode_vel2,
    encode_command,
    encode_config,
    encode_encoder,
    encode_io,
    encode_packet,
    encode_sip,
    encode_sync2_reply,
    vel2_arg,
)


def wire(text: str) -> bytes:
    return bytes.fromhex(text)


# docs/arcos.md §2.6, every row: (command, argument, bytes on the wire)
VECTORS = [
    (Cmd.PULSE, None, "FA FB 03 00 00 00"),
    (Cmd.SYNC1, None, "FA FB 03 01 00 01"),
    (Cmd.SYNC2, None, "FA FB 03 02 00 02"),
    (Cmd.OPEN, 1, "FA FB 06 01 3B 01 00 02 3B"),
    (Cmd.CLOSE, 1, "FA FB 06 02 3B 01 00 03 3B"),
    (Cmd.ENABLE, 1, "FA FB 06 04 3B 01 00 05 3B"),
    (Cmd.ENABLE, 0, "FA FB 06 04 3B 00 00 04 3B"),
    (Cmd.VEL, 300, "FA FB 06 0B 3B 2C 01 37 3C"),
    (Cmd.VEL, -300, "FA FB 06 0B 1B 2C 01 37 1C"),
    (Cmd.RVEL, -10, "FA FB 06 15 1B 0A 00 1F 1B"),
    (Cmd.SETA, -300, "FA FB 06 05 1B 2C 01 31 1C"),
    (Cmd.MOVE, 1000, "FA FB 06 08 3B E8 03 F0 3E"),
    (Cmd.HEAD, 90, "FA FB 06 0C 3B 5A 00 66 3B"),
    (Cmd.DHEAD, -45, "FA FB 06 0D 1B 2D 00 3A 1B"),
    (Cmd.CONFIG, 1, "FA FB 06 12 3B 01 00 13 3B"),
    (Cmd.ENCODER, 2, "FA FB 06 13 3B 02 00 15 3B"),
    (Cmd.SONAR, 0, "FA FB 06 1C 3B 00 00 1C 3B"),
    (Cmd.STOP, None, "FA FB 03 1D 00 1D"),
    (Cmd.SETO, None, "FA FB 03 07 00 07"),
    (Cmd.ESTOP, None, "FA FB 03 37 00 37"),
    (Cmd.BUMPSTALL, 3, "FA FB 06 2C 3B 03 00 2F 3B"),
    (Cmd.HOSTBAUD, 2, "FA FB 06 32 3B 02 00 34 3B"),
    (Cmd.VEL2, vel2_arg(10, -10), "FA FB 06 20 3B F6 0A 16 45"),
    (Cmd.VEL2, vel2_arg(-10, 10), "FA FB 06 20 1B F6 09 16 24"),
    (Cmd.SAY, bytes([10, 60]), "FA FB 07 0F 2B 02 0A 3C 11 09"),
]


@pytest.mark.parametrize(("cmd", "arg", "expected"), VECTORS)
def test_encode_matches_wire_examples(cmd: int, arg: int | bytes | None, expected: str) -> None:
    assert encode_command(cmd, arg) == wire(expected)


@pytest.mark.parametrize(("cmd", "arg", "expected"), VECTORS)
def test_decode_command_and_parser_accept_wire_examples(
    cmd: int, arg: int | bytes | None, expected: str
) -> None:
    assert decode_command(wire(expected)) == (cmd, arg)
    (packet,) = PacketParser().feed(wire(expected))
    assert packet.raw == wire(expected)


def test_checksum_worked_example_and_odd_length() -> None:
    # §2.2: 0x0B3B + 0x2C01 = 0x373C
    assert checksum(wire("0B 3B 2C 01")) == 0x373C
    # odd length: the trailing byte is XORed into the low byte, not added (0x0102 ^ 0x03)
    assert checksum(wire("01 02 03")) == 0x0101
    # the sum wraps mod 2^16: 0xFFFF + 0x0002 = 0x0001
    assert checksum(wire("FF FF 00 02")) == 0x0001


def test_vel2_round_trip_and_clamp() -> None:
    assert decode_vel2(vel2_arg(10, -10)) == (10, -10)
    assert decode_vel2(vel2_arg(-10, 10)) == (-10, 10)
    assert decode_vel2(vel2_arg(200, -200)) == (127, -127)
    # Player's variant: 0x3B then the raw bytes [right, left]; same decoding
    assert decode_vel2(0x0AF6) == (10, -10)


def test_packet_limits() -> None:
    assert len(encode_packet(0x20, bytes(194))) == 200
    with pytest.raises(ValueError, match="200-byte limit"):
        encode_packet(0x20, bytes(195))
    with pytest.raises(ValueError, match="exceeds 16 bits"):
        encode_command(Cmd.VEL, 70000)


# The SYNC2 reply captured from AMRISim (docs/arcos.md §4.2); checksum by hand, word by word:
#   0241 + 4D52 + 4953 + 696D + 0050 + 696F + 6E65 + 6572 + 0070 + 3361 + 742D + 7368
#   0241+4D52=4F93; +4953=98E6; +696D=1_0253->0253; +0050=02A3; +696F=6C12; +6E65=DA77;
#   +6572=1_3FE9->3FE9; +0070=4059; +3361=73BA; +742D=E7E7; +7368=1_5B4F->5B4F;
#   25 bytes: the odd trailing 00 is XORed into the low byte -> 5B4F, sent 5B 4F.
SYNC2_REPLY = wire(
    "FA FB 1B 02 41 4D 52 49 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 33 61 74 2D 73 68 00 5B 4F"
)


def test_sync2_reply_capture() -> None:
    (packet,) = PacketParser().feed(SYNC2_REPLY)
    assert packet.type == 0x02
    assert decode_sync2_reply(packet.payload) == ("AMRISim", "Pioneer", "p3at-sh")
    assert encode_sync2_reply("AMRISim", "Pioneer", "p3at-sh") == SYNC2_REPLY
    with pytest.raises(ValueError, match="not 3"):
        decode_sync2_reply(b"AMRISim\x00Pioneer\x00")


def captured_sip() -> Sip:
    """The captured AMRISim SIP of docs/arcos.md §6: stopped, motors and sonar on, 16 x 5000 mm."""
    return Sip(
        battery=0x82,
        flags=0x1F,
        sonar=tuple((i, 5000) for i in range(16)),
        digin=0xFF,
        digout=0xFF,
        battery_x10=0x82,
        charge_state=0,
        rotvel=0,
        fault_flags=0,
        latvel=0,
        temperature=-127,
        state_of_charge=0,
    )


def test_captured_sip_layout_and_checksum() -> None:
    raw = encode_sip(captured_sip())
    assert len(raw) == 89 and raw[2] == 0x56
    assert raw[:4] == wire("FA FB 56 32")
    assert raw[23:26] == wire("00 88 13") and raw[26:29] == wire("01 88 13")
    # the checksum measured on the wire (§2.2: "reproduced ... a captured 89-byte AMRISim SIP")
    assert raw[-2:] == wire("E8 2B")
    (packet,) = PacketParser().feed(raw)
    sip = decode_sip(packet.payload, packet.type)
    assert sip == captured_sip()
    assert sip.motors_enabled and not sip.left_stall and sip.temperature == -127


def test_sip_without_sonar_and_short_tail() -> None:
    full = encode_sip(Sip(flags=1, battery_x10=130, charge_state=0, rotvel=430, fault_flags=0,
                          latvel=0, temperature=-128, state_of_charge=0))  # fmt: skip
    assert len(full) == 41  # §0 item 4: 41 bytes with sonar off
    old = Sip(x=0x7FFF, y=0x8001, th=-2048, lvel=-300, rvel=300, stall_bumpers=0x0301)
    raw = encode_sip(old)
    sip = decode_sip(raw[4:-2])
    assert sip == old and sip.rotvel is None and sip.battery_x10 is None
    assert sip.left_stall and sip.right_stall and sip.front_bumpers == 1 and sip.rear_bumpers == 0
    with pytest.raises(ValueError):
        decode_sip(raw[4:10])
    with pytest.raises(ValueError, match="sonar"):
        decode_sip(encode_sip(captured_sip())[4:40])


def test_grip_anport_bytes() -> None:
    sip = decode_sip(encode_sip(Sip(grip_anport=0x0201))[4:-2])
    assert (sip.grip_low, sip.grip_high) == (1, 2)


def amrisim_config() -> ArcosConfig:
    """The AMRISim CONFIG values of docs/arcos.md §7."""
    return ArcosConfig(
        robot_class="Pioneer", subclass="p3at-sh", serial_number="SIM", rot_vel_top=9999,
        trans_vel_top=9999, rot_accel_top=9999, trans_accel_top=9999, pwm_max=400,
        name="AMRISim", sip_cycle=100, front_sonar=1, rear_sonar=1, watchdog=2000,
        rot_vel_max=150, trans_vel_max=3000, rot_accel=100, rot_decel=100, trans_accel=300,
        trans_decel=300, reset_baud=2, firmware_version="S.0", lat_vel_top=9999,
        lat_accel_top=9999,
    )  # fmt: skip


def test_captured_config_layout_and_checksum() -> None:
    raw = encode_config(amrisim_config())
    assert len(raw) == 127 and raw[3] == 0x20  # 121-byte body after the type byte
    assert raw[-2:] == wire("73 82")  # measured checksum of the 127-byte CONFIG packet
    body = raw[4:-2]
    assert body[31:39] == b"AMRISim\x00" and body[90] == 2 and body[100:104] == b"S.0\x00"
    assert int.from_bytes(body[51:53], "little") == 2000
    cfg = decode_config(body)
    assert cfg == amrisim_config()
    # absent trailing fields read as 0, HighTemperatureShutdown as -128 (ARIA)
    assert cfg.config_flags == 0 and cfg.high_temperature_shutdown == -128


def test_config_truncated_and_full() -> None:
    short = decode_config(encode_config(amrisim_config(), last_field="watchdog")[4:-2])
    assert short.watchdog == 2000 and short.trans_vel_max == 0 and short.firmware_version == ""
    full = ArcosConfig(subclass="p3at", high_temperature_shutdown=60, config_flags=0xDEADBEEF,
                       gyro_fw_version=-3, bootloader_version="B1")  # fmt: skip
    raw = encode_config(full, last_field="gyro_fw_version")
    assert len(raw) <= 200
    assert decode_config(raw[4:-2]) == full
    with pytest.raises(ValueError, match="unknown CONFIG field"):
        encode_config(full, last_field="nope")


def test_encoder_and_io() -> None:
    counts = EncoderCounts(left=-123456, right=2**31 - 1)
    raw = encode_encoder(counts)
    assert raw[3] == 0x90 and decode_encoder(raw[4:-2]) == counts
    io = IoState(digin=(0xFF, 0x01), digout=(0x00,), analog=(0, 512, 1023))
    raw = encode_io(io)
    assert raw[4:-2] == wire("02 FF 01 01 00 03 00 00 00 02 FF 03")
    assert decode_io(raw[4:-2]) == io
    with pytest.raises(ValueError):
        decode_io(wire("02 FF 01 01 00 03 00 00"))
    with pytest.raises(ValueError):
        decode_encoder(bytes(7))


def test_decode_command_odd_payloads() -> None:
    # SIM_SET_POSE: 0x3B + three int32 — no standard argument type, raw payload back
    payload = bytes([0x3B]) + (1000).to_bytes(4, "little") * 3
    assert decode_command(Packet(224, payload, b"")) == (224, payload)
    # Player's SETO with a bare 0x3B
    assert decode_command(encode_packet(Cmd.SETO, b"\x3b")) == (Cmd.SETO, b"\x3b")
    with pytest.raises(ValueError, match="not exactly one"):
        decode_command(wire("FA FB 03 00 00 01"))


def test_conv_factors() -> None:
    sh = conv_factors("P3AT-SH")
    assert sh.dist_mm == 1.0 and sh.vel_mm_s == 1.0 and sh.range_mm == 1.0
    assert sh.diff == 0.0034 and sh.angle_rad == pytest.approx(2 * math.pi / 4096)
    assert conv_factors("p3at").dist_mm == 0.465
    with pytest.raises(ValueError, match="unknown ARCOS robot subclass 'p3dx-sh'.*known: p3at"):
        conv_factors("p3dx-sh")
