"""coverage_tick: whole-region cell, symmetry of the centroid, neighbours, degenerate inputs."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Point, Polygon

from adacov.runtime.coverage.estimator import EstimatorState
from adacov.runtime.coverage.quadrature import polygon_integral
from adacov.runtime.coverage.tick import CellCache, Peer, TickInput, coverage_tick
from adacov.runtime.coverage_config import parse_coverage

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    P = parse_coverage(
        {
            "region": [[0, 0], [1, 0], [1, 1], [0, 1]],
            "basis": {"grid": [8, 8], "sigma2": 0.05},
            "limits": {"v_m_s": None, "omega_rad_s": None},
        }
    )
M = P.basis.m


def symmetric_a(seed: int, diagonal: bool = False) -> np.ndarray:
    """Random parameters symmetric under x -> 1 - x and y -> 1 - y (and x <-> y if asked)."""
    A = np.random.default_rng(seed).uniform(0.1, 5.0, (8, 8))  # A[r, c]: row r is y
    A = A + A[::-1] + A[:, ::-1] + A[::-1, ::-1]
    if diagonal:
        A = A + A.T
    return A.ravel()


def state_with(a: np.ndarray) -> EstimatorState:
    return EstimatorState(a.copy(), np.zeros((M, M)), np.zeros(M))


def tick(x: float, y: float, heading: float, a: np.ndarray, peers: dict, **kw: object):
    inp = TickInput(x, y, heading, kw.pop("phi", 1.0), peers, kw.pop("parked", False))  # type: ignore[arg-type]
    return coverage_tick(kw.pop("params", P), state_with(a), inp, kw.pop("cache", None))  # type: ignore[arg-type]


def test_no_peers_cell_is_the_region_and_centroid_is_the_centre() -> None:
    a = symmetric_a(1, diagonal=True)
    r = tick(0.2, 0.7, 0.0, a, {})
    assert r.neighbours == []
    assert Polygon(r.cell).symmetric_difference(Polygon(P.region.vertices)).area < 1e-12
    assert np.max(np.abs(r.integrals.centroid - 0.5)) < 1e-9  # by symmetry of a
    assert r.steering.rho == pytest.approx(math.hypot(0.3, 0.2), rel=1e-8)
    assert r.steering.theta == pytest.approx(math.atan2(-0.2, 0.3), rel=1e-8)


def test_mirrored_robots_get_mirrored_centroids() -> None:
    a = symmetric_a(2)
    peer_a = np.full(M, 0.1)
    left = tick(0.25, 0.5, 0.3, a, {"r": Peer(np.array([0.75, 0.5]), peer_a)})
    right = tick(0.75, 0.5, 0.3, a, {"l": Peer(np.array([0.25, 0.5]), peer_a)})
    cl, cr = left.integrals.centroid, right.integrals.centroid
    assert cl[1] == pytest.approx(0.5, abs=1e-12)  # on the axis of symmetry
    assert cr[0] == pytest.approx(1.0 - cl[0], abs=1e-12) and cr[1] == pytest.approx(cl[1])
    assert cl[0] < 0.5 < cr[0]
    assert left.integrals.mass == pytest.approx(right.integrals.mass, rel=1e-12)


def test_four_corners_centroid_on_the_diagonal() -> None:
    a = symmetric_a(3, diagonal=True)
    corners = {"b": (0.75, 0.25), "c": (0.25, 0.75), "d": (0.75, 0.75)}
    peers = {k: Peer(np.array(v), a) for k, v in corners.items()}
    r = tick(0.25, 0.25, 0.0, a, peers)
    c = r.integrals.centroid
    assert c[0] == pytest.approx(c[1], abs=1e-12)
    assert sorted(r.neighbours) == ["b", "c"]  # d touches only at the centre point
    assert Polygon(r.cell).area == pytest.approx(0.25)


def test_consensus_uses_only_voronoi_neighbours() -> None:
    a = symmetric_a(4)
    near = Peer(np.array([0.5, 0.5]), np.full(M, 2.0))
    r1 = tick(0.1, 0.5, 0.0, a, {"near": near, "far": Peer(np.array([0.9, 0.5]), np.full(M, 1.0))})
    r2 = tick(0.1, 0.5, 0.0, a, {"near": near, "far": Peer(np.array([0.9, 0.5]), np.full(M, 9.0))})
    assert r1.neighbours == ["near"]
    assert np.array_equal(r1.state.a_hat, r2.state.a_hat)
    # one neighbour: the paper's sum uses it, W-MSR with F = 1 cannot tell it from a faulty one
    untrimmed = dataclasses.replace(P, trim_f=0)
    r3 = tick(0.1, 0.5, 0.0, a, {"near": Peer(near.position, np.full(M, 5.0))}, params=untrimmed)
    r4 = tick(0.1, 0.5, 0.0, a, {"near": near}, params=untrimmed)
    assert not np.allclose(r3.state.a_hat, r4.state.a_hat)


def test_command_points_at_the_centroid() -> None:
    a = symmetric_a(5, diagonal=True)
    heading = math.atan2(0.5 - 0.2, 0.5 - 0.1)  # facing the centre
    r = tick(0.1, 0.2, heading, a, {})
    assert abs(r.steering.alpha) < 1e-8 and r.steering.u > 0
    assert r.steering.u == pytest.approx(P.gamma * r.steering.rho)


def test_robot_far_outside_with_peer_inside() -> None:
    a = symmetric_a(6)
    r = tick(3.0, 0.5, 0.0, a, {"in": Peer(np.array([0.5, 0.5]), a)})
    assert r.cell.shape == (0, 2) and r.neighbours == []
    assert r.steering.rho == pytest.approx(2.0)  # heading for the nearest point (1, 0.5)
    assert r.steering.theta == pytest.approx(math.pi)
    assert np.all(np.isfinite(r.state.a_hat))


def test_coincident_peer_and_missing_reading() -> None:
    a = symmetric_a(7)
    r = tick(0.4, 0.4, 1.0, a, {"twin": Peer(np.array([0.4, 0.4]), a)}, phi=None)
    assert np.all(np.isfinite(r.integrals.centroid)) and r.neighbours == []
    assert not r.state.Lambda.any()  # no reading: no excitation
    r = tick(0.4, 0.4, 1.0, a, {}, phi=float("nan"))
    assert not r.state.Lambda.any()
    r = tick(0.4, 0.4, 1.0, a, {}, phi=2.0)
    K = P.basis.K((0.4, 0.4))
    assert np.allclose(r.state.Lambda, P.dt * np.outer(K, K))
    assert np.allclose(r.state.lam, P.dt * 2.0 * K)


def test_parked_robot_stays_parked_near_its_centroid() -> None:
    a = symmetric_a(8, diagonal=True)
    r = tick(0.5 + 1.5 * P.parking_radius(P.region.area), 0.5, 0.0, a, {}, parked=True)
    assert r.steering.parked and r.steering.u == 0.0 and r.steering.omega == 0.0
    r = tick(0.5 + 1.5 * P.parking_radius(P.region.area), 0.5, 0.0, a, {}, parked=False)
    assert not r.steering.parked


def test_signed_estimate_never_sends_the_robot_out_of_the_region() -> None:
    # projection "off" lets a_hat go negative; the centroid of a signed density can leave Q
    a = np.full(M, 0.1)
    a[7] = 5.0  # a bump in the bottom-right corner ...
    int_K = tick(0.5, 0.5, 0.0, a, {}).integrals.int_K
    a[0] = 0.0
    a[0] = -0.98 * float(a @ int_K) / int_K[0]  # ... and a hole bottom-left: 2 % of the mass left
    r = tick(0.5, 0.5, 0.0, a, {})
    C = r.integrals.centroid
    goal_x = 0.5 + r.steering.rho * math.cos(r.steering.theta)
    goal_y = 0.5 + r.steering.rho * math.sin(r.steering.theta)
    assert not P.region.contains(C[0], C[1])  # the raw centroid is outside
    assert P.region.contains(goal_x, goal_y, 1e-9)  # the goal is not


def _shapely_cell(points: np.ndarray, i: int) -> Polygon:
    square = Polygon(P.region.vertices)
    diagram = shapely.voronoi_polygons(MultiPoint(points), extend_to=square, ordered=True)
    return diagram.geoms[i].intersection(square)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12))
def test_tick_against_independent_pieces(seed: int, n_peers: int) -> None:
    """Cell from shapely, centroid by a direct (non-separable) 30-point rule, law (16) by hand."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.02, 0.98, (n_peers + 1, 2))
    a = rng.uniform(0.1, 4.0, M)
    heading = float(rng.uniform(-math.pi, math.pi))
    peers = {f"p{j}": Peer(pts[j], a) for j in range(1, n_peers + 1)}
    r = tick(pts[0, 0], pts[0, 1], heading, a, peers)
    ref = _shapely_cell(pts, 0)
    assert Polygon(r.cell).hausdorff_distance(ref) < 1e-6  # the same polygon (no overlay op)
    assert abs(Polygon(r.cell).area - ref.area) < 1e-9
    coords = np.array(ref.exterior.coords)[:-1]
    if not ref.exterior.is_ccw:
        coords = coords[::-1]

    def phi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d2 = (x[:, None] - P.basis.means[:, 0]) ** 2 + (y[:, None] - P.basis.means[:, 1]) ** 2
        return np.exp(-d2 / (2 * P.basis.sigma2)) @ a

    mass = float(polygon_integral(coords, phi, order=30))
    cx = float(polygon_integral(coords, lambda x, y: x * phi(x, y), order=30)) / mass
    cy = float(polygon_integral(coords, lambda x, y: y * phi(x, y), order=30)) / mass
    assert np.hypot(*(r.integrals.centroid - (cx, cy))) < 1e-7
    assert ref.buffer(1e-12).contains(Point(cx, cy))
    ex, ey = cx - pts[0, 0], cy - pts[0, 1]
    theta = math.atan2(ey, ex)
    alpha = math.remainder(theta - heading, 2 * math.pi)
    rho = math.hypot(ex, ey)
    assert r.steering.rho == pytest.approx(rho, abs=1e-7)
    if rho > 2 * P.parking_radius(P.region.area) and abs(abs(alpha) - math.pi) > 1e-6:
        # the centroids agree to 1e-7 m, so the bearing of a centroid rho away to 1e-7 / rho
        assert r.steering.alpha == pytest.approx(alpha, abs=max(1e-6, 2e-7 / rho))
        assert r.steering.u == pytest.approx(P.gamma * math.cos(alpha) * rho, abs=1e-6)
    assert np.all(np.isfinite(r.state.a_hat)) and np.min(r.state.a_hat) >= P.beta
    assert set(r.neighbours) <= set(peers)


