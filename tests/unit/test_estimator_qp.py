"""The projection of (31): the active-set, primal and box solvers of the semi-implicit step
against the KKT conditions and an independent bounded least-squares solution."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.estimator import qp_oracle
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.coverage.estimator import (
    project_active_set,
)


def random_qp(seed: int, m: int) -> tuple[np.ndarray, np.ndarray, np.random.Generator]:
    """A random strictly convex QP like the estimator's: S = D + g KᵀK, a linear term c, and
    the generator (the tests draw their warm starts from the same stream)."""
    rng = np.random.default_rng(seed)
    Kmat = rng.uniform(0, 1, (rng.integers(1, m + 3), m))
    S = np.diag(rng.uniform(0.5, 2.0, m)) + rng.uniform(1, 100) * Kmat.T @ Kmat
    return S, rng.normal(0, 3, m), rng


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 20))
def test_active_set_is_the_kkt_point(seed: int, m: int) -> None:
    S, c, rng = random_qp(seed, m)
    beta = 0.1
    x = project_active_set(S, c, beta)
    mu = S @ x - c
    assert np.all(x >= beta - 1e-12)
    free = x > beta + 1e-9
    scale = 1 + np.max(np.abs(c))
    assert np.all(np.abs(mu[free]) <= 1e-8 * scale)  # stationary in the free entries
    assert np.all(mu[~free] >= -1e-8 * scale)  # clipped entries are pushed against beta
    assert np.allclose(x, qp_oracle(S, c, beta), atol=1e-7 * scale)
    warm = project_active_set(S, c, beta, start=rng.uniform(size=m) < 0.5)
    assert np.allclose(warm, x, atol=1e-9 * scale)


def _kkt(S: np.ndarray, c: np.ndarray, x: np.ndarray, beta: float) -> None:
    mu = S @ x - c
    scale = 1 + np.max(np.abs(c))
    free = x > beta + 1e-9
    assert np.all(x >= beta - 1e-12)
    assert np.all(np.abs(mu[free]) <= 1e-8 * scale)
    assert np.all(mu[~free] >= -1e-8 * scale)


def _counting_solves(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    from adacov.runtime.coverage import estimator

    calls = [0]
    solve = estimator._solve_spd

    def counted(S: np.ndarray, c: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return solve(S, c)

    monkeypatch.setattr(estimator, "_solve_spd", counted)
    return calls


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_weakly_active_entries_do_not_make_the_active_set_cycle(seed: int) -> None:
    # x* has entries at beta whose multiplier is zero (weakly active) next to strictly active
    # ones: the degenerate tie a settled, parked robot produces. Round-off decides which side
    # such an entry falls on; the method must still stop at once, at a KKT point.
    with pytest.MonkeyPatch.context() as mp:
        calls = _counting_solves(mp)
        rng = np.random.default_rng(seed)
        m, beta = 24, 0.1
        Kmat = rng.uniform(0, 1, (3, m))
        S = np.eye(m) + 100 * Kmat.T @ Kmat
        x_star = beta + rng.uniform(0, 3, m)
        held = rng.uniform(size=m) < 0.4
        x_star[held] = beta
        mu = np.where(held, rng.uniform(0.5, 5, m), 0.0)
        weak = np.flatnonzero(held)[:2]
        mu[weak] = 0.0
        c = S @ x_star - mu
        for start in (None, held, x_star <= beta):
            calls[0] = 0
            x = project_active_set(S, c, beta, start=start)
            _kkt(S, c, x, beta)
            assert np.allclose(x, x_star, atol=1e-8 * (1 + np.max(np.abs(c))))
            assert calls[0] <= 6  # the cycling version ran into its 50-iteration cap


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 20))
def test_primal_active_set_is_the_kkt_point(seed: int, m: int) -> None:
    from adacov.runtime.coverage.estimator import primal_active_set

    S, c, rng = random_qp(seed, m)
    beta = 0.1
    scale = 1 + np.max(np.abs(c))
    ref = qp_oracle(S, c, beta)
    for free in (None, rng.uniform(size=m) < 0.5, np.ones(m, dtype=bool)):
        x = primal_active_set(S, c, beta, free=free)
        _kkt(S, c, x, beta)
        assert np.allclose(x, ref, atol=1e-7 * scale)


def test_active_set_hands_over_to_the_primal_method(monkeypatch: pytest.MonkeyPatch) -> None:
    # with no primal-dual sweep allowed, every constrained problem takes the fallback path
    from adacov.runtime.coverage import estimator

    monkeypatch.setattr(estimator, "MAX_ACTIVE_SET_ITER", 0)
    rng = np.random.default_rng(11)
    m = 12
    Kmat = rng.uniform(0, 1, (4, m))
    S = np.eye(m) + 50 * Kmat.T @ Kmat
    c = rng.normal(0, 3, m)
    x = project_active_set(S, c, 0.1, start=rng.uniform(size=m) < 0.5)
    _kkt(S, c, x, 0.1)
    assert np.allclose(x, qp_oracle(S, c, 0.1), atol=1e-7 * (1 + np.max(np.abs(c))))


def test_tiny_multiplier_does_not_make_the_active_set_cycle(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The unconstrained minimiser has one entry 1e-11 below beta (beyond the x tolerance) and
    # holding it at beta leaves a multiplier of 1e-11 (inside the mu tolerance, which scales
    # with |c|): with "stay while mu > tol" the entry flipped in and out until the 50-sweep cap,
    # as it did every tick in a 20-robot fleet held still (paused daemons).
    calls = _counting_solves(monkeypatch)
    rng = np.random.default_rng(3)
    m, beta = 16, 0.1
    Kmat = rng.uniform(0, 1, (3, m))
    S = np.eye(m) + 0.01 * Kmat.T @ Kmat
    x_free = 10 + rng.uniform(0, 90, m)  # |c| ~ 100: tol_mu ~ 1e-10
    x_free[5] = beta - 1e-11
    c = S @ x_free
    x = project_active_set(S, c, beta)
    _kkt(S, c, x, beta)
    assert x[5] == beta
    assert calls[0] <= 3


def test_scratch_solve_falls_back_to_lu_for_an_indefinite_system() -> None:
    from adacov.runtime.coverage.estimator import _solve_scratch

    S0 = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 3.0]])  # eigenvalues -1, 3, 3
    c = np.array([1.0, -2.0, 0.5])
    built = []

    def build() -> np.ndarray:
        built.append(1)
        return S0.copy()

    x = _solve_scratch(build, c)
    assert np.allclose(S0 @ x, c, atol=1e-12)  # the exact solution, not a Cholesky of garbage
    assert len(built) == 2  # the first copy was factored in place, the LU got a fresh one
    spd = np.array([[4.0, 1.0], [1.0, 3.0]])
    y = _solve_scratch(spd.copy, np.array([1.0, 2.0]))
    assert np.allclose(y, [1.0 / 11.0, 7.0 / 11.0], atol=1e-14)  # Cramer's rule


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 20))
def test_box_active_set_is_the_kkt_point(seed: int, m: int) -> None:
    """KKT of min 1/2 x'Sx - c'x on [beta, upper]: stationary where free, multiplier >= 0 at
    beta and <= 0 at upper; and the objective is no worse than L-BFGS-B's on the same box."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    Kmat = rng.uniform(0, 1, (rng.integers(1, m + 3), m))
    S = np.diag(rng.uniform(0.5, 2.0, m)) + rng.uniform(1, 100) * Kmat.T @ Kmat
    c = rng.normal(0, 30, m)
    beta, upper = 0.1, 1.5
    x = project_active_set(S, c, beta, upper=upper)
    mu = S @ x - c
    scale = 1 + np.max(np.abs(c))
    assert np.all(x >= beta - 1e-12) and np.all(x <= upper + 1e-12)
    at_lo, at_hi = x <= beta + 1e-9, x >= upper - 1e-9
    free = ~(at_lo | at_hi)
    assert np.all(np.abs(mu[free]) <= 1e-8 * scale)
    assert np.all(mu[at_lo] >= -1e-8 * scale) and np.all(mu[at_hi] <= 1e-8 * scale)

    def f(y: np.ndarray) -> float:
        return float(0.5 * y @ S @ y - c @ y)

    ref = minimize(f, np.full(m, beta), jac=lambda y: S @ y - c, bounds=[(beta, upper)] * m)
    assert f(x) <= f(ref.x) + 1e-9 * scale
    warm = project_active_set(S, c, beta, start=x <= beta, upper=upper, start_upper=x >= upper)
    assert np.allclose(warm, x, atol=1e-9 * scale)
