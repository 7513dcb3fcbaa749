"""The ARCOS connection sequence as ARIA does it (docs/arcos.md §4.1): SYNC0–2, OPEN, CONFIG, baud.

Runs on an open ``Link`` before the reader thread starts (or on the reader thread when it
reconnects). Raises DriverUnavailable with a message that says what did (not) answer.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from adacov.drivers.arcos.link import Link
from adacov.drivers.arcos.protocol import (
    BAUD_CODES,
    SIP_TYPES,
    ArcosConfig,
    Cmd,
    ConvFactors,
    PacketType,
    conv_factors,
    decode_config,
    decode_sync2_reply,
    encode_command,
)
from adacov.drivers.base import DriverUnavailable

SYNC_REPLY_TIMEOUT_S = 1.0  # wait per SYNC try
CONFIG_TIMEOUT_S = 1.0  # wait for the CONFIG packet in all
CONFIG_RETRY_S = 0.2  # re-request CONFIG at most this often
SWITCH_TO_BAUD = 38400  # p3at(-sh).p SwitchToBaudRate
_CLOSE_1 = encode_command(Cmd.CLOSE, 1)
_SYNC = (encode_command(Cmd.SYNC0), encode_command(Cmd.SYNC1), encode_command(Cmd.SYNC2))


@dataclass(frozen=True, slots=True)
class Session:
    """What the handshake learned."""

    name: str
    robot_class: str
    subclass: str  # lower-cased, as ARIA does
    factors: ConvFactors
    config: ArcosConfig | None  # None: the robot never answered CONFIG; defaults apply
    baudrate: int


class _Stopped(Exception):
    """The owner asked to stop while the handshake was waiting."""


def _sleep(stop: threading.Event | None, seconds: float) -> None:
    if stop is None:
        time.sleep(seconds)
    elif stop.wait(seconds):
        raise _Stopped


def sync(link: Link, *, deadline: float, stop: threading.Event | None = None) -> tuple[str, ...]:
    """SYNC0/1/2 with ARIA's retry rules; returns (name, class, subclass) from the SYNC2 reply."""
    if link.is_serial:
        link.write(b"WMS2\r")  # ARIA's radio-modem wake-up; ARCOS skips bytes before FA FB
    link.drain(0.2)
    expected, tries, silent = 0, 0, 0
    while True:
        _check_limits(link, tries, silent)
        if time.monotonic() > deadline:
            raise DriverUnavailable(f"ARCOS handshake on {link.url!r} timed out")
        link.write(_SYNC[expected])
        tries += 1
        reply = _wait_packet(link, SYNC_REPLY_TIMEOUT_S, stop)
        if reply is None:
            silent += 1
            _check_limits(link, tries, silent)
            _dislodge(link, silent)
            expected = 0
            continue
        ptype, payload = reply
        if ptype in SIP_TYPES:
            link.write(_CLOSE_1)  # a robot left open by an earlier session: close, resync
            expected = 0
        elif ptype == PacketType.RESET:
            link.drain(0.1)
            expected, tries, silent = 0, 0, 0
        elif ptype == expected == 2:
            try:
                return decode_sync2_reply(payload)
            except ValueError:
                expected = 0
        elif ptype == expected:
            expected += 1
        else:
            expected = 0


def _check_limits(link: Link, tries: int, silent: int) -> None:
    """ARIA gives up after > 50 tries, > 10 silent ones, or > 5 when every try was silent."""
    if tries > 50 or silent > 10 or (silent > 5 and silent == tries):
        raise DriverUnavailable(
            f"ARCOS robot on {link.url!r} did not complete the SYNC handshake "
            f"({tries} tries, {silent} without any reply)"
        )


def _dislodge(link: Link, silent: int) -> None:
    """ARIA's remedies for a silent robot (§4.1 step 2)."""
    if silent == 2 and link.is_serial:
        original = link.baudrate
        for baud in (9600, 38400, 115200, 19200, 57600):
            link.set_baudrate(baud)
            link.write(_CLOSE_1)
            time.sleep(0.003)
        link.set_baudrate(original)
    if silent > 3:
        link.write(encode_command(Cmd.OPEN, 1))  # synced but not open


def _wait_packet(
    link: Link, timeout_s: float, stop: threading.Event | None, want: int | None = None
) -> tuple[int, bytes] | None:
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        if stop is not None and stop.is_set():
            raise _Stopped
        for _, packet in link.read_packets(min(left, 0.02)):
            if want is None or packet.type == want:
                return packet.type, packet.payload
    return None


