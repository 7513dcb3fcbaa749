"""Fleet-wide metrics of section IV, computed centrally (sim, demo, monitor), never onboard.

rho_bar (26), consensus error c_a (27), coverage cost H (1) with f = |q - p|^2, the centralised
Lloyd iteration to a centroidal Voronoi configuration (Anderson-accelerated, never raising H),
and the prediction error of Theorem 2.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.fleet_moments import many_fixed_density
from adacov.runtime.coverage.geometry import Region, voronoi_partition
from adacov.runtime.coverage.quadrature import FixedDensityTerms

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
    return float(cell_costs(region, positions, basis, a).sum())


def cell_costs(
    region: Region, positions: npt.ArrayLike, basis: GaussianBasis, a: npt.ArrayLike
) -> FloatArray:
    """Each robot's term J_{V_i, p_i} of (1) (its share of H) under the density K^T a."""
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    return _terms(region, P, basis, a).polar


def centroids(
    region: Region, positions: npt.ArrayLike, basis: GaussianBasis, a: npt.ArrayLike
) -> FloatArray:
    """C_{V_i} of (2) for every robot under the density K^T a (an empty cell keeps p_i)."""
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    return _terms(region, P, basis, a).centroids(P)


def _terms(
    region: Region, P: FloatArray, basis: GaussianBasis, a: npt.ArrayLike
) -> FixedDensityTerms:
    return many_fixed_density(voronoi_partition(region, P), P, basis, a)


#: how many past steps the Anderson mixing of ``lloyd`` combines
LLOYD_DEPTH = 5


def lloyd(
    region: Region,
    positions: npt.ArrayLike,
    basis: GaussianBasis,
    a: npt.ArrayLike,
    tol: float = 1e-9,
    max_iter: int = 5000,
    depth: int = LLOYD_DEPTH,
) -> FloatArray:
    """Centralised Lloyd iteration p <- C_{V}(p) with the true density until max step < tol.

    Its fixed points are the centroidal Voronoi tessellations that minimise (1) locally (3).
    The plain step converges linearly, slowest along the gentle modes of H (a fleet creeping
    along a plateau takes thousands of steps), so each step is Anderson-mixed (type II) over
    the last ``depth`` steps, with an energy safeguard: a mixed point is kept only when it lies
    in Q and its H is below the current one; otherwise the plain step C_V(p), which never
    raises H, is taken and the history restarts. H therefore falls monotonically, as in the
    plain iteration, to a fixed point of the same map. ``depth`` 0: the plain iteration.
    ``max_iter`` counts the partitions evaluated.
    """
    P = np.array(positions, dtype=np.float64).reshape(-1, 2)
    if not len(P):
        return P
    terms = _terms(region, P, basis, a)
    H, C = float(terms.polar.sum()), terms.centroids(P)
    G_hist: list[FloatArray] = []  # the plain steps C_V(p) of the accepted iterates, flat
    F_hist: list[FloatArray] = []  # their residuals C_V(p) - p
    evaluations = 1
    while evaluations < max_iter:
        f = (C - P).ravel()
        if float(np.max(np.hypot(*(C - P).T))) < tol:
            break
        G_hist.append(C.ravel())
        F_hist.append(f)
        del G_hist[: -depth - 1], F_hist[: -depth - 1]
        trial = _anderson(G_hist, F_hist) if depth > 0 and len(F_hist) > 1 else None
        if trial is not None and region.contains_all(trial):
            t_terms = _terms(region, trial, basis, a)
            evaluations += 1
            t_H = float(t_terms.polar.sum())
            if t_H < H:
                P, H, C = trial, t_H, t_terms.centroids(trial)
                continue
            G_hist, F_hist = G_hist[-1:], F_hist[-1:]  # restart from the plain step
        P = C
        terms = _terms(region, P, basis, a)
        evaluations += 1
        H, C = float(terms.polar.sum()), terms.centroids(P)
    return P


