"""Mutual TLS and the fleet's access control over real zenoh sessions on 127.0.0.1.

A hub session holds robot loop-1's certificate and the fleet's rules (what every daemon carries).
"Never arrives" is shown without a clock: the hub's subscriber runs on zenoh's receiving thread,
and after each forbidden put the sender asks the hub a liveliness query on the same link, so the
reply comes back only once the hub has dealt with the put.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from adacov.runtime.commands import CommandMsg, encode_command
from adacov.runtime.messages import alive_expr, alive_key, cmd_key, state_key
from adacov.runtime.zenoh_bus import ZenohBus
from adacov.runtime.zenoh_config import BusSettings, make_config
from adacov.tools.demo.fleet import endpoint, free_ports, make_fleet_ca, member_security

pytestmark = pytest.mark.integration
FLEET = "sec"
ROBOTS = ["loop-1", "loop-2"]


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("pki")
    make_fleet_ca(folder / "ours", FLEET, ROBOTS)
    make_fleet_ca(folder / "theirs", FLEET, ROBOTS)  # same names, another CA
    return folder


@pytest.fixture
def hub(certs: Path) -> Iterator[tuple[ZenohBus, list[str], int]]:
    """loop-1's session listening on tls/; the keys it receives, in order."""
    port = free_ports(1)[0]
    security = member_security(certs / "ours", FLEET, "loop-1", ROBOTS)
    bus = ZenohBus(BusSettings(listen=(endpoint(port, secure=True),), security=security))
    got: list[str] = []
    with bus:
        bus.declare_token(alive_key(FLEET, "loop-1"))
        bus.subscribe(f"adacov/{FLEET}/**", lambda k, p: got.append(k), network_thread=True)
        yield bus, got, port


def joined(certs: Path, port: int, identity: str) -> ZenohBus:
    security = member_security(certs / "ours", FLEET, identity, ROBOTS)
    bus = ZenohBus(BusSettings(connect=(endpoint(port, secure=True),), security=security))
    bus.open()
    round_trip(bus)  # the hub's subscriber, declared before we joined, is known to us now
    return bus


def round_trip(bus: ZenohBus) -> None:
    """Return once the hub has answered a query sent after everything before it on this link."""
    replies = list(bus.session.liveliness().get(alive_expr(FLEET), timeout=10.0))
    assert [str(r.ok.key_expr) for r in replies if r.ok] == [alive_key(FLEET, "loop-1")]


def command(target: str | None = None) -> bytes:
    return encode_command(FLEET, CommandMsg(command="estop", target=target, sender="x"))


def refused(cfg: Any) -> bool:
    """zenoh.open gives up (exit_on_failure) when no session can be made."""
    import zenoh

    cfg.insert_json5("connect/exit_on_failure", "true")
    cfg.insert_json5("connect/timeout_ms", "3000")
    try:
        zenoh.open(cfg).close()
    except zenoh.ZError:
        return True
    return False


def test_no_certificate_no_session(certs: Path, hub: tuple[ZenohBus, list[str], int]) -> None:
    import zenoh

    _, _, port = hub
    plain = make_config(BusSettings(connect=(endpoint(port),)))  # tcp/ to a tls/ listener
    certless = zenoh.Config()  # TLS that trusts the CA but shows no certificate of its own
    certless.insert_json5("listen/endpoints", "[]")
    certless.insert_json5("connect/endpoints", json.dumps([endpoint(port, secure=True)]))
    tls = {"root_ca_certificate": str(certs / "ours" / "ca.pem")}
    certless.insert_json5("transport/link/tls", json.dumps(tls))
    foreign_security = member_security(certs / "theirs", FLEET, "loop-2", ROBOTS)
    foreign = make_config(
        BusSettings(connect=(endpoint(port, secure=True),), security=foreign_security)
    )
    member_security_ = member_security(certs / "ours", FLEET, "observer", ROBOTS)
    member = make_config(
        BusSettings(connect=(endpoint(port, secure=True),), security=member_security_)
    )
    assert refused(plain) and refused(certless) and refused(foreign)
    assert not refused(member)  # the control: the same settings with our CA's certificate


