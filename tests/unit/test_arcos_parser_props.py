"""Property tests of the ARCOS parser (docs/arcos.md §3.3): garbage, splits, damage."""

from __future__ import annotations

from hypothesis import assume, given, settings
from hypothesis import strategies as st

from adacov.drivers.arcos.protocol import Packet, PacketParser, checksum, encode_packet

# per test, not a loaded profile: a profile would change every other file's hypothesis settings
PROPS = settings(max_examples=300, deadline=None)

packets = st.builds(
    encode_packet, st.integers(0, 255), st.binary(min_size=0, max_size=60)
)  # any type byte, any payload: the parser must not care what is inside
garbage = st.binary(max_size=80)


def feed_in_chunks(data: bytes, cuts: list[int]) -> tuple[list[Packet], PacketParser]:
    parser = PacketParser()
    out: list[Packet] = []
    bounds = [0, *sorted(c % (len(data) + 1) for c in cuts), len(data)]
    for a, b in zip(bounds, bounds[1:], strict=False):
        out += parser.feed(data[a:b])
    return out, parser


def flush(parser: PacketParser) -> list[Packet]:
    """What a serial timeout does: give up half-received packets until nothing is pending."""
    out: list[Packet] = []
    while parser.pending:
        out += parser.drop_partial()
    return out


def is_subsequence(needles: list[bytes], hay: list[bytes]) -> bool:
    it = iter(hay)
    return all(any(n == h for h in it) for n in needles)


def overlapping_frame(stream: bytes, start: int) -> bool:
    """Does a checksum-valid frame begin before ``start`` and end after it?

    Then the bytes really are ambiguous (e.g. a truncated packet whose missing last byte happens to
    equal the next packet's FA) and no parser can both accept that frame and keep the next one.
    """
    for i in range(start):
        if stream[i : i + 2] == b"\xfa\xfb" and i + 2 < len(stream):
            end = i + 3 + stream[i + 2]
            if stream[i + 2] >= 3 and start < end <= len(stream):
                body = stream[i + 3 : end - 2]
                if checksum(body) == int.from_bytes(stream[end - 2 : end], "big"):
                    return True
    return False


def valid(packet: Packet) -> bool:
    raw = packet.raw
    body = raw[3:-2]
    return (
        raw[:2] == b"\xfa\xfb"
        and raw[2] == len(raw) - 3 >= 3
        and checksum(body) == int.from_bytes(raw[-2:], "big")
        and (packet.type, packet.payload) == (body[0], body[1:])
    )


@PROPS
@given(st.binary(max_size=2000), st.lists(st.integers(0, 4000), max_size=20))
def test_random_bytes_never_raise_and_account_for_every_byte(data: bytes, cuts: list[int]) -> None:
    out, parser = feed_in_chunks(data, cuts)
    assert all(valid(p) for p in out)
    consumed = sum(len(p.raw) for p in out)
    assert consumed + parser.skipped_bytes + parser.pending == len(data)
    out += flush(parser)
    assert sum(len(p.raw) for p in out) + parser.skipped_bytes == len(data)


@PROPS
@given(st.lists(st.one_of(packets, garbage), max_size=12), st.lists(st.integers(), max_size=30))
def test_split_points_do_not_change_the_result(parts: list[bytes], cuts: list[int]) -> None:
    data = b"".join(parts)
    whole = PacketParser().feed(data)
    chunked, _ = feed_in_chunks(data, cuts)
    assert chunked == whole
    one_by_one = PacketParser()
    assert [p for i in range(len(data)) for p in one_by_one.feed(data[i : i + 1])] == whole


@PROPS
@given(garbage, st.lists(packets, min_size=1, max_size=5), st.lists(st.integers(), max_size=8))
def test_valid_packets_after_garbage_are_never_lost(
    junk: bytes, good: list[bytes], cuts: list[int]
) -> None:
    assume(not overlapping_frame(junk + b"".join(good), len(junk)))
    out, parser = feed_in_chunks(junk + b"".join(good), cuts)
    out += flush(parser)
    assert [p.raw for p in out[len(out) - len(good) :]] == good


@PROPS
@given(st.lists(packets, min_size=1, max_size=5), st.integers(1, 3))
def test_fa_fa_fb_prefix(good: list[bytes], extra_fa: int) -> None:
    out = PacketParser().feed(b"\xfa" * extra_fa + b"".join(good))
    assert [p.raw for p in out] == good


@PROPS
@given(
    st.lists(st.tuples(packets, st.booleans(), st.integers(1, 0xFFFF)), min_size=1, max_size=8),
    st.lists(st.integers(), max_size=10),
)
def test_corrupted_checksums_drop_only_their_packet(
    items: list[tuple[bytes, bool, int]], cuts: list[int]
) -> None:
    stream = b""
    intact: list[bytes] = []
    for raw, corrupt, flip in items:
        if corrupt:
            bad_ck = (int.from_bytes(raw[-2:], "big") ^ flip).to_bytes(2, "big")
            stream += raw[:-2] + bad_ck
        else:
            stream += raw
            intact.append(raw)
    out, parser = feed_in_chunks(stream, cuts)
    out += flush(parser)
    assert is_subsequence(intact, [p.raw for p in out])
    assert parser.bad_packets >= sum(1 for _, corrupt, _ in items if corrupt)


@PROPS
@given(packets, st.data(), st.lists(packets, min_size=1, max_size=4))
def test_truncated_packet_then_valid_ones(first: bytes, data: st.DataObject, good: list) -> None:
    cut = data.draw(st.integers(1, len(first) - 1))
    assume(not overlapping_frame(first[:cut] + b"".join(good), cut))
    out, parser = feed_in_chunks(first[:cut] + b"".join(good), [])
    out += flush(parser)
    assert [p.raw for p in out[len(out) - len(good) :]] == good


def test_count_below_three_is_rejected_and_rescanned() -> None:
    good = encode_packet(0, b"")
    parser = PacketParser()
    out = parser.feed(b"\xfa\xfb\x02\x00\x00" + good + b"\xfa\xfb\x00" + good)
    assert [p.raw for p in out] == [good, good]
    assert parser.bad_packets == 2


def test_count_255_is_accepted() -> None:
    body = bytes((0x99,)) + bytes(range(252))
    raw = b"\xfa\xfb\xff" + body + checksum(body).to_bytes(2, "big")
    (packet,) = PacketParser().feed(raw)
    assert packet.type == 0x99 and len(packet.payload) == 252 and len(raw) == 258


def test_corrupt_packet_hiding_a_valid_one() -> None:
    inner = encode_packet(0x32, b"\x01\x02")
    outer = bytearray(encode_packet(0x20, b"\x00" + inner + b"\x00"))
    outer[-1] ^= 0xFF
    parser = PacketParser()
    assert [p.raw for p in parser.feed(bytes(outer))] == [inner]
    assert parser.bad_packets == 1


def test_overlapping_frame_detects_the_one_real_ambiguity() -> None:
    # a truncated "FA FB 03 FA 00 | FA" whose missing last byte equals the next packet's FA:
    # the bytes form a valid frame, so the next packet cannot be kept (the assume() above)
    good = encode_packet(0, b"")
    stream = encode_packet(0xFA, b"")[:5] + good
    assert overlapping_frame(stream, 5)
    assert [p.raw for p in PacketParser().feed(stream)] == [stream[:6]]
    assert not overlapping_frame(b"\x00\x12\x34" + good, 3)
