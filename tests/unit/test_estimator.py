"""Adaptation law: the explicit form fails, the semi-implicit form is bounded and correct."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.estimator import BASIS, PAPER, ZERO_G, M, qp_oracle, true_a, with_
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.coverage.estimator import (
    EstimatorState,
    consensus_gain_warning,
    estimator_step,
    explicit_euler_step,
)
from adacov.runtime.coverage.params import CoverageParams


def run_fixed_point(step, params: CoverageParams, n: int = 40) -> list[np.ndarray]:
    """A parked robot sensing phi at one point: the stiffest case for (30)."""
    p = np.array([0.4, 0.55])
    K = BASIS.K(p)
    phi = float(K @ true_a())
    state = EstimatorState.initial(M, params.beta)
    out = []
    for _ in range(n):
        state = step(params, state, K, phi, ZERO_G, (0.0, 0.0), [])
        out.append(state.a_hat.copy())
    return out


def test_explicit_euler_diverges_without_projection() -> None:
    hist = run_fixed_point(explicit_euler_step, with_(projection="off"), n=20)
    assert np.max(np.abs(hist[-1])) > 1e12


def test_explicit_euler_with_clip_flips_every_tick() -> None:
    hist = run_fixed_point(explicit_euler_step, with_(projection="clip"), n=40)
    at_beta = np.array([np.allclose(a, PAPER.beta) for a in hist])
    # docs/algorithm.md: it does not crash, it alternates between beta everywhere and huge values
    assert np.all(at_beta[1:] != at_beta[:-1])
    assert min(np.max(a) for a, b in zip(hist, at_beta, strict=True) if not b) > 100
    K = BASIS.K((0.4, 0.55))
    fit = [abs(float(K @ a) / float(K @ true_a()) - 1) for a in hist[-10:]]
    assert min(fit) > 0.5  # and never fits the reading


@pytest.mark.parametrize("projection", ["off", "clip", "active_set"])
def test_semi_implicit_is_bounded_and_fits_the_reading(projection: str) -> None:
    params = with_(projection=projection)
    hist = run_fixed_point(estimator_step, params, n=300)
    assert max(np.max(np.abs(a)) for a in hist) < 20 * np.max(true_a())
    K = BASIS.K((0.4, 0.55))
    assert float(K @ hist[-1]) == pytest.approx(float(K @ true_a()), rel=1e-6)
    if projection != "off":
        assert np.min(hist[-1]) >= PAPER.beta


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.1, 3.0), st.floats(0.02, 0.5))
def test_forgetting_bounds_lambda(seed: int, delta: float, dt: float) -> None:
    params = with_(delta=delta, dt=dt)
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 1, (60, 2))
    k_max2 = max(float(BASIS.K(q) @ BASIS.K(q)) for q in pts)
    bound = dt * k_max2 / (1 - math.exp(-delta * dt))
    state = EstimatorState.initial(M, params.beta)
    for q in pts:
        K = BASIS.K(q)
        state = estimator_step(params, state, K, float(K @ true_a()), ZERO_G, (0, 0), [])
        assert np.linalg.norm(state.Lambda, 2) <= bound * (1 + 1e-12)
        assert np.allclose(state.Lambda, state.Lambda.T)


def test_forgetting_bound_is_attained_under_constant_excitation() -> None:
    params = with_(delta=0.5, dt=0.2)
    K = BASIS.K((0.3, 0.6))
    state = EstimatorState.initial(M, params.beta)
    for _ in range(400):  # e^(-0.1 * 400) ~ 4e-18 of the start remains
        state = estimator_step(params, state, K, 1.0, ZERO_G, (0, 0), [])
    limit = params.dt * float(K @ K) / (1 - math.exp(-params.delta * params.dt))
    assert np.linalg.norm(state.Lambda, 2) == pytest.approx(limit, rel=1e-9)


def test_bad_reading_means_no_excitation() -> None:
    state = run_fixed_point(estimator_step, PAPER, n=5)
    s0 = EstimatorState(state[-1], np.eye(M), np.ones(M))
    decay = math.exp(-PAPER.delta * PAPER.dt)
    for bad in (None, float("nan"), float("inf")):
        s1 = estimator_step(PAPER, s0, BASIS.K((0.5, 0.5)), bad, ZERO_G, (0, 0), [])
        assert np.allclose(s1.Lambda, decay * np.eye(M))
        assert np.allclose(s1.lam, decay * np.ones(M))
        assert np.all(np.isfinite(s1.a_hat))


def test_consensus_pulls_estimates_together() -> None:
    # the paper's untrimmed sum (trim_f = 0): on a ring of degree 2, W-MSR with F = 1 may drop
    # both neighbours of an entry (a ring is not 3-robust, LeBlanc et al. 2013)
    params = with_(f_term=False, projection="off", trim_f=0)
    rng = np.random.default_rng(3)
    n = 6
    ring = [[(i - 1) % n, (i + 1) % n] for i in range(n)]
    states = [
        EstimatorState(rng.uniform(0.1, 5, M), np.zeros((M, M)), np.zeros(M)) for _ in range(n)
    ]
    mean0 = np.mean([s.a_hat for s in states], axis=0)

    def disagreement(sts: list[EstimatorState]) -> float:
        A = np.array([s.a_hat for s in sts])
        return float(np.sum((A - A.mean(axis=0)) ** 2))

    d_prev = disagreement(states)
    for _ in range(60):
        states = [
            estimator_step(
                params, s, BASIS.K((0.5, 0.5)), None, ZERO_G, (0, 0), [states[j].a_hat for j in nb]
            )
            for s, nb in zip(states, ring, strict=True)
        ]
        d = disagreement(states)
        assert d < d_prev
        d_prev = d
    assert (
        d_prev
        < 1e-3 * disagreement([EstimatorState(mean0, states[0].Lambda, states[0].lam)]) + 1e-2
    )
    assert np.allclose(np.mean([s.a_hat for s in states], axis=0), mean0)  # the sum is conserved


def test_sweep_learns_the_density_at_visited_points() -> None:
    """Theorem 2: K(p(tau))^T (a_hat - a) -> 0 wherever the robot sensed."""
    a = true_a()
    path = []
    for row, y in enumerate(np.linspace(0.05, 0.95, 7)):
        xs = np.arange(0.05, 0.95, 0.03)
        path += [(x, y) for x in (xs if row % 2 == 0 else xs[::-1])]
    K = BASIS.K_many(np.array(path))
    state = EstimatorState.initial(M, PAPER.beta)
    worst = []
    for _ in range(4):  # four passes over the lawnmower path
        for q in path:
            Kq = BASIS.K(q)
            state = estimator_step(PAPER, state, Kq, float(Kq @ a), ZERO_G, (0, 0), [])
        rel = np.abs(K @ (state.a_hat - a)) / (K @ a)
        worst.append(float(np.max(rel)))
    assert all(w1 < w0 for w0, w1 in zip(worst, worst[1:], strict=False))  # still shrinking
    assert worst[-1] < 1.5e-2 and np.median(rel) < 1.5e-3
    assert np.min(state.a_hat) >= PAPER.beta


def test_estimator_step_active_set_solves_the_projected_step() -> None:
    untrimmed = with_(trim_f=0)  # the paper's sum: one neighbour, kept in every entry
    rng = np.random.default_rng(5)
    state = EstimatorState.initial(M, PAPER.beta)
    a = true_a()
    for q in rng.uniform(0, 1, (30, 2)):
        K = BASIS.K(q)
        nb = [np.maximum(a + rng.normal(0, 0.5, M), 0.1)]
        v = rng.normal(0, 0.2, 2)
        g = rng.normal(0, 0.01, (M, 2))
        new = estimator_step(untrimmed, state, K, float(K @ a), g, v, nb)
        # the same quadratic written out from (9): implicit in Lambda, explicit elsewhere
        drift = g @ v + PAPER.zeta * (state.a_hat - nb[0])
        b = state.a_hat + PAPER.dt * PAPER.Gamma * (PAPER.xi * new.lam - drift)
        S = np.diag(1 / PAPER.Gamma) + PAPER.dt * PAPER.xi * new.Lambda
        assert np.allclose(new.a_hat, qp_oracle(S, b / PAPER.Gamma, PAPER.beta), atol=1e-7)
        state = new


def test_f_term_switch() -> None:
    s0 = EstimatorState(np.full(M, 2.0), np.zeros((M, M)), np.zeros(M))
    g = np.random.default_rng(1).normal(0, 0.1, (M, 2))
    v = np.array([0.3, -0.2])
    on = estimator_step(with_(projection="off"), s0, BASIS.K((0, 0)), None, g, v, [])
    off = estimator_step(with_(projection="off", f_term=False), s0, BASIS.K((0, 0)), None, g, v, [])
    assert np.allclose(off.a_hat, 2.0)
    assert np.allclose(on.a_hat, 2.0 - PAPER.dt * (g @ v))


def test_consensus_gain_warning() -> None:
    assert consensus_gain_warning(1.0, 0.1, 8) is None  # 1.6 < 2
    msg = consensus_gain_warning(1.0, 0.1, 19)
    assert msg is not None and "3.8" in msg
    assert consensus_gain_warning(1.0, 0.1, 10) is not None  # exactly 2 can oscillate
    assert consensus_gain_warning(0.0, 0.1, 100) is None


def test_initial_state() -> None:
    s = EstimatorState.initial(5, 0.3)
    assert np.all(s.a_hat == 0.3) and s.Lambda.shape == (5, 5) and not s.Lambda.any()
    assert not s.lam.any()


def test_step_from_a_free_estimate_that_would_cross_beta() -> None:
    # every entry above beta (the in-place fast path) but a drift that pushes some below it:
    # the step must still be the projected minimiser of the quadratic written out from (9)
    rng = np.random.default_rng(11)
    a0 = rng.uniform(0.15, 0.3, M)
    state = EstimatorState(a0, np.zeros((M, M)), np.zeros(M))
    g = rng.normal(0, 1.0, (M, 2))
    v = np.array([0.4, 0.1])
    K = BASIS.K((0.2, 0.7))
    new = estimator_step(PAPER, state, K, float(K @ a0), g, v, [])
    drift = g @ v
    b = a0 + PAPER.dt * PAPER.Gamma * (PAPER.xi * new.lam - drift)
    S = np.diag(1 / PAPER.Gamma) + PAPER.dt * PAPER.xi * new.Lambda
    unconstrained = np.linalg.solve(S, b / PAPER.Gamma)
    assert unconstrained.min() < PAPER.beta  # the case under test: infeasible without (31)
    assert new.a_hat.min() >= PAPER.beta - 1e-12
    assert np.allclose(new.a_hat, qp_oracle(S, b / PAPER.Gamma, PAPER.beta), atol=1e-7)
    # the state handed in is not touched by the in-place factorisation
    assert np.array_equal(state.a_hat, a0) and not state.Lambda.any()


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 3),
    st.lists(st.lists(st.integers(-5, 5), min_size=3, max_size=3), min_size=1, max_size=7),
    st.lists(st.integers(-5, 5), min_size=3, max_size=3),
)
def test_trimmed_disagreement_drops_the_f_extremes_beyond_a_i(
    F: int, values: list[list[int]], own: list[int]
) -> None:
    """Oracle, entry by entry with Python lists: the values above a_i sorted, the F largest
    dropped; below, the F smallest dropped; sum of (a_i - a_j) over the rest."""
    from adacov.runtime.coverage.estimator import trimmed_disagreement

    a = np.array(own, dtype=float)
    got = trimmed_disagreement(a, [np.array(v, dtype=float) for v in values], F)
    for e in range(3):
        column = [v[e] for v in values]
        above = sorted(x for x in column if x > own[e])
        below = sorted(x for x in column if x < own[e])
        kept = above[: max(len(above) - F, 0)] + below[F:] + [x for x in column if x == own[e]]
        assert got[e] == sum(own[e] - x for x in kept)


def test_one_faulty_neighbour_cannot_pull_outside_the_honest_values() -> None:
    """W-MSR with F = 1: with three honest neighbours and one at a_max, the consensus step moves
    a_i only within the range the honest values span (per entry)."""
    params = with_(f_term=False, projection="active_set", a_max=50.0, xi=0.0)
    rng = np.random.default_rng(4)
    own = EstimatorState(rng.uniform(1, 2, M), np.zeros((M, M)), np.zeros(M))
    honest = [rng.uniform(1, 2, M) for _ in range(3)]
    faulty = np.full(M, 50.0)
    new = estimator_step(params, own, BASIS.K((0.5, 0.5)), None, ZERO_G, (0, 0), [*honest, faulty])
    lo = np.minimum(own.a_hat, np.min(honest, axis=0))
    hi = np.maximum(own.a_hat, np.max(honest, axis=0))
    assert np.all(new.a_hat >= lo - 1e-12) and np.all(new.a_hat <= hi + 1e-12)
    plain = estimator_step(
        with_(f_term=False, xi=0.0, trim_f=0),
        own,
        BASIS.K((0.5, 0.5)),
        None,
        ZERO_G,
        (0, 0),
        [*honest, faulty],
    )
    assert np.all(plain.a_hat > hi)  # the untrimmed sum is pulled beyond every honest value


def test_own_estimate_stays_within_beta_and_a_max() -> None:
    params = with_(a_max=3.0)
    state = EstimatorState.initial(M, PAPER.beta)
    a = true_a() * 10  # a field brighter than the bound allows
    for q in np.random.default_rng(2).uniform(0, 1, (40, 2)):
        K = BASIS.K(q)
        state = estimator_step(params, state, K, float(K @ a), ZERO_G, (0, 0), [])
        assert np.all(state.a_hat >= PAPER.beta) and np.all(state.a_hat <= 3.0 + 1e-12)
    assert np.isclose(state.a_hat.max(), 3.0)  # the bound is reached, not merely respected