def test_a_robot_puts_only_its_own_state(certs: Path, hub: tuple[ZenohBus, list[str], int]) -> None:
    _, got, port = hub
    with joined(certs, port, "loop-2") as robot:
        robot.put(state_key(FLEET, "loop-3"), b"{}")  # another robot's key
        robot.put(state_key(FLEET, "loop-1"), b"{}")  # the hub's own key
        robot.put(cmd_key(FLEET), command(), kind="cmd")
        robot.put(cmd_key(FLEET, "loop-1"), command("loop-1"), kind="cmd")
        robot.put(state_key(FLEET, "loop-2"), b"{}")
        round_trip(robot)
    assert got == [state_key(FLEET, "loop-2")]


def test_an_observer_watches_and_cannot_command(
    certs: Path, hub: tuple[ZenohBus, list[str], int]
) -> None:
    hub_bus, got, port = hub
    with joined(certs, port, "observer") as observer:
        seen = threading.Event()
        observer.subscribe(state_key(FLEET, "loop-1"), lambda k, p: seen.set())
        observer.put(cmd_key(FLEET), command(), kind="cmd")
        observer.put(state_key(FLEET, "loop-2"), b"{}")
        round_trip(observer)
        assert got == []
        for _ in range(100):  # until the hub knows our subscriber: it then sends what it puts
            hub_bus.put(state_key(FLEET, "loop-1"), b"{}")
            if seen.wait(0.1):
                break
        assert seen.is_set()


def test_an_operator_commands(certs: Path, hub: tuple[ZenohBus, list[str], int]) -> None:
    _, got, port = hub
    with joined(certs, port, "operator") as operator:
        operator.put(cmd_key(FLEET), command(), kind="cmd")
        operator.put(cmd_key(FLEET, "loop-1"), command("loop-1"), kind="cmd")
        operator.put(state_key(FLEET, "loop-1"), b"{}")  # an operator is no robot
        round_trip(operator)
    assert got == [cmd_key(FLEET), cmd_key(FLEET, "loop-1")]


def secured_pair(tmp_path: Path, procs: Any) -> tuple[int, list[str], Path]:
    """Two daemons over mutual TLS with the rules, seeded at one port: (port, ids, certs)."""
    from adacov.tools.demo.fleet import daemon_cmd, seeded_fleet

    seed = free_ports(1)[0]
    config, ids = seeded_fleet(tmp_path, seed, 2, fleet=FLEET, secure=True, switch_at_s=None)
    for r in ids:
        procs.start(r, daemon_cmd(config, r))
    return seed, ids, tmp_path / "certs"


def test_a_secured_fleet_forms_rejects_forgeries_and_names_the_commander(
    tmp_path: Path, procs: Any
) -> None:
    """Two daemons over mutual TLS with the rules: the observer sees both; states an observer's
    certificate forges (a ghost robot, loop-2 with a huge seq) reach no robot; an operator's
    estop is obeyed and each robot's state names the operator's certificate as its sender."""
    from adacov.tools.demo.fleet import LAB_M, observer_bus
    from adacov.tools.ops.observer import Observer, poll

    seed, ids, certs = secured_pair(tmp_path, procs)
    with Observer(observer_bus(seed, certs=certs, fleet=FLEET, robots=ids), FLEET, LAB_M) as obs:
        both = obs.wait_for(lambda s: all(r in s and s[r].peers == 1 for r in ids), 60.0)
        assert both is not None, procs.log_text(ids[0])
        forger = ZenohBus(
            BusSettings(
                connect=(endpoint(seed, secure=True),),
                security=member_security(certs, FLEET, "observer", ids),
            )
        )
        with forger:
            # meshed with both daemons (gossip), and their declarations are known to us
            assert poll(lambda: len(forger.peer_zids()) >= 3, 30.0)
            tokens = forger.session.liveliness().get(alive_expr(FLEET), timeout=10.0)
            assert sorted(str(t.ok.key_expr).rsplit("/", 1)[1] for t in tokens if t.ok) == ids
            ghost = dict(json.loads(_state_payload(both[ids[1]], FLEET)), robot="ghost-1")
            hijack = dict(json.loads(_state_payload(both[ids[1]], FLEET)), seq=10**12)
            for _ in range(20):
                forger.put(state_key(FLEET, "ghost-1"), json.dumps(ghost).encode())
                forger.put(state_key(FLEET, ids[1]), json.dumps(hijack).encode())
            operator = ZenohBus(
                BusSettings(
                    connect=(endpoint(seed, secure=True),),
                    security=member_security(certs, FLEET, "operator", ids),
                )
            )
            with operator:
                estop = encode_command(FLEET, CommandMsg(command="estop", sender="ops"))
                obeyed = None
                for _ in range(50):  # until the operator's session has met both daemons
                    operator.put(cmd_key(FLEET), estop, kind="cmd")
                    obeyed = obs.wait_for(
                        lambda s: all(r in s and s[r].mode == "estop" for r in ids), 0.5
                    )
                    if obeyed:
                        break
        assert obeyed is not None
        for r in ids:
            assert obeyed[r].last_command == "estop"
            assert obeyed[r].command_sender == "operator"  # the CN, not the payload's "ops"
        late = obs.wait_for(lambda s: all(r in s and s[r].seq > obeyed[r].seq + 5 for r in ids), 10)
        assert late is not None
        for r in ids:
            assert "ghost-1" not in late[r].neighbours and late[r].peers == 1
            assert "seq" not in late[r].rejected  # the real loop-2 never fell behind a forged seq
    for r in ids:
        assert "command estop from operator (says it is 'ops')" in procs.log_text(r)


