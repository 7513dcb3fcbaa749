"""More than one way in, one dial per pair: every robot of the shipped fleet files and of a
generated fleet dials the router, and each pair of robots is linked by exactly one of the two
dialling the other (two robots dialling each other get an idle second link, docs/protocol.md)."""

from __future__ import annotations

from itertools import combinations

import pytest

from adacov.runtime.config import CONFIG_DIR, load_yaml
from adacov.tools.demo.fleet import fleet_config, ring_seeds


def dials(connects: dict[str, list[str]], listen: dict[str, str]) -> set[tuple[str, str]]:
    """(dialler, dialled) between robots, read off their connect lists."""
    robot_at = {ep: r for r, ep in listen.items()}
    return {(r, robot_at[ep]) for r, eps in connects.items() for ep in eps if ep in robot_at}


def assert_one_dial_per_pair(links: set[tuple[str, str]], pairs: set[frozenset[str]]) -> None:
    assert {frozenset(p) for p in links} == pairs
    assert not any((b, a) in links for a, b in links), "a pair dialled both ways"


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 8, 20])
def test_ring_seeds_link_each_ring_neighbour_pair_once(n: int) -> None:
    k = 3
    eps = [f"tcp/127.0.0.1:{7000 + i}" for i in range(n)]
    listen = {str(i): eps[i] for i in range(n)}
    links = dials({str(i): ring_seeds(i, eps, k) for i in range(n)}, listen)
    # the oracle: robots at most k steps apart either way round the ring
    near = {frozenset((str(a), str(b))) for a, b in combinations(range(n), 2)}
    near = {p for p in near if min((d := abs(int(min(p)) - int(max(p)))), n - d) <= k}
    assert_one_dial_per_pair(links, near)
    for i in range(n):
        assert len({frozenset(p) for p in links if str(i) in p}) == min(2 * k, n - 1)


def test_generated_fleet_dials_router_and_links_every_pair_once() -> None:
    router = "tcp/127.0.0.1:7447"
    cfg = fleet_config(n=4, ports=[7451, 7452, 7453, 7454], seeds=[router])
    robots = cfg["robots"]
    listen = {r: over["bus"]["listen"][0] for r, over in robots.items()}
    connects = {r: over["bus"]["connect"] for r, over in robots.items()}
    assert all(c[0] == router for c in connects.values())
    assert_one_dial_per_pair(dials(connects, listen), set(map(frozenset, combinations(robots, 2))))


def test_shipped_loopback_fleet_dials_router_and_links_every_pair_once() -> None:
    cfg = load_yaml(CONFIG_DIR / "robots" / "loopback.yaml")
    (router,) = cfg["bus"]["connect"]  # the shared part: the router only
    robots = cfg["robots"]
    listen = {r: over["bus"]["listen"][0] for r, over in robots.items()}
    connects = {r: over["bus"]["connect"] for r, over in robots.items()}
    assert all(c[0] == router for c in connects.values())
    assert_one_dial_per_pair(dials(connects, listen), set(map(frozenset, combinations(robots, 2))))


def test_shipped_lab_robots_dial_the_router_and_link_every_pair_once() -> None:
    cfgs = {f"p3at-{i}": load_yaml(CONFIG_DIR / "robots" / f"p3at-{i}.yaml") for i in range(1, 5)}
    connects = {r: c["bus"]["connect"] for r, c in cfgs.items()}
    assert len({c[0] for c in connects.values()}) == 1  # the base station, first
    # each robot's own address: the host its certificate comment names (192.168.1.10N)
    listen = {r: f"tls/192.168.1.10{r[-1]}:7450" for r in cfgs}
    assert all(c["bus"]["listen"] == ["tls/0.0.0.0:7450"] for c in cfgs.values())
    assert_one_dial_per_pair(dials(connects, listen), set(map(frozenset, combinations(cfgs, 2))))
