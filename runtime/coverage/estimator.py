"""Adaptation law (8)-(13) discretised as a stable form of (28)-(31), with forgetting (II-D).

As printed, (30) has a plus sign and no time step; explicit Euler of (9) at dt = 0.1 s with
xi = 1000 diverges (xi * eig(Lambda) ~ 1e4 / s). The stiff term is therefore taken implicitly:
(I + dt xi Gamma Lambda) a_pre = a + dt Gamma (xi lambda - f_i - zeta sum_j (a - a_j)),
then the projection (31) onto beta <= a <= a_max, done as an exact active set by default. The sum
of (9) is trimmed per entry (W-MSR: up to F neighbour values above a_i and F below are left out),
so one faulty neighbour cannot pull an estimate beyond what its honest neighbours span.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.linalg import blas, cholesky, lapack, solve_triangular
from scipy.optimize import lsq_linear

FloatArray = npt.NDArray[np.float64]

PROJECTIONS = ("active_set", "clip", "off")
#: a primal-dual active set settles in a few sweeps; the bound only guards against cycling
MAX_ACTIVE_SET_ITER = 50


class EstimatorGains(Protocol):
    """What the estimator needs from CoverageParams."""

    @property
    def Gamma(self) -> FloatArray: ...
    @property
    def xi(self) -> float: ...
    @property
    def zeta(self) -> float: ...
    @property
    def delta(self) -> float: ...
    @property
    def beta(self) -> float: ...
    @property
    def a_max(self) -> float: ...
    @property
    def trim_f(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def window_s(self) -> float: ...
    @property
    def f_term(self) -> bool: ...
    @property
    def projection(self) -> str: ...


#: one tick's term of (11)-(12) inside the square-wave window: (K(p_i), phi), None when w = 0
WindowEntry = tuple[FloatArray, float] | None


@dataclass(frozen=True, eq=False)
class EstimatorState:
    """Robot i's estimate a_hat (m,), Lambda (m, m) of (11)/(29) and lambda (m,) of (12)/(28);
    with a square-wave window, the terms still inside it, oldest first."""

    a_hat: FloatArray
    Lambda: FloatArray
    lam: FloatArray
    window: tuple[WindowEntry, ...] = ()

    @classmethod
    def initial(cls, m: int, beta: float) -> EstimatorState:
        """a_hat = beta (the lower bound of Assumption 2), Lambda = 0, lambda = 0."""
        return cls(np.full(m, float(beta)), np.zeros((m, m)), np.zeros(m))


def window_ticks(params: EstimatorGains) -> int:
    """Ticks inside the square-wave window (at least 1), 0 when there is none."""
    if not math.isfinite(params.window_s):
        return 0
    return max(1, round(params.window_s / params.dt))


def _excitation(
    params: EstimatorGains, state: EstimatorState, K_p: FloatArray, phi_meas: float | None
) -> tuple[FloatArray, FloatArray, tuple[WindowEntry, ...]]:
    """(11)-(12) with w(t, tau) = e^{-delta (t - tau)}: the forgetting form of (28)-(29); with
    a window of N ticks, the term N ticks old is taken out again (the square wave of II-D)."""
    Lambda, lam = _accumulate(params, state, K_p, phi_meas)
    N = window_ticks(params)
    if N == 0:
        return Lambda, lam, ()
    entry: WindowEntry = None
    if phi_meas is not None and math.isfinite(phi_meas):
        entry = (np.array(K_p, dtype=np.float64), float(phi_meas))
    window = (*state.window, entry)
    if len(window) > N:
        old, window = window[0], window[1:]
        if old is not None:
            # its weight now: dt e^{-delta N dt}; the downdate leaves rounding of 1e-16 Lambda
            w_old = params.dt * math.exp(-params.delta * N * params.dt)
            Lambda -= w_old * np.multiply.outer(old[0], old[0])
            lam -= (w_old * old[1]) * old[0]
    return Lambda, lam, window


def _accumulate(
    params: EstimatorGains, state: EstimatorState, K_p: FloatArray, phi_meas: float | None
) -> tuple[FloatArray, FloatArray]:
    """Lambda, lambda decayed by e^{-delta dt} and the new reading's term added."""
    decay = math.exp(-params.delta * params.dt)
    Lambda = state.Lambda * decay
    lam = state.lam * decay
    if phi_meas is not None and math.isfinite(phi_meas):  # w = 0 for a missing or bad reading
        K = np.asarray(K_p, dtype=np.float64)
        # rank-one update in place (BLAS dger on the Fortran view): np.outer costs 4x more.
        # Lambda stays symmetric up to rounding (dt K_i K_j may round differently from
        # dt K_j K_i); the Cholesky solve reads one triangle only
        if Lambda.flags.c_contiguous:
            blas.dger(params.dt, K, K, a=Lambda.T, overwrite_a=1)
        else:
            Lambda += params.dt * np.multiply.outer(K, K)
        lam += (params.dt * phi_meas) * K
    return Lambda, lam


