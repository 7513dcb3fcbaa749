"""Helpers shared by the ARCOS emulator tests: an injected clock and packet plumbing."""

from __future__ import annotations

from adacov.drivers.arcos import protocol as p
from adacov.drivers.arcos.emulator import OPEN, ArcosEmulator


class Clock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def arcos_checksum(body: bytes) -> int:
    """docs/arcos.md §2.2 written out again, independently of the protocol module."""
    c = 0
    for i in range(0, len(body) - 1, 2):
        c = (c + (body[i] << 8 | body[i + 1])) & 0xFFFF
    if len(body) % 2:
        c ^= body[-1]
    return c


def packets(out: list[bytes]) -> list[p.Packet]:
    parser = p.PacketParser()
    found = [pk for chunk in out for pk in parser.feed(chunk)]
    assert parser.bad_packets == 0
    return found


def sips(out: list[bytes]) -> list[p.Sip]:
    return [p.decode_sip(pk.payload, pk.type) for pk in packets(out) if pk.type in p.SIP_TYPES]


def opened(clock: Clock, **kwargs: object) -> ArcosEmulator:
    emu = ArcosEmulator(clock=clock, **kwargs)  # type: ignore[arg-type]
    for cmd in (0, 1, 2):
        emu.receive(p.encode_command(cmd))
    emu.receive(p.encode_command(p.Cmd.OPEN, 1))
    assert emu.state == OPEN
    return emu


def run_until(emu: ArcosEmulator, clock: Clock, t_end: float, dt: float = 0.1) -> list[bytes]:
    out: list[bytes] = []
    while clock.t < t_end - 1e-9:
        clock.t = min(t_end, clock.t + dt)
        out += emu.step()
    return out


def send(emu: ArcosEmulator, cmd: int, arg: p.CommandArg = None) -> list[bytes]:
    return emu.receive(p.encode_command(cmd, arg))


def drive(emu: ArcosEmulator, clock: Clock, t_end: float) -> list[bytes]:
    """Run to ``t_end`` with a PULSE every 0.4 s, as a client keeps the watchdog fed."""
    out: list[bytes] = []
    while clock.t < t_end - 1e-9:
        out += run_until(emu, clock, min(t_end, clock.t + 0.4))
        out += send(emu, p.Cmd.PULSE)
    return out
