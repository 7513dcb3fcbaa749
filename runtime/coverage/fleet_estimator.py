"""The estimator step (28)-(31) of a whole fleet at once: Lambda, lambda and the systems stacked.

Robot i's row is ``estimator.estimator_step`` for its inputs, with the neighbours' estimates of
the previous step: (I/Gamma + dt xi Lambda_i) a_i = c_i is solved for every robot in one stacked
LU solve; the robots whose solution leaves the box (or that start on a bound) are projected one
by one by the same ``project_active_set``. The square-wave window and W-MSR trimming go robot by
robot through ``estimator_step`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import blas, lapack

from adacov.runtime.coverage.estimator import (
    EstimatorGains,
    EstimatorState,
    WindowEntry,
    estimator_step,
    feasible_rows,
    project_active_set,
    window_ticks,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class FleetEstimate:
    """Every robot's a_hat (n, m), Lambda (n, m, m) and lambda (n, m); with a square-wave
    window, each robot's terms still inside it."""

    a_hat: FloatArray
    Lambda: FloatArray
    lam: FloatArray
    windows: tuple[tuple[WindowEntry, ...], ...] = ()

    @classmethod
    def initial(cls, n: int, m: int, beta: float) -> FleetEstimate:
        """a_hat = beta, Lambda = 0, lambda = 0 for every robot (EstimatorState.initial)."""
        return cls(np.full((n, m), float(beta)), np.zeros((n, m, m)), np.zeros((n, m)))

    def robot(self, i: int) -> EstimatorState:
        """Robot i's state as the per-robot estimator holds it."""
        window = self.windows[i] if self.windows else ()
        return EstimatorState(self.a_hat[i], self.Lambda[i], self.lam[i], window)


def disagreement(
    a_hat: FloatArray, neighbours: Sequence[IntArray], a_all: FloatArray | None = None
) -> FloatArray:
    """sum_{j in N_i} (a_i - a_j) for robots with estimates a_hat (c, m) (the untrimmed sum of
    (9)); ``neighbours`` index ``a_all`` (n, m), the fleet's (default: a_hat itself)."""
    from scipy.sparse import csr_matrix

    a_all = a_hat if a_all is None else a_all
    c, n = len(neighbours), len(a_all)
    deg = np.array([len(nb) for nb in neighbours], dtype=np.intp)
    if not deg.any():
        return np.zeros_like(a_hat)
    indptr = np.concatenate([[0], np.cumsum(deg)])
    adjacency = csr_matrix((np.ones(indptr[-1]), np.concatenate(neighbours), indptr), (c, n))
    return deg[:, None] * a_hat - adjacency @ a_all  # type: ignore[no-any-return]


def fleet_estimator_step(
    params: EstimatorGains,
    est: FleetEstimate,
    K_p: FloatArray,
    phi_meas: FloatArray,
    g: FloatArray,
    velocity: FloatArray,
    neighbours: Sequence[IntArray],
    a_all: FloatArray | None = None,
) -> FleetEstimate:
    """One step of the estimators of ``est``'s robots; ``phi_meas`` NaN where one has no reading.

    K_p (c, m), g (c, m, 2), velocity (c, 2); ``neighbours[i]`` are robot i's Voronoi
    neighbours as indices into ``a_all`` (n, m), the fleet's estimates of the previous step
    (default: ``est.a_hat``, when ``est`` is the whole fleet), which enter its consensus term.
    """
    a_all = est.a_hat if a_all is None else a_all
    if window_ticks(params) > 0 or params.trim_f > 0:
        return _robot_by_robot(params, est, K_p, phi_meas, g, velocity, neighbours, a_all)
    dt, A = params.dt, est.a_hat
    decay = math.exp(-params.delta * dt)
    Lambda, lam = est.Lambda * decay, est.lam * decay
    read = np.flatnonzero(np.isfinite(phi_meas))  # w = 0 for a missing reading
    for i in read.tolist():
        # rank-one update in place (BLAS dger on the Fortran view), as estimator._accumulate
        blas.dger(dt, K_p[i], K_p[i], a=Lambda[i].T, overwrite_a=1)
    lam[read] += (dt * phi_meas[read])[:, None] * K_p[read]
    drift = params.zeta * disagreement(A, neighbours, a_all)
    if params.f_term:
        drift += np.einsum("nmc,nc->nm", g, velocity)
    inv_gamma = 1.0 / np.asarray(params.Gamma, dtype=np.float64)
    c = dt * (params.xi * lam - drift) + inv_gamma * A
    beta, upper = params.beta, params.a_max
    inside = (A.min(axis=1) > beta) & (A.max(axis=1) < upper)
    if params.projection != "active_set":
        inside[:] = True
    # a robot on a bound starts the active set from its bounds (estimator_step): no full solve
    a_new = np.empty_like(c)
    rows = np.flatnonzero(inside)
    a_new[rows] = _solve_all(params, Lambda, inv_gamma, c, rows)
    if params.projection == "clip":
        a_new = np.clip(a_new, params.beta, params.a_max)
    elif params.projection == "active_set":
        _project(params, A, Lambda, c, a_new, inv_gamma, inside)
        # as estimator_step: an entry within round-off beyond a bound goes on the bound
        np.clip(a_new, params.beta, params.a_max, out=a_new)
    return FleetEstimate(a_new, Lambda, lam)


