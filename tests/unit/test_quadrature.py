"""Fan Gauss–Legendre quadrature: exactness for polynomials, centroids vs independent references."""

from __future__ import annotations

import math
from fractions import Fraction
from math import comb

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import integrate
from shapely.geometry import MultiPoint, Polygon

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.geometry import voronoi_cell, voronoi_partition
from adacov.runtime.coverage.quadrature import (
    DEFAULT_ORDER,
    integrate_cell,
    polar_moment,
    polygon_integral,
)
from adacov.runtime.coverage_config import parse_region

SQUARE = parse_region([[0, 0], [1, 0], [1, 1], [0, 1]])
PAPER_BASIS = GaussianBasis.grid(SQUARE, 8, 8, 0.05)


def paper_a(t_s: float = 40.0) -> np.ndarray:
    """The paper's expanding-circle parameters (docs/algorithm.md, Scenarios) at a switch time."""
    r = 0.4 - 0.3 * math.exp(-0.05 * t_s)
    ang = np.arange(16) * 2 * math.pi / 16
    b = np.column_stack([0.5 + r * np.cos(ang), 0.5 + r * np.sin(ang)])
    d2 = ((PAPER_BASIS.means[:, None, :] - b[None]) ** 2).sum(-1)
    return 0.1 + 10 / 16 * np.exp(-d2 / (2 * 0.05)).sum(axis=1)


def monomial_integral(poly: np.ndarray, a: int, b: int) -> float:
    """∫∫ x^a y^b dA by Green's theorem, ∮ x^(a+1) y^b / (a+1) dy, in exact rational arithmetic
    on the vertices' floats (a float-coefficient expansion loses 1e-8 at degree 14)."""
    pts = [(Fraction(float(x)), Fraction(float(y))) for x, y in poly]
    total = Fraction(0)
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        dx, dy = x1 - x0, y1 - y0
        # ∫_0^1 (x0 + dx t)^(a+1) (y0 + dy t)^b dt, term by term of both binomial expansions
        xs = [comb(a + 1, i) * x0 ** (a + 1 - i) * dx**i for i in range(a + 2)]
        ys = [comb(b, j) * y0 ** (b - j) * dy**j for j in range(b + 1)]
        edge = sum(xi * yj / (i + j + 1) for i, xi in enumerate(xs) for j, yj in enumerate(ys))
        total += edge * dy / (a + 1)
    return float(total)


def ccw_hull(pts: np.ndarray) -> np.ndarray:
    ring = MultiPoint(pts).convex_hull.exterior
    v = np.array(ring.coords)[:-1]
    return v if ring.is_ccw else v[::-1]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 8))
def test_exact_for_polynomials_up_to_degree(seed: int, order: int) -> None:
    rng = np.random.default_rng(seed)
    poly = ccw_hull(rng.uniform(-1, 2, (8, 2)))
    assume(Polygon(poly).area > 1e-2)
    degree = 2 * order - 2
    for a in range(degree + 1):
        b = degree - a  # the hardest monomials: top total degree
        exact = monomial_integral(poly, a, b)
        got = float(polygon_integral(poly, lambda x, y, a=a, b=b: x**a * y**b, order=order))
        scale = float(np.max(np.abs(poly))) ** degree * Polygon(poly).area
        assert got == pytest.approx(exact, rel=1e-10, abs=1e-12 * scale)


def test_not_exact_beyond_degree() -> None:
    # The claimed degree is sharp: one degree more is visibly wrong (so the test above bites).
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.2, 1.0]])
    order = 3
    exact = monomial_integral(tri, 2 * order - 1, 0)
    got = float(polygon_integral(tri, lambda x, y: x ** (2 * order - 1), order=order))
    assert abs(got - exact) > 1e-8


def test_uniform_density_centroid_equals_shapely() -> None:
    flat = GaussianBasis([[0.5, 0.5]], 1e14)  # K = 1 to ~1e-15 over the cells
    rng = np.random.default_rng(7)
    for _ in range(20):
        poly = ccw_hull(rng.uniform(0, 1, (9, 2)))
        p = poly.mean(axis=0)
        res = integrate_cell(poly, p, flat, [2.5])
        shp = Polygon(poly)
        assert res.mass == pytest.approx(2.5 * shp.area, rel=1e-12)
        assert np.allclose(res.centroid, [shp.centroid.x, shp.centroid.y], atol=1e-12)


def _reference_integrals(cell: np.ndarray, p: np.ndarray, a: np.ndarray) -> tuple:
    """Very high order reference (30 x 30 per triangle, around the vertex mean)."""
    K = polygon_integral(cell, lambda x, y: PAPER_BASIS.K_xy(x, y), order=30)
    gx = polygon_integral(cell, lambda x, y: PAPER_BASIS.K_xy(x, y) * (x - p[0])[:, None], 30)
    gy = polygon_integral(cell, lambda x, y: PAPER_BASIS.K_xy(x, y) * (y - p[1])[:, None], 30)
    mass = float(a @ K)
    centroid = p + np.array([a @ gx, a @ gy]) / mass
    return K, np.column_stack([gx, gy]), mass, centroid


