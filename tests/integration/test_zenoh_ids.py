"""Zenoh ids and who dials, against real zenoh sessions on 127.0.0.1: of two peers that learn of
each other by gossip only the greater id dials, in the order ``zid_order`` gives (the fleet files'
dial direction rests on it), and a daemon's bus runs with its derived id."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack

import pytest

from adacov.runtime.zenoh_bus import ZenohBus
from adacov.runtime.zenoh_config import BusSettings, make_config, robot_zid, zid_order
from adacov.tools.demo.fleet import endpoint, free_ports
from adacov.tools.ops.observer import poll

pytestmark = pytest.mark.integration


def established() -> set[tuple[int, int]]:
    """(local port, remote port) of the established TCP sockets, read off /proc/net/tcp: a
    dialler's local port is an ephemeral one, the remote its peer's listening port."""
    out = set()
    with open("/proc/net/tcp") as f:
        for line in f.readlines()[1:]:
            local, remote, state = line.split()[1:4]
            if state == "01":  # ESTABLISHED
                out.add((int(local.split(":")[1], 16), int(remote.split(":")[1], 16)))
    return out


def dialled_to(port: int, links: set[tuple[int, int]], exclude: set[int]) -> bool:
    return any(r == port and lp not in exclude for lp, r in links)


@pytest.fixture
def gossip_pair() -> Iterator[tuple[dict[str, int], dict[str, str]]]:
    """A seed session and two peers a, b that dial only the seed. Their ids are ordered one way
    as numbers and the other way least significant byte first, so the test tells the two apart."""
    seed, pa, pb = free_ports(3)
    ports = {"a": pa, "b": pb}
    zids = {"a": "1" + "0" * 29 + "ff", "b": "f" + "0" * 29 + "01"}
    assert (int(zids["a"], 16) < int(zids["b"], 16)) != (
        zid_order(zids["a"]) < zid_order(zids["b"])
    )
    with ExitStack() as stack:
        hub = stack.enter_context(ZenohBus(BusSettings(listen=(endpoint(seed),))))
        buses = {
            r: stack.enter_context(
                ZenohBus(BusSettings(listen=(endpoint(p),), connect=(endpoint(seed),), zid=zids[r]))
            )
            for r, p in ports.items()
        }
        assert poll(lambda: len(hub.peer_zids()) == 2, 10.0)
        # gossip tells each of the other: they link directly
        assert poll(lambda: all(len(b.peer_zids()) == 2 for b in buses.values()), 10.0)
        yield {**ports, "seed": seed}, zids


def test_only_the_greater_id_dials_a_peer_learnt_by_gossip(
    gossip_pair: tuple[dict[str, int], dict[str, str]],
) -> None:
    ports, zids = gossip_pair
    greater, lesser = sorted(zids, key=lambda r: zid_order(zids[r]), reverse=True)
    links = established()
    own = set(ports.values())  # listening ports: a socket there was accepted, not dialled
    assert dialled_to(ports[lesser], links, own), links  # the greater dialled the lesser
    assert not dialled_to(ports[greater], links, own), links  # and not the other way


def test_a_daemon_bus_runs_with_its_derived_id() -> None:
    (port,) = free_ports(1)
    settings = BusSettings.from_config(
        {"listen": [endpoint(port)], "security": {"insecure": True}},
        fleet="itest",
        identity="loop-7",
    )
    assert settings.zid == robot_zid("itest", "loop-7", (endpoint(port),))
    assert make_config(settings).get_json("id") == f'"{settings.zid}"'
    with ZenohBus(settings) as bus:
        assert bus.zid() == settings.zid


def test_only_a_session_with_a_listener_leaves_the_dialling_to_the_greater_id() -> None:
    listening = make_config(BusSettings(listen=("tcp/127.0.0.1:7999",)))
    dialling = make_config(BusSettings(connect=("tcp/127.0.0.1:7999",)))
    strategy = '{"peer":{"to_router":"always","to_peer":"greater-zid"}}'
    assert listening.get_json("scouting/gossip/autoconnect_strategy") == strategy
    assert dialling.get_json("scouting/gossip/autoconnect_strategy") == "null"  # zenoh's always
