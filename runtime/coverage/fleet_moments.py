"""The basis moments ∫K and g = ∫K (q - p)^T of many cells in one pass (``quadrature.basis_moments``
for every cell at once).

Each cell gets basis_moments' own fan rule (apex: p when strictly inside, else the vertex mean;
order from its reach); cells of one vertex count are stacked, their apex and order found in one
pass, and the cells of one order evaluated with one pass of exponentials over the distinct mean
coordinates and one stacked (2n, N) x (N, 2n) product. No cell is padded, so a cell's moments do
not depend on which other cells share its pass.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.quadrature import (
    DEFAULT_ORDER,
    MAX_ORDER,
    FixedDensityTerms,
    _duffy_matrix,
    basis_moments,
    fixed_density_terms,
)

FloatArray = npt.NDArray[np.float64]
#: the recurrence of _gaussian_factors is used while |A| and |T| stay below this (in units of
#: sqrt(2) sigma): every intermediate product then stays within e^(+-2 LIMIT^2) of 1
RECURRENCE_LIMIT = 12.0


def many_moments(
    cells: Sequence[FloatArray], P: FloatArray, basis: GaussianBasis
) -> tuple[FloatArray, FloatArray]:
    """∫K (c, m) and g (c, m, 2) of cells[i] about P[i]: basis_moments of each, stacked."""
    c, m = len(cells), basis.m
    int_K, g = np.zeros((c, m)), np.zeros((c, m, 2))
    if not (basis._row_major and len(basis._ux) == len(basis._uy)):
        for i, cell in enumerate(cells):
            int_K[i], g[i] = basis_moments(cell, P[i], basis)
        return int_K, g
    for rows, o, V, apex in _fan_groups(cells, P, basis.sigma2):
        int_K[rows], g[rows] = _stacked(o, V, apex, P[rows], basis)
    return int_K, g


def _fan_groups(
    cells: Sequence[FloatArray], P: FloatArray, sigma2: float
) -> Iterator[tuple[npt.NDArray[np.intp], int, FloatArray, FloatArray]]:
    """The non-empty cells in groups of one vertex count and one fan order: (their indices,
    the order, their vertices (c, k, 2), their apexes (c, 2)); an empty cell is in none."""
    by_count: dict[int, list[int]] = {}
    for i, cell in enumerate(cells):
        if len(cell) >= 3:
            by_count.setdefault(len(cell), []).append(i)
    for members in by_count.values():
        rows = np.array(members, dtype=np.intp)
        V = np.stack([cells[i] for i in members])  # (c, k, 2)
        apex, order = fan_rule(V, P[rows], sigma2)
        for o in np.unique(order).tolist():
            sel = order == o
            yield rows[sel], int(o), V[sel], apex[sel]


def _fan_nodes(order: int, V: FloatArray, apex: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The fan rule's nodes as offsets from the apex (c, 2, N) and weights (c, N) of cells V
    (c, k, 2) of one order: node = (triangle, rule point), q - apex = c1 e1 + c2 e2."""
    C, wref = _duffy_matrix(order)
    e1 = V - apex[:, None, :]  # the fan's edges from the apex to vertex i and to i + 1
    e2 = np.roll(e1, -1, axis=1)
    c = len(V)
    off = e1[:, :, :, None] * C[0] + e2[:, :, :, None] * C[1]  # (c, k, 2, r)
    offsets = off.transpose(0, 2, 1, 3).reshape(c, 2, -1)
    two_area = e1[:, :, 0] * e2[:, :, 1] - e1[:, :, 1] * e2[:, :, 0]
    return offsets, (two_area[:, :, None] * wref).reshape(c, -1)


def many_fixed_density(
    cells: Sequence[FloatArray], P: FloatArray, basis: GaussianBasis, a: npt.ArrayLike
) -> FixedDensityTerms:
    """``quadrature.fixed_density_terms`` of every cell at once: M, ∫ (q - p) phi and J under
    phi = K^T a, each cell by polar_moment's rule (its fan, one order above basis_moments'),
    cells of one vertex count and order stacked, phi from the separable factors of the grid."""
    if not (basis._row_major and len(basis._ux) == len(basis._uy)):
        return fixed_density_terms(list(cells), P, basis, a)
    c = len(cells)
    mass, rel, polar = np.zeros(c), np.zeros((c, 2)), np.zeros(c)
    A = np.asarray(a, dtype=np.float64).reshape(len(basis._uy), len(basis._ux))
    for rows, o, V, apex in _fan_groups(cells, P, basis.sigma2):
        mass[rows], rel[rows], polar[rows] = _stacked_fixed(o + 1, V, apex, P[rows], basis, A)
    return FixedDensityTerms(mass, rel, polar)