def test_fixed_order_five_is_accurate_on_small_cells() -> None:
    cell, _ = voronoi_cell(SQUARE, (0.3, 0.3), {"x": (0.5, 0.35), "y": (0.25, 0.55)})
    a = paper_a()
    res = integrate_cell(cell, (0.3, 0.3), PAPER_BASIS, a, order=DEFAULT_ORDER)
    assert np.hypot(*(res.centroid - _reference_integrals(cell, np.array([0.3, 0.3]), a)[3])) < 1e-8


def test_high_order_reference_agrees_with_dblquad() -> None:
    a = paper_a()
    tri = np.array([[0.1, 0.2], [0.7, 0.15], [0.4, 0.8]])

    def phi(y: float, x: float) -> float:
        return float(PAPER_BASIS.K_xy([x], [y])[0] @ a)

    # Split at the middle vertex's x so each piece has straight lower and upper limits.
    (x0, y0), (x1, y1), (x2, y2) = sorted(map(tuple, tri))

    def line(xa: float, ya: float, xb: float, yb: float):
        return lambda x: ya + (yb - ya) * (x - xa) / (xb - xa)

    lo1, hi1 = sorted([line(x0, y0, x1, y1), line(x0, y0, x2, y2)], key=lambda f: f(x0 + 1e-3))
    lo2, hi2 = sorted([line(x1, y1, x2, y2), line(x0, y0, x2, y2)], key=lambda f: f(x2 - 1e-3))
    opts = {"epsabs": 1e-13, "epsrel": 1e-13}
    mass = integrate.dblquad(phi, x0, x1, lo1, hi1, **opts)[0]
    mass += integrate.dblquad(phi, x1, x2, lo2, hi2, **opts)[0]
    _, _, ref_mass, _ = _reference_integrals(tri, tri.mean(axis=0), a)
    assert ref_mass == pytest.approx(mass, rel=1e-12)


def test_centroid_error_on_random_voronoi_cells() -> None:
    """Default order vs the reference over >= 200 cells of the paper's density."""
    rng = np.random.default_rng(11)
    errors, k_errors = [], []
    for t_s in (0.0, 20.0, 40.0, 100.0):
        a = paper_a(t_s)
        for _ in range(3):
            pts = rng.uniform(0.05, 0.95, (20, 2))
            for cell, p in zip(voronoi_partition(SQUARE, pts), pts, strict=True):
                res = integrate_cell(cell, p, PAPER_BASIS, a)
                K, g, mass, centroid = _reference_integrals(cell, p, a)
                errors.append(float(np.hypot(*(res.centroid - centroid))))
                k_errors.append(float(np.max(np.abs(res.int_K - K)) / np.max(K)))
                assert res.mass == pytest.approx(mass, rel=1e-7)
                assert np.allclose(res.g, g, atol=2e-5 * np.max(np.abs(g)))
    assert len(errors) >= 200
    # measured: median 9e-13, max 8e-11 (targets: median 1e-6, max 1e-4)
    assert np.median(errors) <= 1e-11
    assert np.max(errors) <= 1e-9
    assert np.max(k_errors) <= 1e-6


def test_large_cells_get_enough_points() -> None:
    """Few robots mean big cells (several sigma across): the order grows with the cell."""
    rng = np.random.default_rng(12)
    a = paper_a(100.0)
    worst = 0.0
    for n in (1, 2, 3, 4):
        for _ in range(5):
            pts = rng.uniform(0.0, 1.0, (n, 2))
            for cell, p in zip(voronoi_partition(SQUARE, pts), pts, strict=True):
                centroid = _reference_integrals(cell, p, a)[3]
                res = integrate_cell(cell, p, PAPER_BASIS, a)
                worst = max(worst, float(np.hypot(*(res.centroid - centroid))))
    assert worst < 1e-8


def test_moments_are_consistent_and_outside_p_is_handled() -> None:
    a = paper_a()
    cell, _ = voronoi_cell(SQUARE, (0.3, 0.3), {"x": (0.7, 0.4), "y": (0.2, 0.8)})
    for p in (np.array([0.3, 0.3]), np.array([0.9, 0.9]), cell[0]):  # inside, outside, vertex
        res = integrate_cell(cell, p, PAPER_BASIS, a)
        K, g, mass, centroid = _reference_integrals(cell, p, a)
        assert res.mass == pytest.approx(float(a @ res.int_K), rel=1e-13)
        assert np.allclose(res.first_moment, res.mass * res.centroid, rtol=1e-12)
        assert np.allclose(res.centroid, centroid, atol=1e-8)
        assert np.allclose(res.g, g, atol=2e-5 * np.max(np.abs(g)))


