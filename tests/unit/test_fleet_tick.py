"""The fleet step (runtime/coverage/fleet*.py) against its oracles: shapely's Voronoi diagram for
the cells, the per-robot ``coverage_tick`` for everything else (the synchronous semantics: every
peer at this step's position with the last step's estimate)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely

from adacov.runtime.coverage.estimator import EstimatorState
from adacov.runtime.coverage.fleet import fleet_tick
from adacov.runtime.coverage.fleet_cells import FleetCellCache
from adacov.runtime.coverage.fleet_estimator import FleetEstimate, disagreement
from adacov.runtime.coverage.fleet_moments import many_moments
from adacov.runtime.coverage.quadrature import basis_moments
from adacov.runtime.coverage.tick import Peer, TickInput, coverage_tick
from adacov.tools.sim.scenario import load_scenario


def _params(**changes: object):  # type: ignore[no-untyped-def]
    params = load_scenario("paper").params
    return replace(params, **changes) if changes else params


def _fleet(n: int, seed: int, params):  # type: ignore[no-untyped-def]
    """A fleet mid-run: positions, headings, distinct estimates (some on the bounds),
    excitation from a few readings, readings (one missing), parking and theta."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(0.02, 0.98, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    m = params.basis.m
    A = rng.uniform(params.beta, 3.0, (n, m))
    A[: n // 3, : m // 2] = params.beta  # held at the lower bound
    Lambda, lam = np.zeros((n, m, m)), np.zeros((n, m))
    for _ in range(3):
        K = params.basis.K_many(rng.uniform(0, 1, (n, 2)))
        Lambda += 0.1 * K[:, :, None] * K[:, None, :]
        lam += 0.1 * rng.uniform(0, 5, (n, 1)) * K
    phi = rng.uniform(0.1, 8.0, n)
    phi[1] = math.nan
    parked = rng.uniform(size=n) < 0.3
    theta = np.where(parked, math.nan, rng.uniform(-3, 3, n))
    return poses, FleetEstimate(A, Lambda, lam), phi, parked, theta


def _per_robot(params, est, poses, phi, parked, theta, i):  # type: ignore[no-untyped-def]
    peers = {str(j): Peer(poses[j, :2].copy(), est.a_hat[j]) for j in range(len(poses)) if j != i}
    inp = TickInput(
        float(poses[i, 0]), float(poses[i, 1]), float(poses[i, 2]),
        None if math.isnan(phi[i]) else float(phi[i]), peers, bool(parked[i]),
        None if math.isnan(theta[i]) else float(theta[i]),
    )  # fmt: skip
    return coverage_tick(params, est.robot(i), inp)


@pytest.mark.parametrize(
    "changes",
    [{}, {"projection": "clip"}, {"trim_f": 1}, {"window_s": 0.5}, {"a_max": 2.5}],
    ids=["paper", "clip", "trimmed", "window", "upper-bound"],
)
def test_each_robot_gets_what_coverage_tick_gives_it(changes: dict) -> None:
    params = _params(**changes)
    n = 30
    poses, est, phi, parked, theta = _fleet(n, 1, params)
    if math.isfinite(params.window_s):
        est = replace(est, windows=tuple(() for _ in range(n)))
    tick = fleet_tick(params, est, poses, phi, parked, theta, FleetCellCache(
        params.region, params.basis, n))  # fmt: skip
    for i in range(n):
        ref = _per_robot(params, est, poses, phi, parked, theta, i)
        cell = tick.cells.cells[i]
        assert shapely.Polygon(cell).symmetric_difference(shapely.Polygon(ref.cell)).area < 1e-12
        assert sorted(tick.cells.neighbours[i].tolist()) == sorted(int(s) for s in ref.neighbours)
        np.testing.assert_allclose(tick.centroid[i], ref.integrals.centroid, rtol=0, atol=1e-12)
        st, rs = tick.steering[i], ref.steering
        assert st.parked == rs.parked
        assert st.u == pytest.approx(rs.u, abs=1e-10)
        assert st.omega == pytest.approx(rs.omega, abs=1e-9)
        new = tick.estimate
        np.testing.assert_allclose(new.a_hat[i], ref.state.a_hat, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(new.Lambda[i], ref.state.Lambda, rtol=1e-12, atol=1e-14)
        assert tick.estimate.a_hat[i].min() >= params.beta - 1e-12


def _grid(k: int) -> np.ndarray:
    """k x k points on a square grid: every four around a square are cocircular."""
    x = (np.arange(k) + 0.5) / k
    return np.array([(a, b) for a in x for b in x])


@pytest.mark.parametrize("case", ["2", "5", "60", "300", "grid", "grid-jitter"])
def test_cells_are_shapelys_voronoi_diagram_clipped_to_the_region(case: str) -> None:
    from adacov.runtime.coverage.fleet_voronoi import interior_cells
    from adacov.runtime.coverage.geometry import triangulate

    params = _params()
    rng = np.random.default_rng(7)
    if case.startswith("grid"):
        P = _grid(7) + (rng.normal(0, 1e-13, (49, 2)) if case == "grid-jitter" else 0.0)
    else:
        P = rng.uniform(0, 1, (int(case), 2))
    n = len(P)
    tri = triangulate(P, min_points=3)
    if n >= 60:  # most cells take the unclipped path (the cocircular grid: cells whose
        # circumcentres coincide are clipped, whichever way qhull split the squares)
        assert interior_cells(params.region, P, tri).ok.mean() > 0.5
    cells = FleetCellCache(params.region, params.basis, n).compute(P)
    Q = shapely.Polygon(params.region.vertices)
    diagram = shapely.voronoi_polygons(shapely.MultiPoint(P), extend_to=Q)
    oracle = [shapely.intersection(g, Q) for g in shapely.get_parts(diagram)]
    for i, cell in enumerate(cells.cells):
        mine = shapely.Polygon(cell)
        match = next(g for g in oracle if g.contains(shapely.Point(P[i])))
        assert mine.symmetric_difference(match).area < 1e-12
    assert sum(cells.area) == pytest.approx(1.0, abs=1e-12)  # a partition of Q
    for i, nbrs in enumerate(cells.neighbours):  # neighbours are mutual
        assert all(i in cells.neighbours[j] for j in nbrs.tolist())


def test_a_cell_keeps_its_cell_while_its_neighbourhood_does_not_move() -> None:
    params = _params()
    P = np.random.default_rng(3).uniform(0, 1, (40, 2))
    cache = FleetCellCache(params.region, params.basis, 40)
    first = cache.compute(P)
    moved = P.copy()
    far = int(np.argmax(np.hypot(*(P - P[0]).T)))  # the robot farthest from robot 0
    moved[far] += 1e-3
    second = cache.compute(moved)
    assert cache.hits >= 30 and cache.misses < 50  # only the moved robot's neighbourhood
    assert second.cells[0] is first.cells[0]


def test_stacked_moments_are_each_cells_basis_moments_whatever_shares_the_pass() -> None:
    params = _params()
    rng = np.random.default_rng(5)
    P = rng.uniform(0, 1, (50, 2))
    cells = FleetCellCache(params.region, params.basis, 50).compute(P).cells
    int_K, g = many_moments(cells, P, params.basis)
    for i in (0, 17, 49):
        ref_K, ref_g = basis_moments(cells[i], P[i], params.basis)
        np.testing.assert_allclose(int_K[i], ref_K, rtol=1e-12, atol=1e-16)
        np.testing.assert_allclose(g[i], ref_g, rtol=1e-12, atol=1e-16)
        alone_K, alone_g = many_moments([cells[i]], P[i : i + 1], params.basis)
        assert np.array_equal(alone_K[0], int_K[i]) and np.array_equal(alone_g[0], g[i])
    # the far corner seen from outside its cell: the fan's apex moves to the vertex mean
    outside = np.array([[0.5, 0.5]])
    corner = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    np.testing.assert_allclose(
        many_moments([corner], outside, params.basis)[1][0],
        basis_moments(corner, outside[0], params.basis)[1], rtol=1e-12, atol=1e-16,
    )  # fmt: skip


def test_disagreement_is_the_sum_over_neighbours() -> None:
    rng = np.random.default_rng(2)
    A = rng.normal(size=(5, 3))
    nbrs = [np.array([1, 2]), np.array([0]), np.array([0, 3, 4]), np.array([2]), np.array([], int)]
    out = disagreement(A, nbrs)
    for i, nb in enumerate(nbrs):
        np.testing.assert_allclose(out[i], sum((A[i] - A[j] for j in nb), np.zeros(3)))
    part = disagreement(A[[2]], [nbrs[2]], A)  # a process's own robots among the fleet
    np.testing.assert_allclose(part[0], out[2])


def test_initial_fleet_estimate_is_each_robots_initial_state() -> None:
    est = FleetEstimate.initial(3, 4, 0.1)
    ref = EstimatorState.initial(4, 0.1)
    assert np.array_equal(est.robot(2).a_hat, ref.a_hat)
    assert np.array_equal(est.robot(2).Lambda, ref.Lambda)
