"""Fleet metrics (1), (26), (27), Lloyd and the prediction error, against closed forms."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.metrics import (
    centroids,
    consensus_error,
    coverage_cost,
    lloyd,
    prediction_error,
    rho_bar,
)
from adacov.runtime.coverage_config import parse_region

SQUARE = parse_region([[0, 0], [1, 0], [1, 1], [0, 1]])
FLAT = GaussianBasis([[0.5, 0.5]], 1e14)  # phi = a to ~1e-15: a uniform density
PAPER_BASIS = GaussianBasis.grid(SQUARE, 8, 8, 0.05)


def test_rho_bar_is_the_mean() -> None:
    assert rho_bar([0.1, 0.2, 0.6]) == pytest.approx(0.3)
    assert rho_bar([]) == 0.0


def test_consensus_error_matches_the_double_sum_of_27() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 7))
    brute = sum(
        float(np.sum(sum((A[i] - A[j] for j in range(5)), np.zeros(7)) ** 2)) for i in range(5)
    )
    assert consensus_error(A) == pytest.approx(brute, rel=1e-12)
    assert consensus_error(np.tile(A[0], (4, 1))) == pytest.approx(0.0, abs=1e-20)
    # two robots, a scalar parameter differing by d: each term is d^2, so c_a = 2 d^2
    assert consensus_error([[1.0], [4.0]]) == pytest.approx(18.0)


def test_coverage_cost_closed_forms_for_uniform_density() -> None:
    # one robot at the centre: ∫∫ (x - .5)^2 + (y - .5)^2 = 1/6
    assert coverage_cost(SQUARE, [[0.5, 0.5]], FLAT, [1.0]) == pytest.approx(1 / 6, rel=1e-10)
    # two robots splitting the square: 2 * (0.5^3/12 + 0.5/12)
    two = coverage_cost(SQUARE, [[0.25, 0.5], [0.75, 0.5]], FLAT, [3.0])
    assert two == pytest.approx(3.0 * 2 * (0.5**3 / 12 + 0.5 / 12), rel=1e-10)


def test_lloyd_reaches_a_centroidal_configuration_and_lowers_the_cost() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(0.1, 3.0, PAPER_BASIS.m)
    start = rng.uniform(0.1, 0.9, (8, 2))
    final = lloyd(SQUARE, start, PAPER_BASIS, a, tol=1e-10)
    assert np.max(np.abs(centroids(SQUARE, final, PAPER_BASIS, a) - final)) < 1e-8
    h0 = coverage_cost(SQUARE, start, PAPER_BASIS, a)
    h1 = coverage_cost(SQUARE, final, PAPER_BASIS, a)
    assert h1 < h0
    # (3): the gradient 2 M (p - C) vanishes, so small moves cannot lower H to first order
    for k in range(4):
        moved = final.copy()
        moved[k] += 1e-4 * rng.normal(size=2)
        assert coverage_cost(SQUARE, moved, PAPER_BASIS, a) > h1 - 1e-10


def test_lloyd_uniform_two_robots() -> None:
    final = lloyd(SQUARE, [[0.3, 0.45], [0.6, 0.55]], FLAT, [1.0])
    # a two-cell CVT of the square with a uniform density splits it into two 1/2 x 1 halves
    # (vertical here by the start), generators at the halves' centres
    assert np.allclose(np.sort(final[:, 0]), [0.25, 0.75], atol=1e-6)
    assert np.allclose(final[:, 1], 0.5, atol=1e-6)


def test_prediction_error() -> None:
    a = np.full(PAPER_BASIS.m, 0.5)
    P = np.array([[0.2, 0.3], [0.7, 0.8]])
    assert prediction_error(P, np.tile(a, (2, 1)), a, PAPER_BASIS) == 0.0
    # a_hat = 1.1 a everywhere: K^T(a_hat - a) / K^T a = 0.1 at every robot
    assert prediction_error(P, np.tile(1.1 * a, (2, 1)), a, PAPER_BASIS) == pytest.approx(0.1)
    wrong = np.tile(a, (2, 1))
    wrong[1] *= 1.4
    assert prediction_error(P, wrong, a, PAPER_BASIS) == pytest.approx(0.2)


def _creeping_start() -> tuple[np.ndarray, np.ndarray]:
    """30 robots near a CVT of the paper's density at 40 s, each moved by ~1 cm: Lloyd's slow
    modes dominate from here (the plain iteration takes hundreds of steps)."""
    rng = np.random.default_rng(3)
    a = 0.1 + rng.uniform(0.0, 3.0, PAPER_BASIS.m)
    rough = lloyd(SQUARE, rng.uniform(0.1, 0.9, (30, 2)), PAPER_BASIS, a, tol=1e-4, depth=0)
    return rough + 0.01 * rng.normal(size=rough.shape), a


def test_accelerated_lloyd_reaches_the_plain_iterations_fixed_point() -> None:
    start, a = _creeping_start()
    plain = lloyd(SQUARE, start, PAPER_BASIS, a, tol=1e-10, depth=0)
    fast = lloyd(SQUARE, start, PAPER_BASIS, a, tol=1e-10)
    for P in (plain, fast):
        assert np.max(np.abs(centroids(SQUARE, P, PAPER_BASIS, a) - P)) < 1e-8
    h_plain = coverage_cost(SQUARE, plain, PAPER_BASIS, a)
    assert coverage_cost(SQUARE, fast, PAPER_BASIS, a) == pytest.approx(h_plain, rel=1e-10)
    assert np.max(np.abs(fast - plain)) < 1e-6  # the same local optimum, not another one


def test_accelerated_lloyd_needs_fewer_partitions_and_never_raises_h() -> None:
    start, a = _creeping_start()
    budget = 60  # partitions: too few for the plain iteration from this start
    plain = lloyd(SQUARE, start, PAPER_BASIS, a, tol=1e-10, max_iter=budget, depth=0)
    fast = lloyd(SQUARE, start, PAPER_BASIS, a, tol=1e-10, max_iter=budget)

    def residual(P: np.ndarray) -> float:
        return float(np.max(np.hypot(*(centroids(SQUARE, P, PAPER_BASIS, a) - P).T)))

    assert residual(fast) < 0.01 * residual(plain)
    # a run cut after k partitions is the first k of a longer one: H along it never rises
    costs = [
        coverage_cost(SQUARE, lloyd(SQUARE, start, PAPER_BASIS, a, max_iter=k), PAPER_BASIS, a)
        for k in range(1, 40, 3)
    ]
    assert all(later <= earlier + 1e-15 for earlier, later in itertools.pairwise(costs))
    assert costs[-1] < costs[0]