def trimmed_disagreement(a: FloatArray, neighbour_a: Sequence[npt.ArrayLike], F: int) -> FloatArray:
    """sum_{j kept} (a - a_j) per entry, W-MSR (LeBlanc et al. 2013): of the neighbour values
    above a_i the F largest are left out, of those below the F smallest; F = 0 keeps all."""
    A = np.array(neighbour_a, dtype=np.float64)  # (k, m)
    k = A.shape[0]
    if F == 0:
        return k * a - A.sum(axis=0)  # type: ignore[no-any-return]
    drop_hi = np.minimum((a < A).sum(axis=0), F)
    drop_lo = np.minimum((a > A).sum(axis=0), F)
    rank = np.arange(k)[:, None]
    keep = (rank >= drop_lo) & (rank < k - drop_hi)  # on the values sorted per entry
    kept = np.where(keep, np.sort(A, axis=0), 0.0)
    return keep.sum(axis=0) * a - kept.sum(axis=0)  # type: ignore[no-any-return]


def _drift(
    params: EstimatorGains,
    a: FloatArray,
    g: FloatArray,
    velocity: npt.ArrayLike,
    neighbour_a: Sequence[npt.ArrayLike],
) -> FloatArray:
    """f_i + zeta sum_{j in N_i} (a_i - a_j): the explicit part of (9), the sum trimmed."""
    if params.f_term:
        out = np.asarray(g, dtype=np.float64) @ np.asarray(velocity, dtype=np.float64)
    else:
        out = np.zeros_like(a)
    if len(neighbour_a):
        out += params.zeta * trimmed_disagreement(a, neighbour_a, params.trim_f)
    return out


def _solve_spd(S: FloatArray, c: FloatArray) -> FloatArray:
    """Solve S x = c for symmetric positive definite S (Cholesky; LU if S is not SPD)."""
    # S is symmetric: its transpose is the Fortran-ordered array LAPACK wants, without a copy
    _, x, info = lapack.dposv(S.T if S.flags.c_contiguous else S, c)
    if info != 0:
        x = np.linalg.solve(S, c)
    return np.asarray(x, dtype=np.float64)


def _solve_scratch(build: Callable[[], FloatArray], c: FloatArray) -> FloatArray:
    """_solve_spd of a freshly built S that LAPACK factors in its own buffer (no 64x64 copy);
    S is built again for the LU fallback when it is not SPD."""
    S = build()
    _, x, info = lapack.dposv(S.T if S.flags.c_contiguous else S, c, overwrite_a=1)
    if info != 0:
        return _solve_spd(build(), c)
    return np.asarray(x, dtype=np.float64)


def _tolerances(c: FloatArray, beta: float, upper: float = math.inf) -> tuple[float, float]:
    """Round-off margins for x (against the bounds) and for the multipliers mu = S x - c."""
    size = max(1.0, abs(beta), abs(upper) if math.isfinite(upper) else 0.0)
    return 1e-12 * size, 1e-12 * (1.0 + float(np.abs(c).max(initial=0.0)))


def _reduced_solve(
    S: FloatArray, c: FloatArray, beta: float, free: npt.NDArray[np.intp]
) -> FloatArray:
    """x with x_j = beta off ``free`` (indices) and S_ff x_f = c_f - S_fa beta on it."""
    return _held_solve(S, c, np.full_like(c, beta), free)


def _held_solve(
    S: FloatArray, c: FloatArray, held: FloatArray, free: npt.NDArray[np.intp]
) -> FloatArray:
    """x with x_j = held_j off ``free`` and S_ff x_f = c_f - S_fh held_h on it."""
    if free.size == len(c):
        return _solve_spd(S, c)
    x = held.copy()
    if free.size:
        fixed = held.copy()
        fixed[free] = 0.0
        x[free] = _solve_spd(S[np.ix_(free, free)], c[free] - S[free] @ fixed)
    return x


def feasible_rows(X: FloatArray, beta: float, upper: float) -> npt.NDArray[np.bool_]:
    """Which rows of X (r, m) lie in [beta, upper], up to round-off (1e-12 of the bounds)."""
    tol_x = 1e-12 * max(1.0, abs(beta), abs(upper) if math.isfinite(upper) else 0.0)
    return (X.min(axis=1) >= beta - tol_x) & (X.max(axis=1) <= upper + tol_x)  # type: ignore[no-any-return]


