"""``adacov bench arcos``: ARCOS parser throughput and the client's per-tick cost (issue 3 targets).

The SIP stream is recorded from the emulator core on an injected clock (89-byte SIPs with 16
sonar, the AMRISim size); the tick cost is drive() + read() against an in-process emulator.
"""

from __future__ import annotations

import statistics
import time
from typing import Any


def record_sip_stream(n_sips: int) -> bytes:
    """What a P3-AT with sonar on sends while driving: ``n_sips`` SIPs of 89 bytes."""
    from adacov.drivers.arcos.emulator import ArcosEmulator
    from adacov.drivers.arcos.protocol import Cmd, encode_command

    now = [0.0]
    emu = ArcosEmulator(clock=lambda: now[0], sonar=True)
    out: list[bytes] = []
    for cmd in (Cmd.SYNC0, Cmd.SYNC1, Cmd.SYNC2):
        out += emu.receive(encode_command(cmd))
    start = encode_command(Cmd.OPEN, 1) + encode_command(Cmd.ENABLE, 1)
    out += emu.receive(start + encode_command(Cmd.RVEL, 10))
    drive = encode_command(Cmd.VEL, 300)
    out.clear()  # keep only what comes after OPEN: the SIP stream
    for k in range(1, n_sips + 1):
        now[0] = k * emu.sip_period_s
        if k % 4 == 1:
            out += emu.receive(drive)
        out += emu.step()
    return b"".join(out)


def parser_throughput(stream: bytes, chunk: int, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` MB/s of PacketParser.feed over ``stream`` in ``chunk``-byte reads."""
    from adacov.drivers.arcos.protocol import PacketParser

    chunks = [stream[i : i + chunk] for i in range(0, len(stream), chunk)]
    rates = []
    packets = 0
    for _ in range(repeats):
        parser = PacketParser()
        t0 = time.perf_counter()
        for c in chunks:
            packets = len(parser.feed(c)) + packets
        rates.append(len(stream) / (time.perf_counter() - t0) / 1e6)
        if parser.bad_packets:
            raise RuntimeError("the recorded stream has bad packets")
    return {"mb_s": max(rates), "median_mb_s": statistics.median(rates), "chunk": chunk}


def tick_cost(n_ticks: int) -> dict[str, float]:
    """drive() + read() per control tick against the emulator on a pty (the robot's code path)."""
    from adacov.drivers.arcos.client import ArcosBase
    from adacov.drivers.arcos.emulator import PtyServer

    with PtyServer() as server, ArcosBase(port=server.path) as base:
        deadline = time.monotonic() + 2.0
        while base.status.last_sip is None and time.monotonic() < deadline:
            time.sleep(0.01)
        samples = []
        for i in range(n_ticks):
            t0 = time.perf_counter()
            base.drive(0.05 if i % 2 else -0.05, 0.0)
            base.read()
            samples.append((time.perf_counter() - t0) * 1e3)
        base.stop()
    samples.sort()
    return {
        "p50_ms": samples[len(samples) // 2],
        "p99_ms": samples[int(len(samples) * 0.99)],
        "mean_ms": statistics.fmean(samples),
        "ticks": n_ticks,
    }


def run(quick: bool) -> dict[str, Any]:
    stream = record_sip_stream(3_000 if quick else 30_000)
    big = parser_throughput(stream, 4096, 3 if quick else 5)
    per_sip = parser_throughput(stream, 89, 3 if quick else 5)
    tick = tick_cost(500 if quick else 5_000)
    rows = [
        ("parser throughput, 4 kB reads", big["mb_s"], "MB/s", ">= 20"),
        ("parser throughput, one SIP per read", per_sip["mb_s"], "MB/s", ""),
        ("client drive+read p50", tick["p50_ms"], "ms", "<= 0.1"),
        ("client drive+read mean", tick["mean_ms"], "ms", ""),
        ("client drive+read p99", tick["p99_ms"], "ms", ""),
    ]
    data = {
        "stream_bytes": len(stream),
        "parser_4k": big,
        "parser_per_sip": per_sip,
        "tick": tick,
    }
    return {"rows": rows, "json": data}