def _stacked_fixed(
    order: int, V: FloatArray, apex: FloatArray, P: FloatArray, basis: GaussianBasis, A: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """M (c,), ∫ (q - p) phi (c, 2) and J (c,) of cells of one order under phi = ey^T A ex."""
    offsets, w = _fan_nodes(order, V, apex)
    s = basis._scale
    E = _gaussian_factors(s * (apex[:, :, None] - basis._u2[None]), s * offsets)  # (c, 2, n, N)
    phi = np.einsum("crN,crN->cN", E[:, 1], A @ E[:, 0])  # sum_rc ey_r A_rc ex_c per node
    wp = w * phi
    d = offsets + (apex - P)[:, :, None]  # q - p, (c, 2, N)
    rel = np.einsum("cN,caN->ca", wp, d)
    polar = np.einsum("cN,cN->c", wp, d[:, 0] ** 2 + d[:, 1] ** 2)
    return wp.sum(axis=1), rel, polar


def fan_rule(
    V: FloatArray, p: FloatArray, sigma2: float
) -> tuple[FloatArray, npt.NDArray[np.intp]]:
    """Apex (c, 2) and order (c,) of basis_moments' fan for cells V (c, k, 2) about p (c, 2):
    quadrature._vertex_mean_if_outside and _order_for, on every cell at once."""
    e1 = V - p[:, None, :]
    nxt = np.roll(V, -1, axis=1)
    e2 = nxt - p[:, None, :]
    cross = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    length = np.hypot(*(nxt - V).transpose(2, 0, 1))
    tol = 1e-9 * np.sqrt(np.abs(cross).sum(axis=1))
    inside = np.all(cross > tol[:, None] * length, axis=1)
    apex = np.where(inside[:, None], p, V.mean(axis=1))
    d = V - apex[:, None, :]
    reach = np.sqrt(np.max(d[..., 0] ** 2 + d[..., 1] ** 2, axis=1) / sigma2)
    extra = np.maximum(0, np.ceil(1.5 * (reach - 1.0))).astype(np.intp)
    return apex, np.minimum(MAX_ORDER, DEFAULT_ORDER + extra)


def _stacked(
    order: int,
    V: FloatArray,
    apex: FloatArray,
    P: FloatArray,
    basis: GaussianBasis,
) -> tuple[FloatArray, FloatArray]:
    """basis.cell_moments of cells of one order, stacked: (c, m), (c, m, 2)."""
    offsets, w = _fan_nodes(order, V, apex)
    c, n = len(V), len(basis._ux)
    s = basis._scale
    E = _gaussian_factors(s * (apex[:, :, None] - basis._u2[None]), s * offsets)
    d = offsets + (apex - P)[:, :, None]  # q - p, (c, 2, N)
    left = np.empty((c, 2 * n, w.shape[1]))
    np.multiply(E[:, 1], w[:, None, :], out=left[:, :n])
    np.multiply(left[:, :n], d[:, 1, None, :], out=left[:, n:])
    right = np.empty_like(left)
    right[:, :n] = E[:, 0]
    np.multiply(E[:, 0], d[:, 0, None, :], out=right[:, n:])
    M = left @ right.transpose(0, 2, 1)  # per cell the blocks of basis.cell_moments
    m = n * n
    g = np.empty((c, m, 2))
    g[:, :, 0] = M[:, :n, n:].reshape(c, m)
    g[:, :, 1] = M[:, n:, :n].reshape(c, m)
    return M[:, :n, :n].reshape(c, m), g


def _gaussian_factors(A: FloatArray, T: FloatArray) -> FloatArray:
    """E[c, axis, j, node] = exp(-(A[c, axis, j] + T[c, axis, node])^2), (c, 2, n, N).

    A = (apex - u_j) / (sqrt(2) sigma) for the mean coordinates u_j, T = offset / (sqrt(2)
    sigma). On an evenly spaced grid, A_j = A_0 - j h, so E_j = exp(-A_j^2) exp(-2 A_0 T - T^2)
    exp(2 h T)^j: two exponentials per node and axis instead of n, the powers by a running
    product (relative rounding ~n ulp). Otherwise, or beyond RECURRENCE_LIMIT, exp directly.
    """
    n = A.shape[2]
    steps = A[:, :, :-1] - A[:, :, 1:]  # h per cell and axis (same for all j on a grid)
    h = steps[..., :1] if n > 1 else np.zeros(A.shape[:2] + (1,))
    even = n > 1 and bool(np.all(np.abs(steps - h) <= 1e-12 * np.abs(h)))
    if not (even and np.abs(A).max() <= RECURRENCE_LIMIT and np.abs(T).max() <= RECURRENCE_LIMIT):
        E = T[:, :, None, :] + A[:, :, :, None]
        np.square(E, out=E)
        np.negative(E, out=E)
        return np.exp(E, out=E)
    run = np.exp(-(2.0 * A[:, :, :1] + T) * T)  # exp(-2 A_0 T - T^2), (c, 2, N)
    rate = np.exp(2.0 * h * T)
    G = np.exp(-np.square(A))  # (c, 2, n)
    E = np.empty(A.shape + T.shape[2:])
    np.multiply(run, G[:, :, :1], out=E[:, :, 0])
    for j in range(1, n):
        run *= rate
        np.multiply(run, G[:, :, j : j + 1], out=E[:, :, j])
    return E