def test_polar_moment_analytic_uniform() -> None:
    flat = GaussianBasis([[0.0, 0.0]], 1e14)
    square = SQUARE.vertices
    assert polar_moment(square, (0.5, 0.5), flat, [1.0]) == pytest.approx(1 / 6, rel=1e-12)
    # About a corner: ∫∫ x^2 + y^2 = 2/3.
    assert polar_moment(square, (0.0, 0.0), flat, [1.0]) == pytest.approx(2 / 3, rel=1e-12)


def test_empty_cell_integrals() -> None:
    res = integrate_cell(np.zeros((0, 2)), (0.2, 0.3), PAPER_BASIS, paper_a())
    assert res.mass == 0.0
    assert np.allclose(res.centroid, (0.2, 0.3))
    assert res.int_K.shape == (64,) and res.g.shape == (64, 2)
    assert polar_moment(np.zeros((0, 2)), (0.2, 0.3), PAPER_BASIS, paper_a()) == 0.0


def test_fan_offsets_are_the_fan_rule_nodes() -> None:
    from adacov.runtime.coverage.quadrature import fan_offsets, quadrature_points

    cell = np.array([[0.1, 0.1], [0.6, 0.05], [0.8, 0.5], [0.4, 0.9], [0.05, 0.6]])
    apex = np.array([0.35, 0.4])
    for order in (2, 5, 9):
        x, y, w = quadrature_points(cell, apex, order)
        off, w2 = fan_offsets(cell, apex, order)
        assert np.allclose(apex[0] + off[0], x, atol=1e-15)
        assert np.allclose(apex[1] + off[1], y, atol=1e-15)
        assert np.allclose(w2, w, rtol=1e-14)
        assert w2.sum() == pytest.approx(Polygon(cell).area, rel=1e-13)


def test_fixed_density_terms_of_a_partition_match_the_reference_and_shapely() -> None:
    """M, the centroid and J of every cell of a 30-robot partition, all cells in one pass,
    against the order-30 reference (itself checked against dblquad above) and, for a uniform
    density, shapely's area and centroid; the per-cell fallback (a non-grid basis) agrees too."""
    from adacov.runtime.coverage.fleet_moments import many_fixed_density
    from adacov.runtime.coverage.quadrature import fixed_density_terms

    rng = np.random.default_rng(5)
    P = rng.uniform(0.02, 0.98, (30, 2))
    cells = voronoi_partition(SQUARE, P)
    a = paper_a(20.0)
    terms = many_fixed_density(cells, P, PAPER_BASIS, a)
    C = terms.centroids(P)
    for i, (cell, p) in enumerate(zip(cells, P, strict=True)):
        _, _, mass, centroid = _reference_integrals(cell, p, a)
        assert terms.mass[i] == pytest.approx(mass, rel=1e-9)
        assert np.hypot(*(C[i] - centroid)) < 1e-9
        J = polygon_integral(
            cell,
            lambda x, y, p=p: PAPER_BASIS.phi_xy(x, y, a) * ((x - p[0]) ** 2 + (y - p[1]) ** 2),
            30,
        )
        assert terms.polar[i] == pytest.approx(float(J), rel=1e-9)
    flat = GaussianBasis([[0.5, 0.5]], 1e14)  # not a grid: the per-cell path; phi = 2 to 1e-15
    uniform = many_fixed_density(cells, P, flat, [2.0])
    shapes = [Polygon(c) for c in cells]
    assert np.allclose(uniform.mass, [2.0 * s.area for s in shapes], rtol=1e-12)
    assert np.allclose(uniform.centroids(P), [s.centroid.coords[0] for s in shapes], atol=1e-12)
    per_cell = fixed_density_terms(cells, P, PAPER_BASIS, a)
    assert np.allclose(per_cell.polar, terms.polar, rtol=1e-12)
    assert np.allclose(per_cell.rel, terms.rel, rtol=1e-10, atol=1e-15)


def test_fixed_density_terms_of_an_empty_cell_are_zero_and_keep_p() -> None:
    from adacov.runtime.coverage.fleet_moments import many_fixed_density

    P = np.array([[0.2, 0.3], [0.6, 0.6]])
    cells = [np.zeros((0, 2)), voronoi_cell(SQUARE, P[1], {})[0]]
    terms = many_fixed_density(cells, P, PAPER_BASIS, paper_a())
    assert terms.mass[0] == 0.0 and terms.polar[0] == 0.0
    assert np.array_equal(terms.centroids(P)[0], P[0])
    assert terms.mass[1] > 0
