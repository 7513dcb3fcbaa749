"""ARCOS packet framing: checksum, packet building, a resynchronising parser (docs/arcos.md §2–§3).

Pure bytes, no I/O. A packet is ``FA FB count type payload ck_hi ck_lo``; the count covers the type,
the payload and the checksum.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

HEADER = b"\xfa\xfb"
#: the largest packet we emit (docs/arcos.md §2.5: "the spec limits a packet to 200 bytes")
MAX_PACKET_BYTES = 200
#: the smallest legal count byte: a type byte and the two checksum bytes
MIN_COUNT = 3

_WORDS: dict[int, struct.Struct] = {}


def _words(n: int) -> struct.Struct:
    """A cached big-endian struct for ``n`` 16-bit words (the checksum's hot path)."""
    s = _WORDS.get(n)
    if s is None:
        s = _WORDS[n] = struct.Struct(f">{n}H")
    return s


def _checksum_at(buf: bytes | bytearray, start: int, length: int) -> int:
    """The checksum of ``buf[start:start+length]`` without copying it."""
    c: int = sum(_words(length >> 1).unpack_from(buf, start)) & 0xFFFF
    if length & 1:
        # docs/arcos.md §2.2 step 3: the odd trailing byte is XORed, not added
        c ^= buf[start + length - 1]
    return c


def checksum(body: bytes | bytearray) -> int:
    """ARCOS checksum of ``body`` (type byte + arguments): big-endian word sum mod 2^16 (§2.2)."""
    return _checksum_at(body, 0, len(body))


def encode_packet(cmd_or_type: int, payload: bytes = b"") -> bytes:
    """A whole wire packet; raises ValueError if it would exceed 200 bytes (docs/arcos.md §2.5)."""
    if not 0 <= cmd_or_type <= 0xFF:
        raise ValueError(f"command/type {cmd_or_type} does not fit one byte")
    body = bytes((cmd_or_type,)) + bytes(payload)
    total = len(body) + 5
    if total > MAX_PACKET_BYTES:
        raise ValueError(
            f"ARCOS packet of {total} bytes exceeds the {MAX_PACKET_BYTES}-byte limit "
            f"(type {cmd_or_type:#04x}, {len(payload)} payload bytes)"
        )
    return HEADER + bytes((len(body) + 2,)) + body + checksum(body).to_bytes(2, "big")


class Packet(NamedTuple):
    """One checked packet: its type (or command) byte, the payload after it, the raw wire bytes."""

    type: int
    payload: bytes
    raw: bytes


class PacketParser:
    """Turns a byte stream into packets, resynchronising on garbage (docs/arcos.md §3.3).

    Bytes are dropped until ``FA FB`` is at the front. On a bad checksum or a count byte under 3
    only the leading ``FA`` is dropped and the rest rescanned, which recovers ``FA FA FB`` and
    packets hidden inside a corrupt one. ``feed`` never raises; the result does not depend on how
    the stream is split into chunks.
    """

    __slots__ = ("_buf", "bad_packets", "packets", "skipped_bytes")

    def __init__(self) -> None:
        self._buf = b""  # the unconsumed tail: at most one partial packet (< 258 bytes)
        self.skipped_bytes = 0  # bytes thrown away outside any good packet
        self.bad_packets = 0  # headers whose count or checksum was wrong
        self.packets = 0  # good packets returned so far

    @property
    def pending(self) -> int:
        """Bytes buffered while waiting for the rest of a packet."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Packet]:
        """Append ``data`` and return every complete, checked packet now available."""
        # immutable bytes: slicing out a packet is then a single copy (the throughput target)
        buf = self._buf + bytes(data) if self._buf else bytes(data)
        out: list[Packet] = []
        self._buf = buf[self._scan(buf, 0, out) :]
        self.packets += len(out)
        return out

    def drop_partial(self) -> list[Packet]:
        """Give up on a half-received packet (the ~100 ms serial timeout of §3.3) and rescan."""
        buf = self._buf
        if not buf:
            return []
        self.skipped_bytes += 1
        if buf[:2] == HEADER:
            self.bad_packets += 1
        out: list[Packet] = []
        self._buf = buf[self._scan(buf, 1, out) :]
        self.packets += len(out)
        return out

    def _scan(self, buf: bytes, pos: int, out: list[Packet]) -> int:
        """Extract packets from ``buf[pos:]``; return the index of the first unconsumed byte."""
        n = len(buf)
        find = buf.find
        append = out.append
        words = _WORDS
        skipped = bad = 0
        while True:
            i = find(HEADER, pos)
            if i < 0:
                # keep a trailing FA: its FB may be in the next chunk
                keep = n - 1 if n > pos and buf[n - 1] == 0xFA else n
                skipped += keep - pos
                pos = keep
                break
            skipped += i - pos
            pos = i
            if n - pos < 3:
                break
            count = buf[pos + 2]
            end = pos + 3 + count
            if count >= MIN_COUNT:
                if end > n:
                    break
                length = count - 2
                s = words.get(length >> 1) or _words(length >> 1)
                c = sum(s.unpack_from(buf, pos + 3)) & 0xFFFF
                if length & 1:
                    c ^= buf[end - 3]  # §2.2 step 3: the odd trailing byte is XORed, not added
                if c == (buf[end - 2] << 8) | buf[end - 1]:
                    raw = buf[pos:end]
                    append(Packet(raw[3], raw[4:-2], raw))
                    pos = end
                    continue
            bad += 1
            skipped += 1
            pos += 1
        self.skipped_bytes += skipped
        self.bad_packets += bad
        return pos
