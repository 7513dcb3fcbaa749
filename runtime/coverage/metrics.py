"""Fleet-wide metrics of section IV, computed centrally (sim, demo, monitor), never onboard.

rho_bar (26), consensus error c_a (27), coverage cost H (1) with f = |q - p|^2, the centralised
Lloyd iteration to a centroidal Voronoi configuration, and the prediction error of Theorem 2.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.geometry import Region, voronoi_partition
from adacov.runtime.coverage.quadrature import integrate_cell, polar_moment

FloatArray = npt.NDArray[np.float64]


def rho_bar(rhos: npt.ArrayLike) -> float:
    """Averaged distance to the centroids, eq. (26): (1/n) sum_i rho_i."""
    r = np.asarray(rhos, dtype=np.float64).reshape(-1)
    return float(r.mean()) if r.size else 0.0


def consensus_error(a_hats: npt.ArrayLike) -> float:
    """c_a of eq. (27): sum_i || sum_j (a_i - a_j) ||^2 = sum_i || n a_i - sum_j a_j ||^2."""
    A = np.asarray(a_hats, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] == 0:
        return 0.0
    d = A.shape[0] * A - A.sum(axis=0)
    return float(np.sum(d * d))


def coverage_cost(
    region: Region, positions: npt.ArrayLike, basis: GaussianBasis, a: npt.ArrayLike
) -> float:
    """H of eq. (1) with f(|q - p_i|) = |q - p_i|^2: sum_i J_{V_i, p_i} of (2)."""
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    cells = voronoi_partition(region, P)
    return float(sum(polar_moment(c, p, basis, a) for c, p in zip(cells, P, strict=True)))


def centroids(
    region: Region, positions: npt.ArrayLike, basis: GaussianBasis, a: npt.ArrayLike
) -> FloatArray:
    """C_{V_i} of (2) for every robot under the density K^T a (an empty cell keeps p_i)."""
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    cells = voronoi_partition(region, P)
    out = [integrate_cell(c, p, basis, a).centroid for c, p in zip(cells, P, strict=True)]
    return np.array(out).reshape(-1, 2)


def lloyd(
    region: Region,
    positions: npt.ArrayLike,
    basis: GaussianBasis,
    a: npt.ArrayLike,
    tol: float = 1e-9,
    max_iter: int = 5000,
) -> FloatArray:
    """Centralised Lloyd iteration p <- C_{V}(p) with the true density until max step < tol.

    Its fixed points are the centroidal Voronoi tessellations that minimise (1) locally (3).
    """
    P = np.array(positions, dtype=np.float64).reshape(-1, 2)
    for _ in range(max_iter):
        C = centroids(region, P, basis, a)
        step = float(np.max(np.hypot(*(C - P).T))) if len(P) else 0.0
        P = C
        if step < tol:
            break
    return P


def prediction_error(
    positions: npt.ArrayLike, a_hats: npt.ArrayLike, a: npt.ArrayLike, basis: GaussianBasis
) -> float:
    """Theorem 2's K(p_i)^T (a_hat_i - a), relative: mean_i |K(p_i)^T (a_hat_i - a)| / phi(p_i)."""
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    A = np.asarray(a_hats, dtype=np.float64).reshape(len(P), -1)
    K = basis.K_many(P)  # (n, m)
    a_true = np.asarray(a, dtype=np.float64)
    err = np.einsum("ij,ij->i", K, A - a_true[None, :])
    return float(np.mean(np.abs(err) / (K @ a_true))) if len(P) else 0.0
