"""A fleet of loopback daemons under faults: peer-loss hold, a rogue publisher, kill -9 and
restart, per-robot and fleet-wide commands with the estop latency (docs/protocol.md, safety.md)."""

from __future__ import annotations

import json
import math
import signal
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from adacov.runtime.commands import CommandMsg, encode_command
from adacov.runtime.config import load_yaml
from adacov.runtime.messages import StateMsg, cmd_key, encode_state, state_key
from adacov.tools.demo.fleet import LAB_M as M
from adacov.tools.demo.fleet import Processes, daemon_cmd, free_ports, observer_bus, seeded_fleet
from adacov.tools.ops.observer import Observer, poll

pytestmark = pytest.mark.integration
FLEET = "itest"


def wait_peers(obs: Observer, ids: list[str], peers: int, timeout_s: float = 30.0) -> dict:
    fresh = obs.wait_for(lambda s: all(r in s and s[r].peers == peers for r in ids), timeout_s)
    assert fresh is not None, {r: (m.peers, m.mode) for r, m in obs.fresh().items()}
    return fresh


def test_peer_loss_holds_position_until_peers_return(
    tmp_path: Path, procs: Processes, observer: Observer, fleet_file: Any
) -> None:
    config, ids = fleet_file(2)
    for r in ids:
        procs.start(r, daemon_cmd(config, r))
    wait_peers(observer, ids, 1)
    procs.signal(ids[1], signal.SIGKILL)
    procs.wait(ids[1], 5.0)
    t_kill = time.monotonic()

    # the survivor keeps ticking ("running") with no peer, and publishes zero velocity
    def held() -> list[StateMsg]:
        return [m for _, _, m in observer.since(t_kill) if m.robot == ids[0] and m.peers == 0]

    assert poll(lambda: len(held()) >= 5, 10.0)
    assert all(m.mode == "running" and m.velocity == (0.0, 0.0) for m in held())
    # zero velocity because of the hold, not because it happened to be parked
    assert poll(lambda: any(m.hold == "peers" and m.holds["peers"] == 1 for m in held()), 5.0)
    assert "hold: peers" in procs.log_text(ids[0])
    t_back = time.monotonic()
    procs.start(ids[1], daemon_cmd(config, ids[1]))
    wait_peers(observer, ids, 1)
    back = [m for _, _, m in observer.since(t_back) if m.robot == ids[0] and m.peers == 1]
    assert poll(lambda: "hold over: peers" in procs.log_text(ids[0]), 5.0)
    assert back and back[-1].hold is None


@pytest.fixture(scope="module")
def fleet4(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Processes, Observer, Path]]:
    tmp = tmp_path_factory.mktemp("fleet4")
    seed = free_ports(1)[0]
    config, ids = seeded_fleet(tmp, seed, 4, fleet=FLEET, switch_at_s=None)
    procs = Processes(tmp / "logs")
    with Observer(observer_bus(seed), FLEET, M) as obs:
        try:
            for r in ids:
                procs.start(r, daemon_cmd(config, r))
            wait_peers(obs, ids, 3, 60.0)
            yield procs, obs, config
        finally:
            codes = procs.stop_all(timeout_s=5.0)
    assert all(c == 0 for c in codes.values()), codes


def rogue_payloads(template: StateMsg) -> dict[str, list[tuple[str, bytes]]]:
    """Malformed and spoofed states, by the reason a receiver must give; (key, payload)."""
    good = json.loads(encode_state(FLEET, template))

    def variant(robot: str, key_robot: str | None = None, **fields: Any) -> tuple[str, bytes]:
        body = {**good, "robot": robot, **fields}
        return state_key(FLEET, key_robot or robot), json.dumps(body).encode()

    return {
        "json": [(state_key(FLEET, "loop-1"), b'{"schema": "adacov/state/1", "pose": [1,')],
        "schema": [variant("rogue-1", schema="adacov/state/0")],
        "nonfinite": [variant("rogue-2", rho=math.nan)],  # json.dumps writes NaN
        "length": [variant("rogue-3", a_hat=[1.0] * (M - 1))],
        "key": [variant("loop-3", key_robot="loop-2")],  # spoofed id: key says loop-2
        "seq": [variant("loop-4", seq=0)],  # a replayed old message of loop-4
    }