def _anderson(G_hist: list[FloatArray], F_hist: list[FloatArray]) -> FloatArray | None:
    """The type-II Anderson point G_k - dG gamma, gamma = argmin |f_k - dF gamma| (least
    squares over the differences of the stored steps), as (n, 2); None if it is not finite."""
    dF = np.diff(np.array(F_hist), axis=0).T
    dG = np.diff(np.array(G_hist), axis=0).T
    gamma = np.linalg.lstsq(dF, F_hist[-1], rcond=None)[0]
    mixed = G_hist[-1] - dG @ gamma
    return mixed.reshape(-1, 2) if np.isfinite(mixed).all() else None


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


def _grid_samples(
    region: Region, basis: GaussianBasis, a: npt.ArrayLike, side: int
) -> tuple[FloatArray, FloatArray]:
    """Cell centres of a side x side grid over Q's bounding box that lie in Q, and phi there."""
    xmin, ymin, xmax, ymax = region.bounds
    xs = xmin + (np.arange(side) + 0.5) * (xmax - xmin) / side
    ys = ymin + (np.arange(side) + 0.5) * (ymax - ymin) / side
    X, Y = (g.ravel() for g in np.meshgrid(xs, ys))
    inside = np.all(np.outer(X, region._normals[:, 0]) + np.outer(Y, region._normals[:, 1])
                    >= region._offsets[None, :], axis=1)  # fmt: skip
    Q = np.column_stack((X[inside], Y[inside]))
    return Q, basis.phi_xy(Q[:, 0], Q[:, 1], a)


def _discrete_lloyd(Q: FloatArray, w: FloatArray, P: FloatArray, tol: float) -> FloatArray:
    """Weighted Lloyd (k-means) on samples Q with weights w: a cheap way into a basin."""
    for _step in range(500):
        owner = _tree_owner(P, Q)[1]
        mass = np.bincount(owner, w, len(P))
        C = np.column_stack([np.bincount(owner, w * Q[:, d], len(P)) for d in (0, 1)])
        C = np.where(mass[:, None] > 0, C / np.maximum(mass, 1e-300)[:, None], P)
        step = float(np.max(np.hypot(*(C - P).T)))
        P = np.asarray(C, dtype=np.float64)
        if step < tol:
            break
    return P


def best_lloyd(
    region: Region,
    basis: GaussianBasis,
    a: npt.ArrayLike,
    n: int,
    *,
    starts: int = 4,
    seed: int = 0,
    side: int = 100,
    polish_iter: int = 200,
) -> tuple[FloatArray, float]:
    """A global reference for H: a multi-start Lloyd, ``starts`` seeded starts drawn from the
    density, each run to its basin on a side x side sample grid; the best is polished by the
    exact ``lloyd`` (at most ``polish_iter`` steps). Returns its positions and H. Different
    starts end in different local optima, so this tells a poor optimum from a good one; it is
    no proof of the best."""
    Q, w = _grid_samples(region, basis, a, side)
    spacing = math.sqrt(region.area) / side
    best_P, best_H = np.zeros((0, 2)), math.inf
    for s in range(starts):
        rng = np.random.default_rng([seed, s])
        pick = rng.choice(len(Q), size=n, replace=False, p=w / w.sum())
        P0 = Q[pick] + rng.uniform(-0.5, 0.5, (n, 2)) * spacing
        P = _discrete_lloyd(Q, w, P0, 0.05 * spacing)
        owner = _tree_owner(P, Q)[1]
        cost = float(np.sum(w * np.sum((Q - P[owner]) ** 2, axis=1)))
        if cost < best_H:
            best_P, best_H = P, cost
    polished = lloyd(region, best_P, basis, a, tol=1e-6 * region.scale, max_iter=polish_iter)
    return polished, coverage_cost(region, polished, basis, a)


def _tree_owner(P: FloatArray, Q: FloatArray) -> tuple[FloatArray, npt.NDArray[np.intp]]:
    """Distance to and index of the nearest generator of every sample (its Voronoi owner)."""
    from scipy.spatial import cKDTree

    dist, owner = cKDTree(P).query(Q)
    return np.asarray(dist, dtype=np.float64), np.asarray(owner, dtype=np.intp)
