"""More than one way in: every robot of the shipped fleet files and of a generated fleet dials the
router and several other robots, so that losing the router or one robot isolates no one."""

from __future__ import annotations

from collections import Counter

import pytest

from adacov.runtime.config import CONFIG_DIR, load_yaml
from adacov.tools.demo.fleet import fleet_config, ring_seeds


@pytest.mark.parametrize("n", [2, 3, 4, 7, 20])
def test_ring_seeds_dial_and_are_dialled_by_k_others(n: int) -> None:
    eps = [f"tcp/127.0.0.1:{7000 + i}" for i in range(n)]
    k = min(3, n - 1)
    dialled: Counter[str] = Counter()
    for i in range(n):
        mine = ring_seeds(i, eps)
        assert len(set(mine)) == len(mine) == k and eps[i] not in mine
        dialled.update(mine)
    assert set(dialled.values()) == {k}


def test_generated_fleet_dials_router_and_others() -> None:
    ports = [7451, 7452, 7453, 7454]
    cfg = fleet_config(n=4, ports=ports, seeds=["tcp/127.0.0.1:7447"])
    listen = {r: over["bus"]["listen"][0] for r, over in cfg["robots"].items()}
    for r, over in cfg["robots"].items():
        others = {e for o, e in listen.items() if o != r}
        assert set(over["bus"]["connect"]) == {"tcp/127.0.0.1:7447"} | others


def test_shipped_loopback_fleet_dials_router_and_every_other_robot() -> None:
    cfg = load_yaml(CONFIG_DIR / "robots" / "loopback.yaml")
    (router,) = cfg["bus"]["connect"]  # the shared part: the router only
    listen = {r: over["bus"]["listen"][0] for r, over in cfg["robots"].items()}
    for r, over in cfg["robots"].items():
        others = {e for o, e in listen.items() if o != r}
        assert set(over["bus"]["connect"]) == {router} | others


def test_shipped_lab_robots_dial_the_router_and_the_three_others() -> None:
    connects = [
        load_yaml(CONFIG_DIR / "robots" / f"p3at-{i}.yaml")["bus"]["connect"] for i in range(1, 5)
    ]
    routers = {c[0] for c in connects}
    assert len(routers) == 1  # the base station, first
    robots = [set(c[1:]) for c in connects]
    everyone = set().union(*robots)
    assert len(everyone) == 4 and all(len(r) == 3 for r in robots)
    # each robot's own endpoint is the one missing from its list: each is missing exactly once
    assert sorted(len(everyone - r) for r in robots) == [1, 1, 1, 1]
    assert len({frozenset(everyone - r) for r in robots}) == 4