def _solve_all(
    params: EstimatorGains,
    Lambda: FloatArray,
    inv_gamma: FloatArray,
    c: FloatArray,
    rows: npt.NDArray[np.intp],
) -> FloatArray:
    """S_i a_i = c_i for the robots ``rows``, S_i = Gamma^-1 + dt xi Lambda_i: the systems built
    in one pass, each factored in its own buffer by LAPACK's Cholesky (LU when one is not SPD)."""
    picked = Lambda if len(rows) == len(Lambda) else Lambda[rows]  # a copy only when needed
    S = np.multiply(picked, params.dt * params.xi)
    diag = np.arange(S.shape[1])
    S[:, diag, diag] += inv_gamma
    out = np.empty((len(rows), c.shape[1]))
    for j, i in enumerate(rows.tolist()):
        _, x, info = lapack.dposv(S[j].T, c[i], overwrite_a=1)  # S[j].T: Fortran, no copy
        out[j] = x if info == 0 else np.linalg.solve(_system(params, Lambda[i], inv_gamma), c[i])
    return out


def _system(params: EstimatorGains, Lambda: FloatArray, inv_gamma: FloatArray) -> FloatArray:
    """S = Gamma^-1 + dt xi Lambda of one robot (estimator_step's system)."""
    S = (params.dt * params.xi) * Lambda
    S.reshape(-1)[:: len(inv_gamma) + 1] += inv_gamma
    return S


def _project(
    params: EstimatorGains,
    A: FloatArray,
    Lambda: FloatArray,
    c: FloatArray,
    a_new: FloatArray,
    inv_gamma: FloatArray,
    inside: npt.NDArray[np.bool_],
) -> None:
    """(31) on the rows that need it, in place: estimator_step's active-set branches. Rows
    ``inside`` (no entry on a bound before the step) hold their unconstrained solution."""
    beta, upper = params.beta, params.a_max
    feasible = np.zeros(len(A), dtype=bool)
    feasible[inside] = feasible_rows(a_new[inside], beta, upper)
    for i in np.flatnonzero(~(inside & feasible)).tolist():
        S = _system(params, Lambda[i], inv_gamma)
        if inside[i]:
            a_new[i] = project_active_set(S, c[i], beta, upper=upper)
        else:
            a_new[i] = project_active_set(
                S, c[i], beta, start=A[i] <= beta, upper=upper, start_upper=A[i] >= upper
            )


def _robot_by_robot(
    params: EstimatorGains,
    est: FleetEstimate,
    K_p: FloatArray,
    phi_meas: FloatArray,
    g: FloatArray,
    velocity: FloatArray,
    neighbours: Sequence[IntArray],
    a_all: FloatArray,
) -> FleetEstimate:
    """estimator_step per robot (square-wave window, trimmed consensus)."""
    states = []
    for i, nbrs in enumerate(neighbours):
        phi = float(phi_meas[i]) if math.isfinite(phi_meas[i]) else None
        nb_a = [a_all[j] for j in nbrs.tolist()]
        states.append(estimator_step(params, est.robot(i), K_p[i], phi, g[i], velocity[i], nb_a))
    return FleetEstimate(
        np.array([s.a_hat for s in states]),
        np.array([s.Lambda for s in states]),
        np.array([s.lam for s in states]),
        tuple(s.window for s in states) if window_ticks(params) > 0 else (),
    )
