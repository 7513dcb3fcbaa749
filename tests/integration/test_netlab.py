"""The network lab: datagrams through the relay between namespaces (loss against the binomial
law counted at the receiver, delay, partition and heal)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import Any

import pytest

pytestmark = pytest.mark.integration

#: sends N datagrams to HOST:PORT one at a time, prints the round trips of those echoed back
_SENDER = """
import json, socket, sys, time
host, port, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(0.5)
rtts = []
for i in range(n):
    t = time.monotonic()
    s.sendto(i.to_bytes(4, "big"), (host, port))
    try:
        s.recvfrom(16)
        rtts.append(time.monotonic() - t)
    except socket.timeout:
        pass
print(json.dumps(rtts))
"""
_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind((sys.argv[1], int(sys.argv[2])))
print("bound", flush=True)
while True:
    data, peer = s.recvfrom(16)
    s.sendto(data, peer)
"""


def echo(lab: Any, side: str, port: int) -> subprocess.Popen[str]:
    cmd = lab.prefix(side) + [sys.executable, "-c", _ECHO, lab.address(side), str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "bound"
    return proc


def round_trips(lab: Any, side: str, host: str, port: int, n: int) -> list[float]:
    cmd = lab.prefix(side) + [sys.executable, "-c", _SENDER, host, str(port), str(n)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=n * 1.0 + 30)
    assert done.returncode == 0, done.stderr
    return list(json.loads(done.stdout))


def test_relay_loses_delays_partitions_and_heals(netlab: Any) -> None:
    server = echo(netlab, "b", 9000)
    try:
        b = netlab.address("b")
        assert len(round_trips(netlab, "a", b, 9000, 20)) == 20  # ARP resolved, nothing lost
        netlab.impair(0.3, src="a", dst="b")  # one way only: a round trip survives with 0.7
        n = 300
        got = len(round_trips(netlab, "a", b, 9000, n))
        assert abs(got - 0.7 * n) < 5 * math.sqrt(n * 0.3 * 0.7)
        netlab.impair(0.0, delay_ms=40.0, src="a", dst="b")
        netlab.impair(0.0, delay_ms=40.0, src="b", dst="a")
        rtts = round_trips(netlab, "a", b, 9000, 5)
        assert len(rtts) == 5 and min(rtts) >= 0.080  # held 40 ms each way, never less
        netlab.impair(0.0)  # every path clean again
        netlab.partition(["a", "tools"], ["b", "tools"])
        assert round_trips(netlab, "a", b, 9000, 3) == []
        assert len(round_trips(netlab, "tools", b, 9000, 3)) == 3  # tools still reaches b
        netlab.heal()
        assert len(round_trips(netlab, "a", b, 9000, 3)) == 3
        assert netlab.status()["counts"]["partitioned"] >= 3
    finally:
        server.kill()
        server.wait()
