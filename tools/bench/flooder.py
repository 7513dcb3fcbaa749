"""The flooding session of ``adacov bench flood``, run as its own process (its own GIL and CPU).

``python -m adacov.tools.bench.flooder SPEC.json``: connects to the daemons named in the spec only
(gossip off, so it meets no other session), waits until it sees all of them, then puts for
``duration_s`` and prints what it actually sent as one JSON line. Cases: ``junk`` (random bytes
at ``rate_hz`` spread over ``keys``), ``payload`` (the bytes of ``payload_file``, ``rate_hz`` per
second, e.g. a well-formed 12 MB state) and ``big_junk`` (``size_bytes`` of random bytes).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

#: puts per batch: the rate is kept by sleeping between batches, not between puts
BATCH = 100


def _session(spec: dict[str, Any]) -> Any:
    import zenoh

    from adacov.runtime.zenoh_bus import BusSettings, make_config
    from adacov.tools.demo.fleet import member_security

    security = None
    if spec.get("certs"):
        certs, robots = Path(spec["certs"]), spec.get("robots", ())
        security = member_security(certs, spec["fleet"], spec["identity"], robots)
    settings = BusSettings(connect=tuple(spec["connect"]), security=security)
    cfg = make_config(settings)
    # a flooder that only meets the daemons: the bench's observer never hears the junk itself
    cfg.insert_json5("scouting/gossip/enabled", "false")
    # a sender's own limit must not cap what it tries to send (the receivers' limit is tested)
    cfg.insert_json5("transport/link/rx/max_message_size", str(1 << 30))
    return zenoh.open(cfg)


def _wait_for_peers(session: Any, n: int, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while True:
        seen = len(list(session.info.peers_zid()))
        if seen >= n or time.monotonic() > deadline:
            return seen
        time.sleep(0.05)


def _payloads(spec: dict[str, Any]) -> list[bytes]:
    if spec["case"] == "payload":
        return [Path(spec["payload_file"]).read_bytes()]
    size = int(spec.get("size_bytes", 128))
    count = 64 if spec["case"] == "junk" else 2  # a few distinct buffers, reused
    return [os.urandom(size) for _ in range(count)]


def flood(session: Any, spec: dict[str, Any]) -> dict[str, float]:
    """Put ``rate_hz`` messages a second over the keys for ``duration_s``; returns the counts."""
    import zenoh

    keys, payloads = spec["keys"], _payloads(spec)
    pubs = [
        session.declare_publisher(k, congestion_control=zenoh.CongestionControl.DROP) for k in keys
    ]
    rate, duration = float(spec["rate_hz"]), float(spec["duration_s"])
    batch = max(1, min(BATCH, int(rate / 100)))  # 1 ms of puts at a time, or one
    sent, t0 = 0, time.monotonic()
    while (elapsed := time.monotonic() - t0) < duration:
        due = int(elapsed * rate) + 1  # behind (a slow machine): flat out, the rate is reported
        while sent < due:
            pubs[sent % len(pubs)].put(payloads[sent % len(payloads)])
            sent += 1
        time.sleep(max(0.0, (sent + batch - 1) / rate - (time.monotonic() - t0)))
    elapsed = time.monotonic() - t0
    for p in pubs:
        p.undeclare()
    # CLOCK_MONOTONIC is one clock for every process: the bench windows its states by these
    return {
        "sent": float(sent),
        "seconds": elapsed,
        "rate_hz": sent / elapsed,
        "t_start": t0,
        "t_end": t0 + elapsed,
    }


def main(argv: list[str]) -> int:
    spec = json.loads(Path(argv[0]).read_text())
    with _session(spec) as session:
        seen = _wait_for_peers(session, len(spec["connect"]), 30.0)
        time.sleep(float(spec.get("settle_s", 1.0)))  # the daemons' subscribers reach us
        out = flood(session, spec)
    out["peers_met"] = float(seen)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
