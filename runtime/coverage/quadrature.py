"""Integrals over a convex cell: mass, first moment, centroid (2), ∫K and g = ∫K(q)(q - p)^T.

The cell is fanned into triangles around p_i; each triangle is the image of the unit square under
the collapsed (Duffy) map, where a tensor Gauss–Legendre rule of order n integrates polynomials of
total degree <= 2n - 2 exactly. All triangles are evaluated in one vectorised pass.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis

FloatArray = npt.NDArray[np.float64]

#: minimum Gauss–Legendre order per direction (cells up to one sigma across); larger cells get
#: more points (see auto_order)
DEFAULT_ORDER = 5
MAX_ORDER = 16


@dataclass(frozen=True, eq=False)
class CellIntegrals:
    """The moments (2) of phi_hat = K^T a_hat over V_i, plus ∫K and g used by (9)-(10)."""

    mass: float
    first_moment: FloatArray  # (2,)
    centroid: FloatArray  # (2,)
    int_K: FloatArray  # (m,)
    g: FloatArray  # (m, 2): ∫ K(q) (q - p)^T dq


@lru_cache(maxsize=16)
def _duffy_rule(order: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Coefficients (c1, c2, w) with q = A + c1 (B - A) + c2 (C - A), weight w * 2|ABC|."""
    x, w = np.polynomial.legendre.leggauss(order)
    t, wt = 0.5 * (x + 1.0), 0.5 * w
    u, v = np.meshgrid(t, t, indexing="ij")
    wu, wv = np.meshgrid(wt, wt, indexing="ij")
    c1 = (u * (1.0 - v)).ravel()
    c2 = (u * v).ravel()
    weights = (wu * wv * u).ravel()  # u is the Jacobian of the collapsed square
    for arr in (c1, c2, weights):
        arr.setflags(write=False)
    return c1, c2, weights


def _vertex_mean_if_outside(pts: list[list[float]], px: float, py: float) -> list[float] | None:
    """None when p is strictly inside the convex polygon pts, else the vertex mean."""
    k = len(pts)
    cross = []
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        cross.append(((x0 - px) * (y1 - py) - (y0 - py) * (x1 - px), math.hypot(x1 - x0, y1 - y0)))
    # cross = 2 * triangle area = edge length * distance of p from the edge: p must keep a
    # relative distance from every edge, or a sliver triangle would carry the whole integral
    tol = 1e-9 * math.sqrt(sum(abs(c) for c, _ in cross))
    if all(c > tol * length for c, length in cross):
        return None
    return [sum(v[0] for v in pts) / k, sum(v[1] for v in pts) / k]


def fan_apex(cell: FloatArray, p: npt.ArrayLike) -> FloatArray:
    """p when it is strictly inside the convex cell, else the vertex mean (always inside)."""
    pa = np.asarray(p, dtype=np.float64)[:2]
    mean = _vertex_mean_if_outside(cell.tolist(), float(pa[0]), float(pa[1]))
    return pa if mean is None else np.array(mean)


def _order_for(pts: list[list[float]], ax: float, ay: float, sigma2: float) -> int:
    reach2 = max((x - ax) ** 2 + (y - ay) ** 2 for x, y in pts)
    reach = math.sqrt(reach2 / sigma2)
    return min(MAX_ORDER, DEFAULT_ORDER + max(0, math.ceil(1.5 * (reach - 1.0))))


def auto_order(cell: FloatArray, apex: FloatArray, sigma2: float) -> int:
    """Order for ~1e-9 centroid accuracy: grows with the fan's reach R in units of sigma.

    5 + ceil(1.5 (R/sigma - 1)), measured against a 30-point rule on the paper's densities and on
    random a in [0.1, 4]: 20-robot cells median 2e-12, max 6e-10 (~170 nodes per cell); cells of
    1-10 robots median 4e-12, max 4e-9 (the whole unit square from a corner gets order 13).
    """
    return _order_for(cell.tolist(), float(apex[0]), float(apex[1]), sigma2)


