"""The ARCOS protocol of the Pioneer 3-AT as bytes (docs/arcos.md): commands, arguments, factors.

Framing and the parser live in ``framing``, server payloads in ``payloads``; both are re-exported
here, so ``drivers.arcos.protocol`` is the one import for clients and the emulator. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from adacov.drivers.arcos.framing import (
    HEADER,
    MAX_PACKET_BYTES,
    Packet,
    PacketParser,
    checksum,
    encode_packet,
)
from adacov.drivers.arcos.payloads import (
    CONFIG_TYPE,
    ENCODER_TYPE,
    IO_TYPE,
    SIP_MOVING,
    SIP_STOPPED,
    SYNC2_TYPE,
    ArcosConfig,
    EncoderCounts,
    IoState,
    Sip,
    decode_config,
    decode_encoder,
    decode_io,
    decode_sip,
    decode_sync2_reply,
    encode_config,
    encode_encoder,
    encode_io,
    encode_sip,
    encode_sync2_reply,
)

ARG_INT = 0x3B  # positive integer: uint16 LE follows
ARG_NINT = 0x1B  # negative integer: uint16 LE *magnitude* follows (not two's complement)
ARG_STR = 0x2B  # string: a length byte, then the bytes, no NUL


class Cmd(IntEnum):
    """Client command numbers (docs/arcos.md §5). Before OPEN, 0/1/2 are SYNC0/SYNC1/SYNC2."""

    PULSE = 0
    SYNC0 = 0
    OPEN = 1
    SYNC1 = 1
    CLOSE = 2
    SYNC2 = 2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    JOYINFO = 17
    CONFIG = 18
    ENCODER = 19
    SETRVDIR = 20
    RVEL = 21
    DCHEAD = 22
    SETRA = 23
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    VEL2 = 32
    GRIPPER = 33
    ADSEL = 35
    GRIPPERVAL = 36
    GRIPPERPACREQUEST = 37
    IOREQUEST = 40
    TTY2 = 42
    GETAUX = 43
    BUMPSTALL = 44
    TCM2 = 45
    JOYDRIVE = 47
    HOSTBAUD = 50
    AUX1BAUD = 51
    AUX2BAUD = 52
    ESTOP = 55
    GYRO = 58
    BATTERYINFO = 62
    REVCOUNT = 88
    DRIFTFACTOR = 89
    SOUNDTOG = 92
    TICKSMM = 93
    SIM_SET_POSE = 224
    SIM_RESET = 225
    SIM_STAT = 237
    SIM_MESSAGE = 238
    SIM_EXIT = 239
    BATTEST = 250
    POWERONLIKE_RESET = 253


class PacketType(IntEnum):
    """Server packet types (docs/arcos.md §6, §7, §8)."""

    SYNC0 = 0x00
    SYNC1 = 0x01
    SYNC2 = SYNC2_TYPE
    CONFIG = CONFIG_TYPE
    SIP_STOPPED = SIP_STOPPED
    SIP_MOVING = SIP_MOVING
    SIMSTAT = 0x62
    ENCODER = ENCODER_TYPE
    GYRO = 0x98
    SERAUX = 0xB0
    SERAUX2 = 0xB8
    IO = IO_TYPE
    RESET_DATA = 0xFE  # controller reset with data: ARIA drops the connection
    RESET = 0xFF  # controller reset: ARIA drops the connection


SIP_TYPES = frozenset((SIP_STOPPED, SIP_MOVING))
#: HOSTBAUD argument -> baud rate (docs/arcos.md §5, command 50)
BAUD_CODES = {0: 9600, 1: 19200, 2: 38400, 3: 57600, 4: 115200}

CommandArg = int | bytes | str | None


def encode_command(cmd: int, arg: CommandArg = None) -> bytes:
    """A client command: no argument, an int (sign byte + uint16 LE magnitude) or a string."""
    if arg is None:
        return encode_packet(cmd)
    if isinstance(arg, bool):
        arg = int(arg)
    if isinstance(arg, int):
        magnitude = abs(arg)
        if magnitude > 0xFFFF:
            raise ValueError(f"integer argument {arg} of command {cmd} exceeds 16 bits")
        sign = ARG_INT if arg >= 0 else ARG_NINT
        return encode_packet(cmd, bytes((sign, magnitude & 0xFF, magnitude >> 8)))
    data = arg.encode("latin-1") if isinstance(arg, str) else bytes(arg)
    if len(data) > 0xFF:
        raise ValueError(f"string argument of {len(data)} bytes does not fit a length byte")
    return encode_packet(cmd, bytes((ARG_STR, len(data))) + data)


def decode_command(packet: Packet | bytes) -> tuple[int, CommandArg]:
    """(command, argument) of a client packet: int for 0x3B/0x1B, bytes for 0x2B, None for none.

    Payloads that fit no argument type (SIM_SET_POSE's three int32, Player's bare 0x3B after SETO)
    come back as the raw payload bytes. Raw wire bytes are checked; ValueError if they are bad.
    """
    if not isinstance(packet, Packet):
        found = PacketParser().feed(packet)
        if len(found) != 1 or found[0].raw != bytes(packet):
            raise ValueError(f"not exactly one valid ARCOS packet: {bytes(packet).hex(' ')}")
        packet = found[0]
    p = packet.payload
    if not p:
        return packet.type, None
    if len(p) == 3 and p[0] in (ARG_INT, ARG_NINT):
        magnitude = p[1] | (p[2] << 8)
        return packet.type, magnitude if p[0] == ARG_INT else -magnitude
    if p[0] == ARG_STR and len(p) >= 2 and len(p) == p[1] + 2:
        return packet.type, p[2:]
    return packet.type, p


def vel2_arg(left: int, right: int) -> int:
    """VEL2's argument from wheel speeds in Vel2Divisor units, ARIA's encoding (docs/arcos.md §5).

    Each byte is clamped to ±127 (+128 does not fit a signed byte); the left byte is high.
    """
    left = max(-127, min(127, left))
    right = max(-127, min(127, right))
    return (left << 8) + (right & 0xFF)


def decode_vel2(arg: int) -> tuple[int, int]:
    """(left, right) from a VEL2 argument, as AMRISim decodes it (right = signed low byte)."""
    v = arg & 0xFFFF
    right = (v & 0xFF) - 0x100 if v & 0x80 else v & 0xFF
    high = v >> 8
    left = high - 0x100 if high & 0x80 else high
    return left, right


@dataclass(frozen=True, slots=True)
class ConvFactors:
    """Raw-unit conversion factors of one robot subclass (docs/arcos.md §9, ARIA's params files)."""

    subclass: str
    dist_mm: float  # DistConvFactor: XPOS/YPOS unit -> mm
    angle_rad: float  # AngleConvFactor: THPOS unit -> rad
    vel_mm_s: float  # VelConvFactor: wheel speed unit -> mm/s
    diff: float  # DiffConvFactor: omega_rad_s = (vR - vL) / 2 * diff
    range_mm: float  # RangeConvFactor: sonar unit -> mm
    vel2_divisor: int  # VEL2 byte unit, mm/s


_ANGLE = 2.0 * math.pi / 4096.0
KNOWN_SUBCLASSES: dict[str, ConvFactors] = {
    "p3at-sh": ConvFactors("p3at-sh", 1.0, _ANGLE, 1.0, 0.0034, 1.0, 20),
    "p3at": ConvFactors("p3at", 0.465, _ANGLE, 1.0, 0.0034, 1.0, 20),
}


def conv_factors(subclass: str) -> ConvFactors:
    """Factors for the subclass a robot reports (ARIA lower-cases it); ValueError if unknown."""
    key = subclass.strip().lower()
    try:
        return KNOWN_SUBCLASSES[key]
    except KeyError:
        known = ", ".join(sorted(KNOWN_SUBCLASSES))
        raise ValueError(
            f"unknown ARCOS robot subclass {subclass!r}: no conversion factors for it "
            f"(known: {known}); ARIA refuses such a robot too"
        ) from None


__all__ = [
    "ARG_INT",
    "ARG_NINT",
    "ARG_STR",
    "BAUD_CODES",
    "HEADER",
    "KNOWN_SUBCLASSES",
    "MAX_PACKET_BYTES",
    "SIP_TYPES",
    "ArcosConfig",
    "Cmd",
    "CommandArg",
    "ConvFactors",
    "EncoderCounts",
    "IoState",
    "Packet",
    "PacketParser",
    "PacketType",
    "Sip",
    "checksum",
    "conv_factors",
    "decode_command",
    "decode_config",
    "decode_encoder",
    "decode_io",
    "decode_sip",
    "decode_sync2_reply",
    "decode_vel2",
    "encode_command",
    "encode_config",
    "encode_encoder",
    "encode_io",
    "encode_packet",
    "encode_sip",
    "encode_sync2_reply",
    "vel2_arg",
]