def test_geometry_cache_hit_is_the_computation() -> None:
    rng = np.random.default_rng(4)
    a = rng.uniform(0.1, 4, M)
    peers = {f"p{i}": Peer(rng.uniform(0, 1, 2), a) for i in range(7)}
    cache = CellCache(P.region, P.basis)
    uncached = tick(0.4, 0.6, 0.2, a, peers)
    first = tick(0.4, 0.6, 0.2, a, peers, cache=cache)
    assert (cache.hits, cache.misses) == (0, 1)
    assert np.array_equal(first.cell, uncached.cell)
    assert np.array_equal(first.state.a_hat, uncached.state.a_hat)
    # the same positions in new arrays (as a new message brings them): a hit, same result
    again = {n: Peer(np.array(p.position), p.a_hat) for n, p in peers.items()}
    second = tick(0.4, 0.6, 0.2, a, again, cache=cache)
    assert (cache.hits, cache.misses) == (1, 1)
    assert np.array_equal(first.cell, second.cell) and first.neighbours == second.neighbours
    assert np.array_equal(first.state.a_hat, second.state.a_hat)
    assert not second.cell.flags.writeable and not second.integrals.g.flags.writeable
    # a peer that moved by one ulp is a miss, and its cell is the shapely one
    moved = dict(again, p0=Peer(np.nextafter(again["p0"].position, 2.0), a))
    third = tick(0.4, 0.6, 0.2, a, moved, cache=cache)
    assert (cache.hits, cache.misses) == (1, 2)
    pts = [(0.4, 0.6)] + [tuple(p.position) for p in moved.values()]
    ref = shapely.voronoi_polygons(MultiPoint(pts), extend_to=Polygon(P.region.vertices))
    mine = next(g for g in ref.geoms if g.contains(Point(0.4, 0.6)))
    mine = mine.intersection(Polygon(P.region.vertices))
    assert Polygon(third.cell).symmetric_difference(mine).area < 1e-12


def test_a_cache_belongs_to_one_region_and_basis() -> None:
    other = parse_coverage(
        {"region": [[0, 0], [2, 0], [2, 2], [0, 2]], "basis": {"grid": [8, 8], "sigma2": 0.05}}
    )
    with pytest.raises(ValueError, match="another region"):
        tick(0.4, 0.6, 0.2, np.ones(M), {}, cache=CellCache(other.region, P.basis))


def test_a_peer_from_plain_floats_is_the_peer_from_an_array() -> None:
    a = np.arange(4.0)
    direct, fast = Peer(np.array([0.25, -1.5e-300]), a), Peer.from_xy(0.25, -1.5e-300, a)
    assert fast.position_bytes == direct.position_bytes
    assert np.array_equal(fast.position, direct.position) and fast.a_hat is a
