"""The network lab: datagrams through the relay between namespaces (loss against the binomial
law counted at the receiver, delay, partition and heal), then daemons on both sides of a
partition: each side keeps its own peers and goes on covering, and after the heal every robot
sees all the others again."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from adacov.runtime.messages import StateMsg
from adacov.runtime.zenoh_config import robot_zid
from adacov.tools.demo import fleet as df
from adacov.tools.ops.observer import poll
from adacov.tools.record.mcap_io import read_mcap, recorded_states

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
        continue  # a lost datagram: counted by its absence from rtts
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


def _fleet(tmp: Path, lab: Any) -> tuple[Path, dict[str, str]]:
    """Four robots, two per side, every pair linked by one dial (as a fleet file does)."""
    sides = {"loop-1": "a", "loop-2": "a", "loop-3": "b", "loop-4": "b"}
    eps = {r: f"tcp/{lab.address(s)}:{7451 + i}" for i, (r, s) in enumerate(sides.items())}
    cfg = df.fleet_config(n=4, ports=[0] * 4, seeds=[], fleet="itest", switch_at_s=None)
    zids = [robot_zid("itest", r, (ep,)) for r, ep in eps.items()]
    for i, (r, over) in enumerate(cfg["robots"].items()):
        seeds = df.ring_seeds(i, list(eps.values()), zids=zids)
        over["bus"] = {"listen": [eps[r]], "connect": seeds}
    return df.write_config(tmp / "fleet.yaml", cfg), sides


class Recording:
    """``adacov record`` in the tools namespace; the test reads the file as it grows."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def states(self, since: float = 0.0) -> list[tuple[float, StateMsg]]:
        if not self.path.exists():
            return []
        return [s for s in recorded_states(read_mcap(self.path)) if s[0] >= since]

    def latest(self, since: float = 0.0) -> dict[str, StateMsg]:
        return {m.robot: m for _, m in self.states(since)}


def peers_are(rec: Recording, want: dict[str, int], since: float) -> bool:
    latest = rec.latest(since)
    return all(r in latest and latest[r].peers == n for r, n in want.items())


def test_partitioned_fleet_keeps_each_side_and_remeshes_after_heal(
    tmp_path: Path, netlab: Any
) -> None:
    config, sides = _fleet(tmp_path, netlab)
    procs = df.Processes(tmp_path / "logs")
    rec = Recording(tmp_path / "run.mcap")
    eps = [
        e
        for over in yaml.safe_load(config.read_text())["robots"].values()
        for e in over["bus"]["listen"]
    ]
    record = df.adacov_cmd("record", "--out", str(rec.path), "--config", str(config))
    try:
        procs.start("recorder", netlab.prefix("tools") + record + [f"--connect={e}" for e in eps])
        for r, side in sides.items():
            procs.start(r, netlab.prefix(side) + df.daemon_cmd(config, r))
        assert poll(lambda: peers_are(rec, dict.fromkeys(sides, 3), 0.0), 60.0, 0.5)
        t_part = time.time()
        netlab.partition(["a", "tools"], ["b", "tools"])
        assert poll(lambda: peers_are(rec, dict.fromkeys(sides, 1), t_part), 60.0, 0.5)
        at_split = rec.latest(t_part)
        # each pair now splits the whole region between the two of them: everyone moves on
        t_cut = time.time()
        assert poll(lambda: all_moved(rec, at_split, t_cut, 0.2), 60.0, 0.5)
        assert all(m.mode == "running" for m in rec.latest(t_cut).values())
        t_heal = time.time()
        netlab.heal()
        assert poll(lambda: peers_are(rec, dict.fromkeys(sides, 3), t_heal), 60.0, 0.5)
    finally:
        procs.stop_all(timeout_s=5.0)


def all_moved(rec: Recording, ref: dict[str, StateMsg], since: float, d_m: float) -> bool:
    """Every robot's newest state since ``since`` is ``d_m`` or more away from its ``ref``."""
    now = rec.latest(since)
    return len(now) == len(ref) and all(
        math.hypot(now[r].pose[0] - m.pose[0], now[r].pose[1] - m.pose[1]) >= d_m
        for r, m in ref.items()
        if r in now
    )