def _feasible(x: FloatArray, beta: float, upper: float) -> bool:
    return bool(feasible_rows(x.reshape(1, -1), beta, upper)[0])


def project_active_set(
    S: FloatArray,
    c: FloatArray,
    beta: float,
    start: npt.NDArray[np.bool_] | None = None,
    *,
    upper: float = math.inf,
    start_upper: npt.NDArray[np.bool_] | None = None,
) -> FloatArray:
    """argmin 1/2 x^T S x - c^T x subject to beta <= x <= upper, S symmetric positive definite.

    Primal-dual active set: the entries held at beta are those whose multiplier
    mu = (S x - c)_j is not negative, those held at ``upper`` those whose mu is not positive, and
    free entries beyond a bound join its set; it stops when the sets repeat, which is a KKT point.
    ``start``/``start_upper`` warm-start the sets (the entries at a bound last tick), so a step
    usually costs one reduced solve. An entry leaves a set only when its multiplier has the
    wrong sign beyond round-off: with the symmetric test an entry that is weakly active flipped
    in and out forever. S is not an M-matrix, for which alone the method provably terminates,
    so a pair of sets seen before (a cycle) hands over to a method that cannot cycle
    (``primal_active_set``, or bounded-variable least squares with an upper bound).
    """
    low = np.zeros(len(c), dtype=bool) if start is None else np.array(start, dtype=bool)
    high = np.zeros(len(c), dtype=bool) if start_upper is None else np.array(start_upper, bool)
    tol_x, tol_mu = _tolerances(c, beta, upper)
    if not (low.any() or high.any()):
        x = _solve_spd(S, c)  # the unconstrained minimiser: done if it is feasible
        if _feasible(x, beta, upper):
            return x
        low, high = x < beta - tol_x, x > upper + tol_x
    seen = {(low.tobytes(), high.tobytes())}
    for _ in range(MAX_ACTIVE_SET_ITER):
        x = _held_solve(S, c, np.where(high, upper, beta), np.flatnonzero(~(low | high)))
        mu = S @ x - c
        free = ~(low | high)
        new_low = np.where(low, mu >= -tol_mu, free & (x < beta - tol_x))
        new_high = np.where(high, mu <= tol_mu, free & (x > upper + tol_x))
        if np.array_equal(new_low, low) and np.array_equal(new_high, high):
            return x
        key = (new_low.tobytes(), new_high.tobytes())
        if key in seen:
            break
        seen.add(key)
        low, high = new_low, new_high
    if math.isfinite(upper):
        return bounded_least_squares(S, c, beta, upper)
    return primal_active_set(S, c, beta, free=~low)


def bounded_least_squares(S: FloatArray, c: FloatArray, beta: float, upper: float) -> FloatArray:
    """The same box-constrained minimiser by scipy's BVLS: with S = R^T R (Cholesky) it is
    argmin |R x - d|^2 over the box, R^T d = c. Slower; never cycles."""
    R = cholesky(S, lower=False)
    d = solve_triangular(R, c, trans="T", lower=False)
    res = lsq_linear(R, d, bounds=(beta, upper), method="bvls", tol=1e-14)
    return np.clip(np.asarray(res.x, dtype=np.float64), beta, upper)


def primal_active_set(
    S: FloatArray, c: FloatArray, beta: float, free: npt.NDArray[np.bool_] | None = None
) -> FloatArray:
    """The same minimiser by Lawson–Hanson (a primal active set): slower, never cycles.

    Works on y = x - beta >= 0. The warm start ``free`` is first made feasible by dropping the
    entries its reduced solution puts at or below beta; from then on every step lowers the
    objective, adding the entry with the largest descent -mu_j one at a time.
    """
    m = len(c)
    tol_x, tol_mu = _tolerances(c, beta)
    P = np.zeros(m, dtype=bool) if free is None else np.array(free, dtype=bool)
    while True:
        x = _reduced_solve(S, c, beta, np.flatnonzero(P))
        low = P & (x <= beta + tol_x)
        if not low.any():
            break
        P &= ~low
    for _ in range(3 * m):
        w = c - S @ x  # -mu: positive where raising x_j lowers the objective
        w[P] = -np.inf
        j = int(np.argmax(w))
        if not w[j] > tol_mu:
            return x
        P[j] = True
        for _ in range(m + 1):
            z = _reduced_solve(S, c, beta, np.flatnonzero(P))
            bad = P & (z <= beta + tol_x)
            if not bad.any():
                x = z
                break
            # step from x toward z until the first entry reaches beta, then hold it there
            step = (x[bad] - beta) / (x[bad] - z[bad])
            alpha = float(np.clip(step.min(), 0.0, 1.0))
            x = x + alpha * (z - x)
            P &= x > beta + tol_x
            x[~P] = beta
        else:
            return x
    return np.maximum(x, beta)