def read_config(link: Link, stop: threading.Event | None = None) -> ArcosConfig | None:
    """Request CONFIG and wait up to 1 s, re-requesting every 200 ms (§4.1 step 5)."""
    end = time.monotonic() + CONFIG_TIMEOUT_S
    while (left := end - time.monotonic()) > 0:
        link.write(encode_command(Cmd.CONFIG, 1))
        reply = _wait_packet(link, min(left, CONFIG_RETRY_S), stop, want=PacketType.CONFIG)
        if reply is not None:
            try:
                return decode_config(reply[1])
            except ValueError:
                continue
    return None


def _switch_baud(link: Link, config: ArcosConfig | None, stop: threading.Event | None) -> None:
    """HOSTBAUD to 38400 on a real serial port when CONFIG allows it (§4.1 step 6)."""
    if not link.is_serial or config is None or config.reset_baud != 2:
        return
    if link.baudrate >= SWITCH_TO_BAUD:
        return
    code = {b: c for c, b in BAUD_CODES.items()}[SWITCH_TO_BAUD]
    original = link.baudrate
    link.write(encode_command(Cmd.HOSTBAUD, code))
    time.sleep(0.01)
    link.set_baudrate(SWITCH_TO_BAUD)
    time.sleep(0.01)
    link.reset_input()  # bytes from before the switch must not count as an answer
    end = time.monotonic() + 0.9
    while time.monotonic() < end:
        link.write(encode_command(Cmd.PULSE))
        if _wait_packet(link, 0.1, stop) is not None:
            return
    link.set_baudrate(original)  # nothing at the new rate: ARIA goes back
    link.reset_input()


def connect(
    link: Link, *, timeout_s: float, stop: threading.Event | None = None, switch_baud: bool = True
) -> Session:
    """The whole sequence on an open link: SYNC, identity check, OPEN, CONFIG, baud switch."""
    try:
        name, robot_class, subclass = sync(link, deadline=time.monotonic() + timeout_s, stop=stop)
        subclass = subclass.lower()
        try:
            factors = conv_factors(subclass)
        except ValueError as exc:
            link.write(_CLOSE_1)  # ARIA refuses an unknown subtype the same way
            raise DriverUnavailable(f"ARCOS robot {name!r} on {link.url!r}: {exc}") from exc
        _sleep(stop, 0.1)  # ARIA waits one cycle before OPEN
        link.write(encode_command(Cmd.OPEN, 1))
        config = read_config(link, stop)
        if switch_baud:
            _switch_baud(link, config, stop)
    except _Stopped:
        raise DriverUnavailable(f"ARCOS handshake on {link.url!r} abandoned: closing") from None
    return Session(name, robot_class, subclass, factors, config, link.baudrate)


def limits_from_config(config: ArcosConfig | None) -> dict[str, Any]:
    """SI limits from CONFIG (§7); without CONFIG, ARIA's params-file defaults (§7, last para)."""
    if config is None:
        return {"from_config": False, "v_top_m_s": 1.2, "omega_top_rad_s": math.radians(300),
                "v_max_m_s": 1.2, "omega_max_rad_s": math.radians(300), "accel_m_s2": 1.0,
                "decel_m_s2": 1.0, "alpha_rad_s2": math.radians(100),
                "alpha_decel_rad_s2": math.radians(100), "watchdog_s": None,
                "sip_cycle_s": 0.1}  # fmt: skip
    c = config

    def working(value: int, top: int) -> int:
        # a zero working value means "not reported": fall back to the absolute top
        return min(value or top, top or value)

    return {
        "from_config": True,
        "v_top_m_s": c.trans_vel_top / 1000.0,
        "omega_top_rad_s": math.radians(c.rot_vel_top),
        "v_max_m_s": working(c.trans_vel_max, c.trans_vel_top) / 1000.0,
        "omega_max_rad_s": math.radians(working(c.rot_vel_max, c.rot_vel_top)),
        "accel_m_s2": working(c.trans_accel, c.trans_accel_top) / 1000.0,
        "decel_m_s2": working(c.trans_decel, c.trans_accel_top) / 1000.0,
        "alpha_rad_s2": math.radians(working(c.rot_accel, c.rot_accel_top)),
        "alpha_decel_rad_s2": math.radians(working(c.rot_decel, c.rot_accel_top)),
        "watchdog_s": c.watchdog / 1000.0 if c.watchdog else None,
        "sip_cycle_s": (c.sip_cycle or 100) / 1000.0,
        "autobaud": c.reset_baud,
        "serial_number": c.serial_number,
        "firmware": c.firmware_version,
    }