def test_rogue_flood_is_dropped_and_counted(fleet4: tuple[Processes, Observer, Path]) -> None:
    procs, obs, _ = fleet4
    before = obs.fresh()
    payloads = rogue_payloads(before["loop-1"])
    rounds = 40
    for _ in range(rounds):
        for items in payloads.values():
            for key, payload in items:
                obs.bus.put(key, payload, kind="cmd")  # reliable: every one must arrive
    expected = {reason: rounds * len(items) for reason, items in payloads.items()}

    def delta(r: str, msg: StateMsg, reason: str) -> int:
        return msg.rejected.get(reason, 0) - before[r].rejected.get(reason, 0)

    def counted(r: str, msg: StateMsg) -> bool:
        # one slot per key: a burst on one key collapses to its newest sample per tick, so each
        # reason is counted at least once and never more often than it was sent
        got = {reason: delta(r, msg, reason) for reason in expected}
        if r == "loop-4":
            # its own replayed state: a robot never accepts its own state, so it refuses it as
            # "id" (after the validator, which has no seq of its own on record)
            got["seq"] += delta(r, msg, "id")
        # those sent on a live robot's own key ("key", "seq") may be superseded in the slot by
        # that robot's next real state before the loop drains it: never accepted, maybe unseen
        on_made_up_keys = ("schema", "nonfinite", "length")
        fine = all(0 <= got[reason] <= n for reason, n in expected.items())
        return fine and all(got[reason] >= 1 for reason in on_made_up_keys)

    fresh = obs.wait_for(lambda s: all(r in s and counted(r, s[r]) for r in before), 15.0)
    assert fresh is not None, {r: m.rejected for r, m in obs.fresh().items()}
    for msg in fresh.values():
        # the loop was never stalled into an overrun hold by the flood (a count, not a rate:
        # a loaded machine moves the rate, not this)
        assert msg.holds.get("overrun", 0) == before[msg.robot].holds.get("overrun", 0)
        assert msg.mode == "running" and msg.peers == 3  # and the fleet is intact


def test_kill_9_drop_and_rejoin(fleet4: tuple[Processes, Observer, Path]) -> None:
    procs, obs, config = fleet4
    victim, survivors = "loop-3", ["loop-1", "loop-2", "loop-4"]
    wait_peers(obs, survivors + [victim], 3)
    procs.signal(victim, signal.SIGKILL)
    t_kill = time.monotonic()
    assert procs.wait(victim, 5.0) == -signal.SIGKILL

    def dropped(s: dict[str, StateMsg]) -> bool:
        return all(r in s and s[r].peers == 2 and victim not in s[r].neighbours for r in survivors)

    assert obs.wait_for(dropped, 10.0, max_age_s=0.3) is not None
    first_drop = {}
    for t, _, m in obs.since(t_kill):
        if m.robot in survivors and m.peers == 2 and m.robot not in first_drop:
            first_drop[m.robot] = t - t_kill
    print(f"peer dropped after: {first_drop}")
    assert max(first_drop.values()) < 1.0, first_drop  # liveliness loss: well under 1 s
    # re-partitioned among the three: every neighbour list names survivors only, and the
    # neighbour relation is symmetric (each shared Voronoi edge seen from both sides)
    fresh = obs.fresh(0.3)
    graph = {r: set(fresh[r].neighbours) for r in survivors}
    assert all(g and g <= set(survivors) - {r} for r, g in graph.items()), graph
    procs.start(victim, daemon_cmd(config, victim))
    wait_peers(obs, survivors + [victim], 3, 30.0)
    assert any(victim in m.neighbours for m in obs.fresh().values())


def test_foreign_fingerprint_is_ignored_and_reported(
    fleet4: tuple[Processes, Observer, Path],
) -> None:
    procs, obs, config = fleet4
    ids = ["loop-1", "loop-2", "loop-3", "loop-4"]
    before = wait_peers(obs, ids, 3)
    # same fleet, other gains: another coverage config fingerprint
    raw = load_yaml(config)
    raw["coverage"]["estimator"]["xi"] = 500.0
    raw["robots"] = {"loop-9": {**raw["robots"]["loop-1"], "bus": {"listen": []}}}
    foreign_cfg = config.with_name("foreign.yaml")
    foreign_cfg.write_text(yaml.safe_dump(raw))
    procs.start("loop-9", daemon_cmd(foreign_cfg, "loop-9"))
    try:

        def ignored(s: dict[str, StateMsg]) -> bool:
            return all(
                r in s
                and s[r].rejected.get("fingerprint", 0) > before[r].rejected.get("fingerprint", 0)
                for r in ids
            )

        fresh = obs.wait_for(ignored, 30.0)
        assert fresh is not None
        assert all(fresh[r].peers == 3 and "loop-9" not in fresh[r].neighbours for r in ids)
        assert poll(lambda: "ignoring loop-9" in procs.log_text("loop-1"), 5.0)
    finally:
        procs.signal("loop-9", signal.SIGTERM)
        assert procs.wait("loop-9", 10.0) == 0


