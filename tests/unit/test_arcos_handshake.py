"""The ARCOS handshake rules of docs/arcos.md §4.1 against a scripted fake link (no real time)."""

from __future__ import annotations

import math
from collections.abc import Callable
from types import SimpleNamespace

import pytest

from adacov.drivers.arcos import handshake
from adacov.drivers.arcos.client import limits_from_config
from adacov.drivers.arcos.link import is_pty
from adacov.drivers.arcos.protocol import (
    ArcosConfig,
    Cmd,
    Packet,
    PacketParser,
    Sip,
    decode_command,
    encode_command,
    encode_config,
    encode_packet,
    encode_sip,
    encode_sync2_reply,
)
from adacov.drivers.base import DriverUnavailable

Reply = Callable[[int, "FakeLink"], list[bytes]]


class FakeClock:
    """The handshake's monotonic clock: time passes only while the link is waited on."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(seconds, 0.0)


CLOCK = FakeClock()


class FakeLink:
    """Answers each command packet written with what ``reply(cmd, link)`` returns; a read with
    nothing to deliver waits ``wait_s`` on the fake clock."""

    def __init__(self, reply: Reply, *, is_serial: bool = False, baudrate: int = 9600) -> None:
        self.reply = reply
        self.is_serial = is_serial
        self.baudrate = baudrate
        self.url = "fake://"
        self.sent: list[tuple[int, object, int]] = []  # (command, argument, baud it went out at)
        self.raw: list[bytes] = []
        self._rx: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.raw.append(data)
        for packet in PacketParser().feed(data):
            cmd, arg = decode_command(packet)
            self.sent.append((cmd, arg, self.baudrate))
            self._rx += self.reply(cmd, self)

    def read_packets(self, wait_s: float) -> list[tuple[float, Packet]]:
        rx, self._rx = self._rx, []
        if not rx:
            CLOCK.sleep(wait_s)
        return [(CLOCK.t, p) for p in PacketParser().feed(b"".join(rx))]

    def drain(self, duration_s: float) -> int:
        n = len(self.read_packets(0.0))
        return n

    def set_baudrate(self, baudrate: int) -> None:
        self.baudrate = baudrate

    def reset_input(self) -> None:
        self._rx = []


def robot(subclass: str = "p3at-sh", config: ArcosConfig | None = None) -> Reply:
    """A well-behaved ARCOS server: echoes SYNC0/1, identity on SYNC2, then SIPs and CONFIG."""
    state = {"next_sync": 0, "open": False}
    sip = encode_sip(Sip())

    def reply(cmd: int, link: FakeLink) -> list[bytes]:
        if state["open"]:
            return [encode_config(config)] if cmd == Cmd.CONFIG and config else [sip]
        if cmd == state["next_sync"] == 2:
            state["next_sync"] = 3
            return [encode_sync2_reply("bot", "Pioneer", subclass)]
        if cmd == Cmd.OPEN and state["next_sync"] == 3:
            state["open"] = True
            return []
        if cmd in (0, 1):
            state["next_sync"] = 1 if cmd == 0 else 2 if state["next_sync"] == 1 else 0
            return [encode_packet(cmd)] if state["next_sync"] else []
        state["next_sync"] = 0
        return []

    return reply


@pytest.fixture(autouse=True)
def fast(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(handshake, "SYNC_REPLY_TIMEOUT_S", 0.002)
    monkeypatch.setattr(handshake, "CONFIG_TIMEOUT_S", 0.01)
    monkeypatch.setattr(handshake, "CONFIG_RETRY_S", 0.002)
    monkeypatch.setattr(handshake, "_sleep", lambda stop, s: CLOCK.sleep(s))
    # no wall clock: a loaded machine cannot squeeze the retries out of the timeouts
    monkeypatch.setattr(handshake, "time", SimpleNamespace(monotonic=CLOCK, sleep=CLOCK.sleep))


def commands(link: FakeLink) -> list[tuple[int, object]]:
    return [(c, a) for c, a, _ in link.sent]


def test_full_sequence_on_a_socket() -> None:
    cfg = ArcosConfig(subclass="p3at-sh", trans_vel_max=700, reset_baud=2)
    link = FakeLink(robot(config=cfg))
    session = handshake.connect(link, timeout_s=1.0)  # type: ignore[arg-type]
    assert (session.name, session.robot_class, session.subclass) == ("bot", "Pioneer", "p3at-sh")
    assert session.config == cfg and session.factors.dist_mm == 1.0
    assert commands(link) == [(0, None), (1, None), (2, None), (Cmd.OPEN, 1), (Cmd.CONFIG, 1)]
    assert b"WMS2\r" not in link.raw  # not a serial line: no modem wake-up, no HOSTBAUD


def test_serial_sends_wms2_and_switches_baud_when_config_allows() -> None:
    cfg = ArcosConfig(reset_baud=2)
    link = FakeLink(robot(config=cfg), is_serial=True)
    session = handshake.connect(link, timeout_s=1.0)  # type: ignore[arg-type]
    assert link.raw[0] == b"WMS2\r"
    hostbaud = [i for i, (c, a, _) in enumerate(link.sent) if c == Cmd.HOSTBAUD]
    assert len(hostbaud) == 1 and link.sent[hostbaud[0]] == (Cmd.HOSTBAUD, 2, 9600)
    assert session.baudrate == 38400 == link.baudrate


def test_baud_switch_falls_back_when_nothing_answers_at_the_new_rate() -> None:
    inner = robot(config=ArcosConfig(reset_baud=2))

    def reply(cmd: int, link: FakeLink) -> list[bytes]:
        return [] if link.baudrate == 38400 else inner(cmd, link)

    link = FakeLink(reply, is_serial=True)
    session = handshake.connect(link, timeout_s=3.0)  # type: ignore[arg-type]
    assert session.baudrate == 9600 == link.baudrate
    assert any(c == Cmd.PULSE and b == 38400 for c, _, b in link.sent)


def test_no_baud_switch_without_autobaud() -> None:
    link = FakeLink(robot(config=ArcosConfig(reset_baud=0)), is_serial=True)
    handshake.connect(link, timeout_s=1.0)  # type: ignore[arg-type]
    assert all(c != Cmd.HOSTBAUD for c, _, _ in link.sent)


def test_robot_left_open_gets_close_then_resync() -> None:
    state = {"open": True}
    sip = encode_sip(Sip())
    inner = robot()

    def reply(cmd: int, link: FakeLink) -> list[bytes]:
        if state["open"]:
            if cmd == Cmd.CLOSE:
                state["open"] = False
                return []
            return [sip]  # an open robot answers SYNC0 (= PULSE) with nothing but SIPs
        return inner(cmd, link)

    link = FakeLink(reply)
    handshake.connect(link, timeout_s=1.0)  # type: ignore[arg-type]
    assert commands(link)[:3] == [(0, None), (Cmd.CLOSE, 1), (0, None)]


def test_silent_robot_retry_limits_and_dislodging() -> None:
    link = FakeLink(lambda cmd, link: [], is_serial=True)
    with pytest.raises(DriverUnavailable, match=r"6 tries, 6 without any reply"):
        handshake.sync(link, deadline=math.inf)  # type: ignore[arg-type]
    # second silent try: CLOSE 1 at every baud ARIA tries, then back to 9600
    closes = [b for c, a, b in link.sent if c == Cmd.CLOSE]
    assert closes == [9600, 38400, 115200, 19200, 57600] and link.baudrate == 9600
    # more than 3 silent tries: OPEN 1 to dislodge a robot synced but not open
    assert sum(1 for c, a, _ in link.sent if (c, a) == (Cmd.OPEN, 1)) == 2


def test_wrong_reply_restarts_from_sync0() -> None:
    answers = iter([[encode_packet(1)]])  # SYNC0 answered with a SYNC1 reply
    inner = robot()

    def reply(cmd: int, link: FakeLink) -> list[bytes]:
        normal = inner(cmd, link)
        return next(answers, normal)

    link = FakeLink(reply)
    handshake.sync(link, deadline=math.inf)  # type: ignore[arg-type]
    # SYNC0 -> type 1 (wrong) -> SYNC0 again -> 0 -> SYNC1 -> 1 -> SYNC2
    assert [c for c, _, _ in link.sent][:4] == [0, 0, 1, 2]


def test_unknown_subclass_closes_and_raises() -> None:
    link = FakeLink(robot(subclass="Amigo-SH"))
    with pytest.raises(DriverUnavailable, match="unknown ARCOS robot subclass 'amigo-sh'"):
        handshake.connect(link, timeout_s=1.0)  # type: ignore[arg-type]
    assert commands(link)[-1] == (Cmd.CLOSE, 1)
    assert (Cmd.OPEN, 1) not in commands(link)


def test_missing_config_is_rerequested_then_defaults() -> None:
    link = FakeLink(robot(config=None))
    session = handshake.connect(link, timeout_s=1.0)  # type: ignore[arg-type]
    assert session.config is None
    assert sum(1 for c, _ in commands(link) if c == Cmd.CONFIG) >= 2
    limits = limits_from_config(None)
    # ARIA without CONFIG: MaxVelocity 1200 mm/s, MaxRVelocity 300 deg/s (docs/arcos.md §7)
    assert limits["v_max_m_s"] == 1.2 and limits["omega_max_rad_s"] == pytest.approx(
        math.radians(300)
    )


def test_limits_from_config_use_working_values_under_the_tops() -> None:
    cfg = ArcosConfig(trans_vel_top=1500, trans_vel_max=0, rot_vel_top=300, rot_vel_max=150,
                      trans_accel=300, trans_decel=600, trans_accel_top=1000,
                      watchdog=2000)  # fmt: skip
    limits = limits_from_config(cfg)
    assert limits["v_max_m_s"] == 1.5  # TransVelMax 0 = not reported: the top applies
    assert limits["omega_max_rad_s"] == pytest.approx(math.radians(150))
    assert (limits["accel_m_s2"], limits["decel_m_s2"]) == (0.3, 0.6)
    assert limits["watchdog_s"] == 2.0


def test_is_pty(tmp_path: object) -> None:
    import os

    master, slave = os.openpty()
    try:
        assert is_pty(os.ttyname(slave))
    finally:
        os.close(master)
        os.close(slave)
    assert not is_pty("/dev/null") and not is_pty("/nonexistent")


def test_wire_of_commands_the_handshake_sends() -> None:
    # the packets ARIA sends, as docs/arcos.md §2.6 lists them
    assert encode_command(Cmd.CLOSE, 1).hex(" ") == "fa fb 06 02 3b 01 00 03 3b"
    assert encode_command(Cmd.HOSTBAUD, 2).hex(" ") == "fa fb 06 32 3b 02 00 34 3b"
