"""Spatial culling of the in-process simulator: it changes what is delivered, never the result."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from adacov.tools.sim.command import simulate
from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario


def _scenario(tmp_path: Path, robots: int, duration_s: float):  # type: ignore[no-untyped-def]
    doc = yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text())
    doc["record"] = {"lloyd_starts": 0}
    path = tmp_path / "paper.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_scenario(str(path), robots=robots, duration_s=duration_s)


def test_culled_run_is_the_same_run_bit_for_bit(tmp_path: Path) -> None:
    scen = _scenario(tmp_path, robots=30, duration_s=6.0)
    culled, s_culled = simulate(scen, 0, workers=1, culling=True, engine="sequential")
    full, s_full = simulate(scen, 0, workers=1, culling=False, engine="sequential")
    assert s_culled["culling"] and not s_full["culling"]
    assert s_culled["cull_misses"] == 0
    np.testing.assert_array_equal(culled.positions, full.positions)
    np.testing.assert_array_equal(culled.a_hat, full.a_hat)


def test_culled_split_run_is_the_same_split_run_bit_for_bit(tmp_path: Path) -> None:
    # two processes: each hub culls by discs built from both processes' positions
    scen = _scenario(tmp_path, robots=30, duration_s=4.0)
    culled, s_culled = simulate(scen, 0, workers=2, culling=True, engine="sequential")
    full, s_full = simulate(scen, 0, workers=2, culling=False, engine="sequential")
    assert s_culled["workers"] == 2 and s_culled["culling"] and not s_full["culling"]
    # cull_misses is 1 here (a cell that doubled when two neighbours drove off at the start
    # outgrew its disc): a miss only says a state may have been missing; the arrays decide
    np.testing.assert_array_equal(culled.positions, full.positions)
    np.testing.assert_array_equal(culled.a_hat, full.a_hat)
    np.testing.assert_array_equal(culled.theta, full.theta)


def test_a_state_goes_only_to_the_robots_whose_disc_holds_the_sender() -> None:
    from adacov.runtime.local_bus import LocalBus
    from adacov.tools.sim.culling import CULL_FACTOR, CulledHub

    rng = np.random.default_rng(5)
    P = rng.uniform(0.0, 1.0, (40, 2))
    R = rng.uniform(0.02, 0.1, 40)  # cell radii
    hub = CulledHub()
    buses = [LocalBus(hub) for _ in P]
    got: list[list[str]] = [[] for _ in P]
    for i, bus in enumerate(buses):
        bus.open()
        hub.track(bus)
        bus.subscribe("f/state/*", lambda key, payload, i=i: got[i].append(key))
    tool = LocalBus(hub)  # a recorder or monitor: not a tracked robot, hears everything
    tool.open()
    heard: list[str] = []
    tool.subscribe("f/state/*", lambda key, payload: heard.append(key))
    hub.update(P, R, u_max=0.0, dt=0.1)
    for s, bus in enumerate(buses):
        bus.put(f"f/state/{s}", b"x")
    for i in range(len(P)):  # brute force: i hears s iff |p_s - p_i| <= CULL_FACTOR * 2 R_i
        d = np.hypot(*(P - P[i]).T)
        want = {f"f/state/{s}" for s in range(len(P)) if s != i and d[s] <= CULL_FACTOR * 2 * R[i]}
        assert set(got[i]) == want
    assert len(heard) == len(P)
    # a sender that left a disc is heard there once more (its last position is then outside)
    far = P.copy()
    far[0] = (5.0, 5.0)
    hub.update(far, R, u_max=0.0, dt=0.1)
    got = [[] for _ in P]
    buses[0].put("f/state/0", b"x")
    old = {i for i in range(1, len(P)) if np.hypot(*(P[0] - P[i])) <= CULL_FACTOR * 2 * R[i]}
    assert {i for i in range(len(P)) if got[i]} == old
    hub.update(far, R, u_max=0.0, dt=0.1)
    got = [[] for _ in P]
    buses[0].put("f/state/0", b"x")
    assert not any(got)


def test_only_the_named_receivers_get_discs() -> None:
    # a split process builds discs for its own robots only (the ghosts of the other process's
    # robots receive nothing): the robots named hear what they would with every disc built
    from adacov.runtime.local_bus import LocalBus
    from adacov.tools.sim.culling import CULL_FACTOR, CULL_TICKS, CulledHub

    rng = np.random.default_rng(8)
    P = rng.uniform(0.0, 1.0, (30, 2))
    R = rng.uniform(0.05, 0.2, 30)
    hub = CulledHub()
    buses = [LocalBus(hub) for _ in P]
    got: list[set[int]] = [set() for _ in P]
    for i, bus in enumerate(buses):
        bus.open()
        hub.track(bus)
        bus.subscribe("f/state/*", lambda key, payload, i=i: got[i].add(int(key.rsplit("/")[-1])))
    own = list(range(0, 30, 3))
    hub.update(P, R, u_max=0.5, dt=0.1, receivers=own)
    for s, bus in enumerate(buses):
        bus.put(f"f/state/{s}", b"x")
    r = CULL_FACTOR * 2 * R + CULL_TICKS * 0.5 * 0.1  # CULL_TICKS ticks at u_max
    for i in range(len(P)):
        d = np.hypot(*(P - P[i]).T)
        want = {s for s in range(len(P)) if s != i and d[s] <= r[i]} if i in own else set()
        assert got[i] == want


def _first_step_reach(P: np.ndarray, i: int) -> float:
    """Shapely oracle: the farthest vertex from P[i] of its cell in the unit square among the
    robots before it (what robot i computes on the first step, having heard only them)."""
    from shapely.geometry import Polygon, box

    cell = box(0.0, 0.0, 1.0, 1.0)
    for j in range(i):
        mid, d = (P[i] + P[j]) / 2, P[j] - P[i]
        n = d / np.hypot(*d)
        t = np.array([-n[1], n[0]])
        big = 10.0  # the half-plane on P[i]'s side of the bisector, as a large quadrilateral
        side = [mid + big * t, mid - big * t, mid - big * (t + n), mid + big * (t - n)]
        cell = cell.intersection(Polygon(side))
    xy = np.asarray(cell.exterior.coords)
    return float(np.hypot(*(xy - P[i]).T).max())


def test_the_first_step_sends_each_state_to_the_later_robots_its_first_cells_need() -> None:
    # before any cell is known: robot i hears now the robots before it within CULL_FACTOR times
    # its first cell's reach; a state for a robot that ticked before its sender is held back
    # until update() has the first step's discs, then goes where those discs say
    from adacov.runtime.coverage.geometry import Region
    from adacov.runtime.local_bus import LocalBus
    from adacov.tools.sim.culling import CULL_FACTOR, CulledHub

    rng = np.random.default_rng(3)
    P = rng.uniform(0.0, 1.0, (40, 2))
    hub = CulledHub()
    got: list[set[int]] = [set() for _ in P]
    buses = [LocalBus(hub) for _ in P]
    for i, bus in enumerate(buses):
        bus.open()
        hub.track(bus)
        bus.subscribe("f/state/*", lambda key, payload, i=i: got[i].add(int(key.rsplit("/")[-1])))
    hub.begin(P, range(len(P)), Region.convex([[0, 0], [1, 0], [1, 1], [0, 1]]))
    for s, bus in enumerate(buses):
        bus.put(f"f/state/{s}", b"x")
    D = np.hypot(*(P[:, None, :] - P[None, :, :]).transpose(2, 0, 1))
    for i in range(len(P)):
        reach = CULL_FACTOR * 2 * _first_step_reach(P, i)
        assert got[i] == {j for j in range(i) if D[i, j] <= reach + 1e-12}
    R = np.full(len(P), 0.08)
    hub.update(P, R, u_max=0.0, dt=0.1)
    for i in range(len(P)):
        reach = CULL_FACTOR * 2 * _first_step_reach(P, i)
        now = {j for j in range(i) if D[i, j] <= reach + 1e-12}
        later = {j for j in range(i + 1, len(P)) if D[i, j] <= CULL_FACTOR * 2 * 0.08}
        assert got[i] == now | later