def test_frozen_daemon_is_held_then_dropped_at_its_lease_and_holds_when_thawed(
    fleet4: tuple[Processes, Observer, Path],
) -> None:
    procs, obs, _ = fleet4
    ids, frozen = ["loop-1", "loop-2", "loop-3", "loop-4"], "loop-2"
    others = [r for r in ids if r != frozen]
    wait_peers(obs, ids, 3)
    procs.signal(frozen, signal.SIGSTOP)  # a hung host: its token stays until the lease ends
    try:
        # past stale_after_s its token still lives (the 10 s lease): held on its last state
        held_on = obs.wait_for(
            lambda s: all(r in s and s[r].peers == 3 and s[r].peers_held == 1 for r in others),
            15.0,
        )
        assert held_on is not None and obs.alive.get(frozen) is not False
        # then the lease ends, its token goes, and the others drop it at once
        dropped = obs.wait_for(lambda s: all(r in s and s[r].peers == 2 for r in others), 20.0)
        assert dropped is not None and all(dropped[r].peers_held == 0 for r in others)
    finally:
        procs.signal(frozen, signal.SIGCONT)
    # thawed, it finds its loop was stalled beyond the overrun limit: a hold, motors stopped,
    # counted; then it resumes by itself (no operator clear), still in mode running. The hold
    # lasts about a second, which its links may take to come back after the freeze (the
    # others closed them at the lease), so the daemon's own log is where it is seen for sure
    assert poll(lambda: "hold: overrun" in procs.log_text(frozen), 10.0)
    line = next(ln for ln in procs.log_text(frozen).splitlines() if "hold: overrun" in ln)
    assert line.endswith("motors stopped"), line
    assert poll(lambda: "hold over: overrun" in procs.log_text(frozen), 10.0)
    resumed = obs.wait_for(
        lambda s: frozen in s and s[frozen].hold is None and s[frozen].holds.get("overrun", 0) >= 1,
        10.0,
    )
    assert resumed is not None and resumed[frozen].mode == "running"
    wait_peers(obs, ids, 3)


def send(obs: Observer, command: str, target: str | None = None) -> float:
    cmd = CommandMsg(command, target, sender="itest", stamp_s=time.time())
    payload = encode_command(FLEET, cmd)
    t = time.monotonic()
    obs.bus.put(cmd_key(FLEET, target), payload, kind="cmd")
    return t


def test_commands_and_fleet_wide_estop(fleet4: tuple[Processes, Observer, Path]) -> None:
    procs, obs, _ = fleet4
    ids = ["loop-1", "loop-2", "loop-3", "loop-4"]
    wait_peers(obs, ids, 3)
    send(obs, "pause", "loop-2")
    modes = obs.wait_for(lambda s: s.get("loop-2") and s["loop-2"].mode == "paused", 5.0)
    assert modes is not None and all(modes[r].mode == "running" for r in ids if r != "loop-2")
    send(obs, "start", "loop-2")
    assert obs.wait_for(lambda s: all(s[r].mode == "running" for r in ids), 5.0)
    t0 = send(obs, "estop")

    def stopped(s: dict[str, StateMsg]) -> bool:
        return all(s[r].mode == "estop" and s[r].velocity == (0.0, 0.0) for r in ids)

    assert obs.wait_for(stopped, 30.0, max_age_s=0.2) is not None
    latency = {}
    for t, _, m in obs.since(t0):
        if m.mode == "estop" and m.velocity == (0.0, 0.0) and m.robot not in latency:
            latency[m.robot] = t - t0
    assert set(latency) == set(ids)
    # the latency itself is a timing figure: adacov bench fleet measures it (target 200 ms)
    print(f"estop latency per robot: {latency}")
    t_start = send(obs, "start")  # latched: start is refused

    def two_states_each_since_start() -> bool:
        counts = Counter(m.robot for _, _, m in obs.since(t_start))
        return all(counts[r] >= 2 for r in ids)

    assert poll(two_states_each_since_start, 30.0)  # every loop has seen the command by now
    assert all(m.mode == "estop" for _, _, m in obs.since(t_start))
    send(obs, "clear")
    assert obs.wait_for(lambda s: all(s[r].mode == "paused" for r in ids), 5.0)
    send(obs, "start")
    assert obs.wait_for(lambda s: all(s[r].mode == "running" for r in ids), 5.0)
