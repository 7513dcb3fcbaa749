"""The paper's square-wave weighting w(tau) (section II-D): Lambda, lambda over a sliding window."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers.estimator import BASIS, PAPER, ZERO_G, M

from adacov.runtime.config import ConfigError
from adacov.runtime.coverage.estimator import EstimatorState, estimator_step, window_ticks
from adacov.runtime.coverage_config import parse_coverage


def density(centre: tuple[float, float]) -> np.ndarray:
    return 0.1 + 5.0 * np.exp(-np.sum((BASIS.means - centre) ** 2, axis=1) / 0.05)


@pytest.mark.parametrize("delta", [0.0, 0.3])
def test_window_keeps_exactly_the_last_readings(delta: float) -> None:
    """Oracle: the direct sum of dt e^{-delta (t - tau)} K K^T over the window's ticks only,
    with missing readings (w = 0) in it."""
    params = dataclasses.replace(PAPER, delta=delta, window_s=2.0)  # 20 ticks of 0.1 s
    N = window_ticks(params)
    assert N == 20
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 1, (75, 2))
    a = density((0.4, 0.6))
    readings = [None if k % 7 == 3 else float(BASIS.K(q) @ a) for k, q in enumerate(pts)]
    state = EstimatorState.initial(M, params.beta)
    for k, (q, phi) in enumerate(zip(pts, readings, strict=True)):
        state = estimator_step(params, state, BASIS.K(q), phi, ZERO_G, (0, 0), [])
        Lam, lam = np.zeros((M, M)), np.zeros(M)
        for j in range(max(0, k - N + 1), k + 1):
            if readings[j] is not None:
                w = params.dt * math.exp(-delta * (k - j) * params.dt)
                Kj = BASIS.K(pts[j])
                Lam += w * np.outer(Kj, Kj)
                lam += w * readings[j] * Kj
        assert np.allclose(state.Lambda, Lam, rtol=1e-12, atol=1e-13), k
        assert np.allclose(state.lam, lam, rtol=1e-12, atol=1e-12), k
        assert len(state.window) == min(k + 1, N)


def test_after_the_window_the_old_density_is_gone() -> None:
    """A switch from density A to B: one window later lambda = Lambda a_B (no trace of A), where
    exponential forgetting with delta = 1 still holds e^{-delta T} of A."""
    a_A, a_B = density((0.3, 0.3)), density((0.7, 0.7))
    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 1, (200, 2))

    def run(params: object) -> EstimatorState:
        state = EstimatorState.initial(M, PAPER.beta)
        for k, q in enumerate(pts):
            K = BASIS.K(q)
            phi = float(K @ (a_A if k < 100 else a_B))
            state = estimator_step(params, state, K, phi, ZERO_G, (0, 0), [])  # type: ignore[arg-type]
        return state

    window = run(dataclasses.replace(PAPER, delta=0.0, window_s=5.0))
    resid = window.lam - window.Lambda @ a_B
    assert np.linalg.norm(resid) <= 1e-12 * np.linalg.norm(window.lam)
    forget = run(dataclasses.replace(PAPER, delta=1.0))
    resid = forget.lam - forget.Lambda @ a_B
    assert np.linalg.norm(resid) > 1e-6 * np.linalg.norm(forget.lam)  # e^-10 of A is left


def test_window_config() -> None:
    base = {"region": [[0, 0], [1, 0], [1, 1], [0, 1]], "basis": {"grid": [2, 2], "sigma2": 0.1}}
    off = parse_coverage(base)
    assert off.window_s == math.inf and window_ticks(off) == 0
    on = parse_coverage({**base, "estimator": {"window_s": 20.0, "delta": 0.0}})
    assert on.window_s == 20.0 and window_ticks(on) == 200
    assert on.fingerprint() != off.fingerprint()
    assert parse_coverage({**base, "estimator": {"window_s": None}}).fingerprint() == (
        off.fingerprint()
    )
    for bad in (0.05, -1.0, 1e5, "long"):
        with pytest.raises(ConfigError) as exc:
            parse_coverage({**base, "estimator": {"window_s": bad}})
        assert "coverage.estimator.window_s" in str(exc.value)