def _state_payload(msg: Any, fleet: str) -> bytes:
    from adacov.runtime.messages import encode_state

    return encode_state(fleet, msg)


def test_a_daemon_alone_on_the_bus_says_so(tmp_path: Path, procs: Any, certs: Path) -> None:
    """Its seed presents another CA's certificate: no handshake, so no peer; the daemon logs it
    after bus.isolated_after_s instead of running silently alone."""
    import yaml

    from adacov.tools.demo.fleet import daemon_cmd, observer_bus, seeded_fleet, write_config

    seed = free_ports(1)[0]
    config, ids = seeded_fleet(tmp_path, seed, 1, fleet=FLEET, secure=True, switch_at_s=None)
    raw = yaml.safe_load(config.read_text())
    raw["bus"]["isolated_after_s"] = 1.0
    write_config(config, raw)
    theirs = observer_bus(seed, certs=certs / "theirs", fleet=FLEET, robots=ids)
    with theirs:
        procs.start(ids[0], daemon_cmd(config, ids[0]))
        from adacov.tools.ops.observer import poll

        assert poll(lambda: "no peer on the bus" in procs.log_text(ids[0]), 60.0)
        assert theirs.peer_zids() == []


def test_tools_given_only_the_certs_folder_find_the_fleet_and_its_robots(
    tmp_path: Path, procs: Any
) -> None:
    """No --config, no --fleet: the fleet is the CA's (its certificate's O) and the robots are
    the robot certificates beside it, so the tool's own access control lets their states in. A
    folder with no robot certificate sees none and says why."""
    import shutil
    import subprocess

    from adacov.tools.demo.fleet import LAB_M, adacov_cmd, observer_bus
    from adacov.tools.ops.observer import Observer

    seed, ids, certs = secured_pair(tmp_path, procs)
    with Observer(observer_bus(seed, certs=certs, fleet=FLEET, robots=ids), FLEET, LAB_M) as obs:
        assert obs.wait_for(lambda s: all(r in s for r in ids), 60.0) is not None
        join = ["--connect", endpoint(seed, secure=True)]
        run: dict[str, Any] = {"capture_output": True, "text": True, "timeout": 120}
        out = subprocess.run(
            adacov_cmd("monitor", "--once", "--json", "--wait", "5", "--certs", str(certs), *join),
            **run,
        )
        assert out.returncode == 0, out.stderr
        seen = json.loads(out.stdout)
        assert seen["fleet"] == FLEET and [r["robot"] for r in seen["robots"]] == ids
        pause = ["fleet", "pause", "--certs", str(certs), "--identity", "operator", *join]
        out = subprocess.run(adacov_cmd(*pause), **run)
        assert out.returncode == 0, out.stdout + out.stderr
        assert obs.wait_for(lambda s: all(s[r].mode == "paused" for r in ids), 30.0) is not None
        bare = tmp_path / "bare"
        bare.mkdir()
        for name in ("ca.pem", "observer.pem", "observer.key"):
            shutil.copy(certs / name, bare / name)
        watch = ["monitor", "--once", "--json", "--wait", "2", "--certs", str(bare), *join]
        out = subprocess.run(adacov_cmd(*watch), **run)
        assert out.returncode == 1 and json.loads(out.stdout)["robots"] == []
        assert "no robot listed (no fleet file, no robot certificate in" in out.stderr
