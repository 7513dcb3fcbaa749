"""A secured fleet whose robots reach each other only through ``adacov router`` (zenoh clients
of it): the router enforces the fleet's rules on what it relays.

A forger holding its own valid robot certificate (``loop-3``, in the roster, no daemon) puts
another robot's state and commands through the router. "Never arrives" is shown without a clock:
after the forgeries the forger puts a state on its own key over the same link, and the test waits
until both daemons list ``loop-3`` as a neighbour; what the router let through would have been
delivered before that (one link, in order), and each daemon counts what it refused (``seq`` for a
forged seq jump, ``id`` for its own id).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml

from adacov.runtime.commands import CommandMsg, encode_command
from adacov.runtime.messages import cmd_key, encode_state, state_key
from adacov.runtime.zenoh_bus import BusSettings, ZenohBus
from adacov.tools.demo.fleet import (
    LAB_M,
    adacov_cmd,
    daemon_cmd,
    endpoint,
    free_ports,
    make_fleet_ca,
    member_security,
    seeded_fleet,
    write_config,
)
from adacov.tools.ops.observer import Observer, poll

pytestmark = pytest.mark.integration
FLEET = "via"
FORGER = "loop-3"


def routed_fleet(folder: Path, port: int) -> tuple[Path, list[str], list[str]]:
    """Two daemons as zenoh clients of a router on ``port``; the roster names loop-3 too."""
    config, ids = seeded_fleet(folder, port, 2, fleet=FLEET, secure=True, switch_at_s=None)
    roster = [*ids, FORGER]
    make_fleet_ca(folder / "certs", FLEET, roster)  # replaces its CA: one that signed loop-3 too
    raw = yaml.safe_load(config.read_text())
    raw["bus"] |= {"mode": "client", "connect": [endpoint(port, secure=True)]}
    raw["bus"]["security"]["robots"] = roster
    for r in ids:  # no listener, no robot dialled: the router is the only path
        raw["robots"][r]["bus"] = {"connect": [endpoint(port, secure=True)]}
    return write_config(config, raw), ids, roster


def client(folder: Path, port: int, identity: str, roster: list[str]) -> ZenohBus:
    security = member_security(folder / "certs", FLEET, identity, roster)
    return ZenohBus(
        BusSettings(mode="client", connect=(endpoint(port, secure=True),), security=security)
    )


def forged(msg: Any, **changes: Any) -> bytes:
    return encode_state(FLEET, dataclasses.replace(msg, **changes))


def test_a_router_relays_no_forged_state_and_no_robot_command(tmp_path: Path, procs: Any) -> None:
    port = free_ports(1)[0]
    config, ids, roster = routed_fleet(tmp_path, port)
    router = adacov_cmd("router", "--listen", endpoint(port, secure=True), "--config", str(config))
    procs.start("router", router)
    assert poll(lambda: "listening on" in procs.log_text("router"), 60.0), procs.log_text("router")
    for r in ids:
        procs.start(r, daemon_cmd(config, r))
    with Observer(client(tmp_path, port, "observer", roster), FLEET, LAB_M) as obs:
        both = obs.wait_for(lambda s: all(r in s and s[r].peers == 1 for r in ids), 90.0)
        assert both is not None, procs.log_text(ids[0]) + procs.log_text("router")
        real = both[ids[1]]
        with client(tmp_path, port, FORGER, roster) as forger:
            for _ in range(20):
                # loop-2's key: a seq jump (loop-1 would count "seq", loop-2 "id"), a moved pose
                forger.put(state_key(FLEET, ids[1]), forged(real, seq=10**12, pose=(4.0, 6.0, 0)))
                forger.put(state_key(FLEET, ids[0]), forged(real, robot=ids[0], seq=10**12))
                forger.put(cmd_key(FLEET), encode_command(FLEET, CommandMsg("estop")), kind="cmd")
                forger.put(
                    cmd_key(FLEET, ids[0]),
                    encode_command(FLEET, CommandMsg("stop", ids[0])),
                    kind="cmd",
                )
            # the control: its own key, a robot parked 1.4 m from both, through the same router
            own = {"robot": FORGER, "pose": (0.6, 3.0, 0.0), "centroid": (0.6, 3.0), "rho": 0.0}
            seen = None
            for seq in range(1, 600):
                forger.put(state_key(FLEET, FORGER), forged(real, seq=seq, **own))
                seen = obs.wait_for(
                    lambda s: all(r in s and FORGER in s[r].neighbours for r in ids), 0.1
                )
                if seen:
                    break
            assert seen is not None, "the forger's own state never reached the fleet"
        for r in ids:
            assert seen[r].mode == "running" and seen[r].last_command is None
            assert "seq" not in seen[r].rejected and "id" not in seen[r].rejected
        assert seen[ids[0]].peers == 2  # loop-2 (real) and the forger's own loop-3
