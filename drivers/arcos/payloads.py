"""Server payloads in raw ARCOS units: SIP (docs/arcos.md §6), CONFIG (§7), ENCODER/IO (§8), SYNC2.

``decode_*`` take the payload after the type byte and raise ValueError when it is too short;
``encode_*`` return a whole wire packet (for the emulator).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, fields

from adacov.drivers.arcos.framing import encode_packet

SIP_STOPPED = 0x32
SIP_MOVING = 0x33
CONFIG_TYPE = 0x20
ENCODER_TYPE = 0x90
IO_TYPE = 0xF0
SYNC2_TYPE = 0x02

_SIP_HEAD = struct.Struct("<HHhhhBHhHBB")  # fields 1–11
_SIP_MID = struct.Struct("<HBBB")  # fields 13–16
#: optional tail of the SIP (fields 17–25), read only while bytes remain (docs/arcos.md §6)
_SIP_TAIL = (
    ("battery_x10", "<H"),
    ("charge_state", "<B"),
    ("rotvel", "<h"),
    ("fault_flags", "<H"),
    ("latvel", "<h"),
    ("temperature", "<b"),
    ("state_of_charge", "<B"),
    ("uc_time", "<I"),
    ("flags3", "<I"),
)


@dataclass(frozen=True, slots=True)
class Sip:
    """A standard SIP, raw units (mm, 2π/4096 rad, mm/s, 0.1 V, 0.1 deg/s); None = not sent."""

    x: int = 0  # XPOS, only the low 15 bits are valid
    y: int = 0
    th: int = 0  # THPOS, 4096 per turn
    lvel: int = 0
    rvel: int = 0
    battery: int = 130  # 0.1 V, normalised to 12 V
    stall_bumpers: int = 0
    control: int = 0
    flags: int = 0
    compass: int = 0
    sonar: tuple[tuple[int, int], ...] = ()  # (transducer number, range) new this cycle
    grip_anport: int = 0  # raw uint16; byte order disputed (docs/arcos.md §6), see the properties
    analog: int = 0
    digin: int = 0xFF
    digout: int = 0xFF
    battery_x10: int | None = None
    charge_state: int | None = None
    rotvel: int | None = None
    fault_flags: int | None = None
    latvel: int | None = None
    temperature: int | None = None
    state_of_charge: int | None = None
    uc_time: int | None = None
    flags3: int | None = None
    type: int = SIP_STOPPED  # 0x32 stopped, 0x33 moving

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x0001)

    @property
    def left_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def rear_bumpers(self) -> int:
        """Bits 1–7 of STALL_BUMPERS, one per rear bump switch."""
        return (self.stall_bumpers >> 1) & 0x7F

    @property
    def front_bumpers(self) -> int:
        """Bits 9–15 of STALL_BUMPERS, one per front bump switch."""
        return (self.stall_bumpers >> 9) & 0x7F

    @property
    def grip_low(self) -> int:
        """First byte on the wire (AMRISim: gripper state)."""
        return self.grip_anport & 0xFF

    @property
    def grip_high(self) -> int:
        """Second byte on the wire (ARIA's gripper class and Player: gripper state)."""
        return self.grip_anport >> 8


def decode_sip(payload: bytes, packet_type: int = SIP_STOPPED) -> Sip:
    """Decode a standard SIP payload (the bytes after the 0x32/0x33 type byte)."""
    if len(payload) < _SIP_HEAD.size:
        raise ValueError(f"SIP of {len(payload)} bytes is shorter than {_SIP_HEAD.size}")
    head = _SIP_HEAD.unpack_from(payload, 0)
    n_sonar = head[10]
    pos = _SIP_HEAD.size
    end_sonar = pos + 3 * n_sonar
    if len(payload) < end_sonar + _SIP_MID.size:
        raise ValueError(f"SIP of {len(payload)} bytes is too short for {n_sonar} sonar readings")
    sonar = tuple(
        (payload[i], payload[i + 1] | (payload[i + 2] << 8)) for i in range(pos, end_sonar, 3)
    )
    grip, analog, digin, digout = _SIP_MID.unpack_from(payload, end_sonar)
    pos = end_sonar + _SIP_MID.size
    tail: list[int | None] = [None] * len(_SIP_TAIL)
    for k, (_, fmt) in enumerate(_SIP_TAIL):
        size = struct.calcsize(fmt)
        if len(payload) < pos + size:
            break
        (tail[k],) = struct.unpack_from(fmt, payload, pos)
        pos += size
    x, y, th, lvel, rvel, battery, stall, control, flags, compass, _ = head
    b_x10, charge, rotvel, faults, latvel, temp, soc, uc_time, flags3 = tail
    return Sip(
        x, y, th, lvel, rvel, battery, stall, control, flags, compass, sonar, grip, analog, digin,
        digout, b_x10, charge, rotvel, faults, latvel, temp, soc, uc_time, flags3, packet_type,
    )  # fmt: skip


def encode_sip(sip: Sip) -> bytes:
    """The wire packet for ``sip``; the optional tail is sent up to the first None field."""
    n = len(sip.sonar)
    head = (sip.x & 0xFFFF, sip.y & 0xFFFF, sip.th, sip.lvel, sip.rvel, sip.battery)
    parts = [
        _SIP_HEAD.pack(*head, sip.stall_bumpers, sip.control, sip.flags, sip.compass, n),
        b"".join(struct.pack("<BH", num, rng) for num, rng in sip.sonar),
        _SIP_MID.pack(sip.grip_anport, sip.analog, sip.digin, sip.digout),
    ]
    for name, fmt in _SIP_TAIL:
        value = getattr(sip, name)
        if value is None:
            break
        parts.append(struct.pack(fmt, value))
    return encode_packet(sip.type, b"".join(parts))


def _num(fmt: str, default: int = 0) -> int:
    """A numeric CONFIG field; its little-endian struct format rides in the field metadata."""
    return field(default=default, metadata={"fmt": fmt})


def _str() -> str:
    """A NUL-terminated string CONFIG field."""
    return field(default="", metadata={"fmt": "s"})


@dataclass(frozen=True, slots=True)
class ArcosConfig:
    """The CONFIG packet (type 0x20) in ARIA's reading order; absent trailing fields are 0."""

    robot_class: str = _str()
    subclass: str = _str()
    serial_number: str = _str()
    reserved: int = _num("B")
    rot_vel_top: int = _num("H")
    trans_vel_top: int = _num("H")
    rot_accel_top: int = _num("H")
    trans_accel_top: int = _num("H")
    pwm_max: int = _num("H")
    name: str = _str()
    sip_cycle: int = _num("B")
    host_baud: int = _num("B")
    aux1_baud: int = _num("B")
    has_gripper: int = _num("H")
    front_sonar: int = _num("H")
    rear_sonar: int = _num("B")
    low_battery: int = _num("H")
    rev_count: int = _num("H")
    watchdog: int = _num("H")
    normal_mpacs: int = _num("B")
    stall_val: int = _num("H")
    stall_count: int = _num("H")
    joy_vel: int = _num("H")
    joy_rot_vel: int = _num("H")
    rot_vel_max: int = _num("H")
    trans_vel_max: int = _num("H")
    rot_accel: int = _num("H")
    rot_decel: int = _num("H")
    rot_kp: int = _num("H")
    rot_kv: int = _num("H")
    rot_ki: int = _num("H")
    trans_accel: int = _num("H")
    trans_decel: int = _num("H")
    trans_kp: int = _num("H")
    trans_kv: int = _num("H")
    trans_ki: int = _num("H")
    front_bumps: int = _num("B")
    rear_bumps: int = _num("B")
    has_charger: int = _num("B")
    sonar_cycle: int = _num("B")
    reset_baud: int = _num("B")  # autobaud: 2 = may switch baud
    gyro_type: int = _num("B")
    drift_factor: int = _num("h")
    aux2_baud: int = _num("B")
    aux3_baud: int = _num("B")
    ticks_mm: int = _num("H")
    shutdown_voltage: int = _num("H")
    firmware_version: str = _str()
    gyro_cw: int = _num("H")
    gyro_ccw: int = _num("H")
    kinematics_delay: int = _num("B")
    lat_vel_top: int = _num("H")
    lat_accel_top: int = _num("H")
    lat_vel_max: int = _num("H")
    lat_accel: int = _num("H")
    lat_decel: int = _num("H")
    powerbot_charge_threshold: int = _num("H")  # AMRISim ends here
    pdb_port: int = _num("B")
    gyro_rate_limit: int = _num("H")
    high_temperature_shutdown: int = _num("b", -128)
    power_bits: int = _num("H")
    battery_type: int = _num("B")
    state_of_charge_low: int = _num("H")
    state_of_charge_shutdown: int = _num("H")
    bootloader_version: str = _str()
    config_flags: int = _num("I")
    gyro_fw_version: int = _num("h")


_CONFIG_FIELDS = tuple((f.name, f.metadata["fmt"]) for f in fields(ArcosConfig))
#: the last field AMRISim sends; ``encode_config`` stops here unless asked for the whole packet
AMRISIM_LAST_FIELD = "powerbot_charge_threshold"


def decode_config(payload: bytes) -> ArcosConfig:
    """Decode a CONFIG payload, reading fields while bytes remain (ARIA's behaviour)."""
    values: dict[str, int | str] = {}
    pos = 0
    n = len(payload)
    for name, fmt in _CONFIG_FIELDS:
        if pos >= n:
            break
        if fmt == "s":
            end = payload.find(b"\x00", pos)
            end = n if end < 0 else end
            values[name] = payload[pos:end].decode("latin-1")
            pos = end + 1
            continue
        size = struct.calcsize(fmt)
        if pos + size > n:
            break
        (values[name],) = struct.unpack_from("<" + fmt, payload, pos)
        pos += size
    return ArcosConfig(**values)  # type: ignore[arg-type]  # names come from fields()


def encode_config(config: ArcosConfig, *, last_field: str = AMRISIM_LAST_FIELD) -> bytes:
    """The CONFIG wire packet, fields up to and including ``last_field``."""
    parts: list[bytes] = []
    for name, fmt in _CONFIG_FIELDS:
        value = getattr(config, name)
        if fmt == "s":
            parts.append(str(value).encode("latin-1") + b"\x00")
        else:
            parts.append(struct.pack("<" + fmt, value))
        if name == last_field:
            break
    else:
        if last_field not in dict(_CONFIG_FIELDS):
            raise ValueError(f"unknown CONFIG field {last_field!r}")
    return encode_packet(CONFIG_TYPE, b"".join(parts))


@dataclass(frozen=True, slots=True)
class EncoderCounts:
    """ENCODER packet (0x90): cumulative ticks per wheel."""

    left: int
    right: int


def decode_encoder(payload: bytes) -> EncoderCounts:
    if len(payload) < 8:
        raise ValueError(f"ENCODER packet of {len(payload)} bytes, expected 8")
    return EncoderCounts(*struct.unpack_from("<ii", payload, 0))


def encode_encoder(counts: EncoderCounts) -> bytes:
    return encode_packet(ENCODER_TYPE, struct.pack("<ii", counts.left, counts.right))


@dataclass(frozen=True, slots=True)
class IoState:
    """IO packet (0xF0): digital inputs, digital outputs and analog values (raw)."""

    digin: tuple[int, ...]
    digout: tuple[int, ...]
    analog: tuple[int, ...]


def decode_io(payload: bytes) -> IoState:
    groups: list[tuple[int, ...]] = []
    pos = 0
    for width in (1, 1, 2):
        if pos >= len(payload):
            raise ValueError("IO packet truncated before a count byte")
        n = payload[pos]
        pos += 1
        if pos + n * width > len(payload):
            raise ValueError(f"IO packet truncated: {n} values of {width} bytes announced")
        groups.append(struct.unpack_from(f"<{n}{'B' if width == 1 else 'H'}", payload, pos))
        pos += n * width
    return IoState(*groups)


def encode_io(io: IoState) -> bytes:
    body = bytes((len(io.digin), *io.digin, len(io.digout), *io.digout, len(io.analog)))
    return encode_packet(IO_TYPE, body + struct.pack(f"<{len(io.analog)}H", *io.analog))


def encode_sync2_reply(name: str, cls: str, subclass: str) -> bytes:
    """The SYNC2 reply: three NUL-terminated strings (docs/arcos.md §4.2)."""
    body = b"".join(s.encode("latin-1") + b"\x00" for s in (name, cls, subclass))
    return encode_packet(SYNC2_TYPE, body)


def decode_sync2_reply(payload: bytes) -> tuple[str, str, str]:
    """(name, class, subclass) from a SYNC2 reply payload; ValueError if fewer than three."""
    parts = payload.split(b"\x00")
    if len(parts) < 4:
        raise ValueError(f"SYNC2 reply holds {len(parts) - 1} NUL-terminated strings, not 3")
    name, cls, subclass = (p.decode("latin-1") for p in parts[:3])
    return name, cls, subclass
