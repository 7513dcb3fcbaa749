"""More than one way in, one dial per pair: every robot of the shipped fleet files and of a
generated fleet dials the router, and each pair of robots is linked by exactly one of the two
dialling the other, the one with the greater zenoh id, which is the side gossip makes dial too
(two robots dialling each other get an idle second link, docs/protocol.md; zenoh's order is
checked against real sessions in tests/integration/test_zenoh_ids.py)."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import pytest

from adacov.runtime.config import CONFIG_DIR, load_yaml
from adacov.runtime.daemon_config import load_daemon_config
from adacov.runtime.zenoh_config import robot_zid, zid_order
from adacov.tools.demo.fleet import fleet_config, ring_seeds


def dials(connects: dict[str, list[str]], listen: dict[str, str]) -> set[tuple[str, str]]:
    """(dialler, dialled) between robots, read off their connect lists."""
    robot_at = {ep: r for r, ep in listen.items()}
    return {(r, robot_at[ep]) for r, eps in connects.items() for ep in eps if ep in robot_at}


def assert_one_dial_per_pair(
    links: set[tuple[str, str]], pairs: set[frozenset[str]], zids: dict[str, str] | None = None
) -> None:
    assert {frozenset(p) for p in links} == pairs
    assert not any((b, a) in links for a, b in links), "a pair dialled both ways"
    if zids is not None:  # by the greater id, as gossip would
        assert all(zid_order(zids[a]) > zid_order(zids[b]) for a, b in links), links


def daemon_zid(path: Path, robot: str | None = None) -> tuple[str, str]:
    """(robot id, zenoh id) the daemon of this file (and robot) runs with, as it loads them."""
    cfg = load_daemon_config(path, robot)
    assert cfg.bus.zid is not None
    return cfg.robot_id, cfg.bus.zid


@pytest.mark.parametrize("by_zid", [False, True])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 8, 20])
def test_ring_seeds_link_each_ring_neighbour_pair_once(n: int, by_zid: bool) -> None:
    k = 3
    eps = [f"tcp/127.0.0.1:{7000 + i}" for i in range(n)]
    listen = {str(i): eps[i] for i in range(n)}
    zids = [robot_zid("ring", str(i), (eps[i],)) for i in range(n)] if by_zid else None
    links = dials({str(i): ring_seeds(i, eps, k, zids=zids) for i in range(n)}, listen)
    # the oracle: robots at most k steps apart either way round the ring
    near = {frozenset((str(a), str(b))) for a, b in combinations(range(n), 2)}
    near = {p for p in near if min((d := abs(int(min(p)) - int(max(p)))), n - d) <= k}
    assert_one_dial_per_pair(links, near, dict(zip(listen, zids, strict=True)) if zids else None)
    for i in range(n):
        assert len({frozenset(p) for p in links if str(i) in p}) == min(2 * k, n - 1)


def test_generated_fleet_dials_router_and_links_every_pair_once() -> None:
    router = "tcp/127.0.0.1:7447"
    cfg = fleet_config(n=4, ports=[7451, 7452, 7453, 7454], seeds=[router])
    robots = cfg["robots"]
    listen = {r: over["bus"]["listen"][0] for r, over in robots.items()}
    connects = {r: over["bus"]["connect"] for r, over in robots.items()}
    assert all(c[0] == router for c in connects.values())
    zids = {r: robot_zid(cfg["fleet"], r, (listen[r],)) for r in robots}
    pairs = set(map(frozenset, combinations(robots, 2)))
    assert_one_dial_per_pair(dials(connects, listen), pairs, zids)


def test_shipped_loopback_fleet_dials_router_and_links_every_pair_once() -> None:
    path = CONFIG_DIR / "robots" / "loopback.yaml"
    cfg = load_yaml(path)
    (router,) = cfg["bus"]["connect"]  # the shared part: the router only
    robots = cfg["robots"]
    listen = {r: over["bus"]["listen"][0] for r, over in robots.items()}
    connects = {r: over["bus"]["connect"] for r, over in robots.items()}
    assert all(c[0] == router for c in connects.values())
    pairs = set(map(frozenset, combinations(robots, 2)))
    zids = dict(daemon_zid(path, r) for r in robots)
    assert_one_dial_per_pair(dials(connects, listen), pairs, zids)


def test_shipped_lab_robots_dial_the_router_and_link_every_pair_once() -> None:
    paths = {f"p3at-{i}": CONFIG_DIR / "robots" / f"p3at-{i}.yaml" for i in range(1, 5)}
    cfgs = {r: load_yaml(p) for r, p in paths.items()}
    connects = {r: c["bus"]["connect"] for r, c in cfgs.items()}
    assert len({c[0] for c in connects.values()}) == 1  # the base station, first
    # each robot's own address: the host its certificate comment names (192.168.1.10N)
    listen = {r: f"tls/192.168.1.10{r[-1]}:7450" for r in cfgs}
    assert all(c["bus"]["listen"] == ["tls/0.0.0.0:7450"] for c in cfgs.values())
    zids = dict(daemon_zid(p) for p in paths.values())
    pairs = set(map(frozenset, combinations(cfgs, 2)))
    assert_one_dial_per_pair(dials(connects, listen), pairs, zids)


def test_config_zids_names_whom_each_shipped_lab_robot_dials(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from adacov.tools.ops.configs import print_zids

    paths = [str(CONFIG_DIR / "robots" / f"p3at-{i}.yaml") for i in range(1, 5)]
    assert print_zids(paths) == 0
    said = {}
    for line in capsys.readouterr().out.splitlines():
        robot, zid, rest = line.split(maxsplit=2)
        assert zid == daemon_zid(Path(paths[int(robot[-1]) - 1]))[1]
        listed = rest.removeprefix("dials:").strip()
        said[robot] = set() if listed.startswith("(none") else set(listed.split(", "))
    for p in paths:  # the robot each connect endpoint reaches: 192.168.1.10N is p3at-N
        connect = load_yaml(p)["bus"]["connect"][1:]
        robot = load_daemon_config(p).robot_id
        assert {f"p3at-{ep.split(':')[0][-1]}" for ep in connect} == said[robot]


def test_config_zids_of_a_broken_file_is_a_config_error(tmp_path: Path) -> None:
    from adacov.tools.ops.configs import print_zids

    bad = tmp_path / "bad.yaml"
    bad.write_text("fleet: lab\nrobot: {id: 'no spaces allowed'}\n")
    assert print_zids([str(bad)]) == 2
