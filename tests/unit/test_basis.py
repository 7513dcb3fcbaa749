"""Gaussian basis (24): grid layout and separable evaluation vs the direct formula."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage_config import parse_region

LAB = parse_region([[0, 0], [4.7, 0], [4.7, 6.6], [0, 6.6]])


def direct_K(means: np.ndarray, sigma2: float, q: np.ndarray) -> np.ndarray:
    d2 = ((q[:, None, :] - means[None, :, :]) ** 2).sum(axis=-1)
    return np.exp(-d2 / (2 * sigma2))


def test_grid_layout_is_row_major_cell_centres() -> None:
    b = GaussianBasis.grid(LAB, 8, 8, 0.7)
    assert b.m == 64
    for r in range(8):
        for c in range(8):
            mx, my = b.means[r * 8 + c]
            assert mx == pytest.approx((c + 0.5) * 4.7 / 8)
            assert my == pytest.approx((r + 0.5) * 6.6 / 8)
    b2 = GaussianBasis.grid(LAB, 3, 2, 0.7)
    assert b2.m == 6
    assert np.allclose(b2.means[1], [1.5 * 4.7 / 3, 0.25 * 6.6])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_separable_equals_direct(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # a grid and an irregular basis (every mean coordinate distinct)
    for b in (GaussianBasis.grid(LAB, 8, 8, 0.7), GaussianBasis(rng.uniform(0, 5, (17, 2)), 0.3)):
        q = rng.uniform(-1, 7, (25, 2))
        ref = direct_K(b.means, b.sigma2, q)
        assert np.allclose(b.K_many(q), ref, rtol=1e-13, atol=1e-300)
        assert np.allclose(b.K(q[3]), ref[3], rtol=1e-13)
        a = rng.uniform(0.1, 3, b.m)
        assert b.phi(q[0], a) == pytest.approx(float(ref[0] @ a), rel=1e-13)


def test_peak_value_and_float64() -> None:
    b = GaussianBasis.grid(LAB, 8, 8, 0.7)
    K = b.K(b.means[9])
    assert K.dtype == np.float64
    assert K[9] == 1.0
    assert np.all(K <= 1.0) and np.all(K > 0)


@pytest.mark.parametrize(
    ("means", "sigma2"),
    [([[0, 0, 0]], 1.0), ([], 1.0), ([[0, 0]], 0.0), ([[0, 0]], -1.0), ([[0, np.nan]], 1.0)],
)
def test_rejects_bad_arguments(means: list, sigma2: float) -> None:
    with pytest.raises(ValueError):
        GaussianBasis(means, sigma2)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_weighted_sum_equals_K_transpose_W(seed: int, c: int) -> None:
    rng = np.random.default_rng(seed)
    irregular = GaussianBasis(rng.uniform(0, 5, (9, 2)), 0.4)
    for b in (GaussianBasis.grid(LAB, 8, 8, 0.7), GaussianBasis.grid(LAB, 3, 5, 0.2), irregular):
        q = rng.uniform(-1, 7, (40, 2))
        W = rng.normal(size=(40, c))
        ref = direct_K(b.means, b.sigma2, q).T @ W
        assert np.allclose(b.weighted_sum(q[:, 0], q[:, 1], W), ref, rtol=1e-12, atol=1e-14)


def _moments_by_weighted_sum(b: GaussianBasis, off: np.ndarray, w: np.ndarray, o, p):
    x, y = o[0] + off[0], o[1] + off[1]
    W = np.column_stack([w, w * (x - p[0]), w * (y - p[1])])
    G = direct_K(b.means, b.sigma2, np.column_stack([x, y])).T @ W
    return G[:, 0], G[:, 1:]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["grid", "permuted", "oblong", "scattered"]))
def test_cell_moments_equal_the_direct_sums(seed: int, layout: str) -> None:
    rng = np.random.default_rng(seed)
    grid = GaussianBasis.grid(LAB, 8, 8, 0.7)
    means = {
        "grid": grid.means,
        "permuted": grid.means[rng.permutation(64)],  # not row-major: gathered by index
        "oblong": GaussianBasis.grid(LAB, 3, 5, 0.7).means,  # nx != ny
        "scattered": rng.uniform((0, 0), (4.7, 6.6), (20, 2)),
    }[layout]
    b = GaussianBasis(means, 0.7)
    off = rng.uniform(-1, 1, (2, 50))
    w = rng.uniform(0, 1, 50)
    o, p = rng.uniform(0, 4, 2), rng.uniform(0, 4, 2)
    int_K, g = b.cell_moments(off, w, o, p)
    ref_K, ref_g = _moments_by_weighted_sum(b, off, w, o, p)
    assert np.allclose(int_K, ref_K, rtol=1e-12, atol=1e-14)
    assert np.allclose(g, ref_g, rtol=1e-12, atol=1e-14)
    a = rng.uniform(0.1, 3, b.m)
    q = rng.uniform(0, 4, (30, 2))
    assert np.allclose(b.phi_xy(q[:, 0], q[:, 1], a), direct_K(means, 0.7, q) @ a, rtol=1e-12)
    assert np.allclose(b.K(q[0]), direct_K(means, 0.7, q[:1])[0], rtol=1e-12, atol=1e-300)


def test_phi_on_non_square_and_irregular_bases_and_pose_input() -> None:
    rng = np.random.default_rng(4)
    for b in (GaussianBasis.grid(LAB, 5, 3, 0.4), GaussianBasis.grid(LAB, 8, 8, 0.7)):
        a = rng.uniform(0.1, 3, b.m)
        for q in rng.uniform(-1, 7, (10, 2)):
            ref = float(direct_K(b.means, b.sigma2, q[None, :])[0] @ a)
            assert b.phi(q, a) == pytest.approx(ref, rel=1e-13)
            # a pose (x, y, heading) and a plain tuple give the density at (x, y)
            assert b.phi((float(q[0]), float(q[1]), 2.0), a) == pytest.approx(ref, rel=1e-13)