def quadrature_points(
    cell: FloatArray, apex: FloatArray, order: int = DEFAULT_ORDER
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Nodes (x, y) and weights of the fan rule over a convex CCW cell, flattened (N,)."""
    c1, c2, wref = _duffy_rule(order)
    e1 = cell - apex
    e2 = np.concatenate([e1[1:], e1[:1]])
    two_area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    x = apex[0] + e1[:, 0, None] * c1 + e2[:, 0, None] * c2
    y = apex[1] + e1[:, 1, None] * c1 + e2[:, 1, None] * c2
    w = two_area[:, None] * wref
    return x.ravel(), y.ravel(), w.ravel()


@lru_cache(maxsize=16)
def _duffy_matrix(order: int) -> tuple[FloatArray, FloatArray]:
    """The rule as C (2, n^2) = [c1; c2] (nodes = e1 c1 + e2 c2) and its weights (n^2,)."""
    c1, c2, w = _duffy_rule(order)
    C = np.stack([c1, c2])
    C.setflags(write=False)
    return C, w


@lru_cache(maxsize=64)
def _next_index(k: int) -> npt.NDArray[np.intp]:
    """(1, 2, ..., k - 1, 0): vertex i + 1 of a k-gon (np.roll costs several times more)."""
    idx = (np.arange(k) + 1) % k
    idx.setflags(write=False)
    return idx


def fan_offsets(cell: FloatArray, apex: FloatArray, order: int) -> tuple[FloatArray, FloatArray]:
    """The fan rule as offsets from the apex (2, N) and weights (N,), N = k order^2.

    Same nodes and weights as quadrature_points, from one small matrix product: for triangle i,
    q - apex = c1 e1_i + c2 e2_i with e1_i, e2_i its two edges from the apex.
    """
    C, wref = _duffy_matrix(order)
    k = len(cell)
    e1 = cell - apex
    e2 = e1[_next_index(k)]
    E = np.empty((2, k, 2))  # E[axis, i] = (e1_i, e2_i) along that axis
    E[:, :, 0] = e1.T
    E[:, :, 1] = e2.T
    offsets = (E.reshape(2 * k, 2) @ C).reshape(2, -1)
    two_area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    w = (two_area[:, None] * wref).reshape(-1)
    return offsets, w


def basis_moments(
    cell: FloatArray, p: npt.ArrayLike, basis: GaussianBasis, order: int | None = None
) -> tuple[FloatArray, FloatArray]:
    """∫K (m,) and g = ∫K (q - p)^T dq (m, 2) over a convex cell: what (2) needs besides a.

    ``order`` None picks it from the cell's size (auto_order); an empty cell gives zeros.
    """
    pa = np.asarray(p, dtype=np.float64)[:2]
    if len(cell) < 3:
        return np.zeros(basis.m), np.zeros((basis.m, 2))
    cell = np.asarray(cell, dtype=np.float64)
    pts = cell.tolist()  # fan_apex and auto_order in plain floats: cells have ~6 vertices
    mean = _vertex_mean_if_outside(pts, float(pa[0]), float(pa[1]))
    apex = pa if mean is None else np.array(mean)
    if order is None:
        ax, ay = (float(pa[0]), float(pa[1])) if mean is None else mean
        order = _order_for(pts, ax, ay, basis.sigma2)
    offsets, w = fan_offsets(cell, apex, order)
    return basis.cell_moments(offsets, w, apex, pa)


def integrals_from_moments(
    int_K: FloatArray, g: FloatArray, p: npt.ArrayLike, a: npt.ArrayLike
) -> CellIntegrals:
    """M, L, C of (2) for phi_hat = K^T a from the basis moments of the cell (basis_moments)."""
    px, py = np.asarray(p, dtype=np.float64)[:2].tolist()
    aa = np.asarray(a, dtype=np.float64)
    mass = float(aa @ int_K)
    rx, ry = (aa @ g).tolist()  # ∫ (q - p) phi: relative to p, so C = p + rel / M loses no digits
    # two-vectors in plain floats: the same IEEE operations as on arrays, fewer numpy calls
    first = np.array([rx + mass * px, ry + mass * py])
    if not mass > 0:  # an empty cell (or a signed phi_hat with no mass): the centroid is p
        return CellIntegrals(mass, first, np.array([px, py]), int_K, g)
    return CellIntegrals(mass, first, np.array([px + rx / mass, py + ry / mass]), int_K, g)


def integrate_cell(
    cell: FloatArray,
    p: npt.ArrayLike,
    basis: GaussianBasis,
    a: npt.ArrayLike,
    order: int | None = None,
) -> CellIntegrals:
    """M, L, C of (2) for phi_hat = K^T a over the cell, with ∫K and g = ∫K (q - p)^T dq.

    ``order`` None picks it from the cell's size (auto_order). An empty cell (fewer than 3
    vertices) gives zero integrals and the centroid p.
    """
    int_K, g = basis_moments(cell, p, basis, order)
    return integrals_from_moments(int_K, g, p, a)


def polygon_integral(
    cell: FloatArray,
    f: Callable[[FloatArray, FloatArray], npt.ArrayLike],
    order: int = 8,
    apex: npt.ArrayLike | None = None,
) -> FloatArray:
    """∫_cell f(x, y) dq for a vectorised f: (N,) x (N,) -> (N,) or (N, ...)."""
    c = np.asarray(cell, dtype=np.float64).reshape(-1, 2)
    if len(c) < 3:
        return np.asarray(0.0)
    centre = c.mean(axis=0) if apex is None else np.asarray(apex, dtype=np.float64)
    x, y, w = quadrature_points(c, centre, order)
    vals = np.asarray(f(x, y), dtype=np.float64)
    return np.tensordot(w, vals, axes=(0, 0))


def polar_moment(
    cell: FloatArray,
    p: npt.ArrayLike,
    basis: GaussianBasis,
    a: npt.ArrayLike,
    order: int | None = None,
) -> float:
    """J_{V,p} of (2): ∫_V |q - p|^2 phi(q) dq, one term of the coverage cost (1)."""
    pa = np.asarray(p, dtype=np.float64)[:2]
    if len(cell) < 3:
        return 0.0
    x, y, w = _polar_nodes(cell, pa, basis.sigma2, order)
    phi = basis.phi_xy(x, y, a)
    return float(np.sum(w * ((x - pa[0]) ** 2 + (y - pa[1]) ** 2) * phi))


def _polar_nodes(
    cell: FloatArray, p: FloatArray, sigma2: float, order: int | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """polar_moment's rule for a non-empty cell: its fan about ``fan_apex``, one order above
    ``auto_order`` (``order`` None) or ``order``."""
    apex = fan_apex(cell, p)
    return quadrature_points(
        cell, apex, auto_order(cell, apex, sigma2) + 1 if order is None else order
    )


@dataclass(frozen=True)
class FixedDensityTerms:
    """Per cell under one known density phi = K^T a (the metrics' true density): M_i, the first
    moment relative to p_i, ∫ (q - p_i) phi (n, 2), and J_{V_i, p_i} of (2)."""

    mass: FloatArray  # (n,)
    rel: FloatArray  # (n, 2)
    polar: FloatArray  # (n,)

    def centroids(self, P: FloatArray) -> FloatArray:
        """C_i of every cell about its p_i (``centroids_from``)."""
        return centroids_from(self.mass, self.rel, P)


def centroids_from(mass: FloatArray, rel: FloatArray, P: FloatArray) -> FloatArray:
    """C_i = p_i + rel_i / M_i from the masses (n,) and the first moments relative to p_i
    (n, 2) (relative, so C loses no digits); p_i where the cell has no mass."""
    has = mass > 0
    safe = np.where(has, mass, 1.0)
    return np.where(has[:, None], P + rel / safe[:, None], P)


def fixed_density_terms(
    cells: list[FloatArray], P: FloatArray, basis: GaussianBasis, a: npt.ArrayLike
) -> FixedDensityTerms:
    """M, ∫ (q - p) phi and J of every cell under phi = K^T a in one evaluation of phi over all
    the cells' nodes, each cell by ``polar_moment``'s rule (its fan, one order above
    ``auto_order``); an empty cell (fewer than 3 vertices) gives zeros."""
    n = len(cells)
    xs: list[FloatArray] = []
    ys: list[FloatArray] = []
    ws: list[FloatArray] = []
    owner: list[npt.NDArray[np.intp]] = []
    for i, cell in enumerate(cells):
        if len(cell) < 3:
            continue
        x, y, w = _polar_nodes(cell, P[i], basis.sigma2)
        xs.append(x)
        ys.append(y)
        ws.append(w)
        owner.append(np.full(len(x), i, dtype=np.intp))
    if not xs:
        return FixedDensityTerms(np.zeros(n), np.zeros((n, 2)), np.zeros(n))
    x, y, w = np.concatenate(xs), np.concatenate(ys), np.concatenate(ws)
    own = np.concatenate(owner)
    wp = w * basis.phi_xy(x, y, a)
    dx, dy = x - P[own, 0], y - P[own, 1]

    def per_cell(values: FloatArray) -> FloatArray:
        return np.bincount(own, values, n).astype(np.float64, copy=False)

    rel = np.column_stack((per_cell(wp * dx), per_cell(wp * dy)))
    return FixedDensityTerms(per_cell(wp), rel, per_cell(wp * (dx * dx + dy * dy)))