def estimator_step(
    params: EstimatorGains,
    state: EstimatorState,
    K_p: FloatArray,
    phi_meas: float | None,
    g: FloatArray,
    velocity: npt.ArrayLike,
    neighbour_a: Sequence[npt.ArrayLike],
) -> EstimatorState:
    """One semi-implicit step of (8)-(12) (the corrected (28)-(31)); returns the new state.

    Solved in the symmetric form (Gamma^-1 + dt xi Lambda) a_pre = Gamma^-1 b, which is the
    minimiser of a strictly convex quadratic; the projection (31) is that minimiser over
    beta <= a <= a_max ("active_set"), the unconstrained one clipped element-wise ("clip"), or
    nothing ("off").
    """
    Lambda, lam, window = _excitation(params, state, K_p, phi_meas)
    a = state.a_hat
    dt = params.dt
    inv_gamma = 1.0 / params.Gamma
    # c = Gamma^-1 b = Gamma^-1 a + dt (xi lambda - drift), built in one buffer
    c = lam * params.xi
    c -= _drift(params, a, g, velocity, neighbour_a)
    c *= dt
    c += inv_gamma * a

    def system() -> FloatArray:
        S = (dt * params.xi) * Lambda
        S.reshape(-1)[:: len(a) + 1] += inv_gamma  # the diagonal, through a view (no copy)
        return S

    beta, upper = params.beta, params.a_max
    if params.projection != "active_set":
        a_new = _solve_scratch(system, c)
        if params.projection == "clip":
            a_new = np.clip(a_new, beta, upper)
    elif float(a.min()) > beta and float(a.max()) < upper:
        # nothing held at a bound: project_active_set would start with the unconstrained solve;
        # done here in S's own buffer, S is built again only when that solve is infeasible
        a_new = _solve_scratch(system, c)
        if not _feasible(a_new, beta, upper):
            a_new = project_active_set(system(), c, beta, upper=upper)
    else:
        a_new = project_active_set(
            system(), c, beta, start=a <= beta, upper=upper, start_upper=a >= upper
        )
    if params.projection == "active_set":
        # a free entry may end within round-off beyond a bound (tol_x): put it on the bound, or
        # receivers, which hold peers' estimates to [beta, a_max] exactly, drop the state
        np.clip(a_new, beta, upper, out=a_new)
    return EstimatorState(a_new, Lambda, lam, window)


def explicit_euler_step(
    params: EstimatorGains,
    state: EstimatorState,
    K_p: FloatArray,
    phi_meas: float | None,
    g: FloatArray,
    velocity: npt.ArrayLike,
    neighbour_a: Sequence[npt.ArrayLike],
) -> EstimatorState:
    """The naive discretisation a + dt Gamma (-xi (Lambda a - lambda) - f - zeta sum), then (31).

    Kept for the tests that show why it is not used: at xi = 1000, dt = 0.1 it diverges, or with
    the clip flips every tick between beta and huge values. No clip when projection is "off".
    """
    Lambda, lam, window = _excitation(params, state, K_p, phi_meas)
    a = state.a_hat
    rate = -params.xi * (Lambda @ a - lam) - _drift(params, a, g, velocity, neighbour_a)
    a_new = a + params.dt * params.Gamma * rate
    if params.projection != "off":
        a_new = np.clip(a_new, params.beta, params.a_max)
    return EstimatorState(a_new, Lambda, lam, window)


def consensus_gain_warning(zeta: float, dt: float, max_degree: int) -> str | None:
    """A warning when the explicit consensus step of (9) can be unstable, else None.

    The fleet's consensus update is a <- (I - dt zeta L) a for the graph Laplacian L of the
    Voronoi neighbours, stable iff dt zeta lambda_max(L) < 2. Gershgorin gives
    lambda_max(L) <= 2 max_degree; a planar Voronoi graph of n robots has max_degree <= n - 1
    (one robot ringed by all others). Pass zeta * max(Gamma) as ``zeta`` when Gamma != I.
    """
    bound = 2.0 * zeta * dt * max_degree
    if bound >= 2.0:
        return (
            f"consensus gain: zeta * dt * lambda_max(Laplacian) can reach {bound:.3g} >= 2 "
            f"(lambda_max <= 2 * max_degree = {2 * max_degree}); the consensus term may "
            f"oscillate; keep zeta * max(Gamma) * dt below {1.0 / max(max_degree, 1):.3g}"
        )
    return None
