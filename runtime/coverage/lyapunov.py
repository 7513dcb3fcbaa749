"""The Lyapunov-like function V of (17) in parts, and Theorem 2's error over the visited points.

V = H/2 + sum_i [ 1/2 a_tilde_i^T Gamma^-1 a_tilde_i + 1/2 (alpha_i^2 + h theta_i^2) ], where H is
the cost (1) with f = |q - p|^2: the proof's step (19) uses dH/dp_i = M_i (p_i - C_i), which is
the derivative of H/2 (the paper's (3) has the factor 2), and it is H/2 whose cross term the
f_i = g_i v_i of the estimator cancels. Computed by tools from the true density, never onboard.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def estimation_part(a_hats: npt.ArrayLike, a: npt.ArrayLike, Gamma: npt.ArrayLike) -> FloatArray:
    """Per robot 1/2 a_tilde_i^T Gamma^-1 a_tilde_i (Gamma diagonal, given as its m entries)."""
    err = np.asarray(a_hats, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    return cast(
        FloatArray, 0.5 * np.einsum("nm,nm->n", err / np.asarray(Gamma, dtype=np.float64), err)
    )


def steering_part(alpha: npt.ArrayLike, theta: npt.ArrayLike, h: float) -> FloatArray:
    """Per robot 1/2 (alpha_i^2 + h theta_i^2), the steering law's own V of (16)."""
    al, th = np.asarray(alpha, dtype=np.float64), np.asarray(theta, dtype=np.float64)
    return 0.5 * (al * al + h * th * th)


def parameter_error(a_hats: npt.ArrayLike, a: npt.ArrayLike) -> FloatArray:
    """Per robot |a_tilde_i| = |a_hat_i - a| (need not go to 0, Theorem 2)."""
    err = np.asarray(a_hats, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    return cast(FloatArray, np.sqrt(np.einsum("nm,nm->n", err, err)))


class VisitedError:
    """Theorem 2's K(p_i(tau))^T a_tilde_i over every tau with w(tau) > 0 since the last switch.

    Relative RMS per robot: sqrt( mean_tau (K(p_i(tau))^T a_tilde_i / phi(p_i(tau)))^2 ), kept as
    the m x m sum P_i = sum_tau k k^T with k = K(p_i(tau)) / phi(p_i(tau)), so that the error of
    the current estimate is the quadratic form a_tilde^T P_i a_tilde. The newest samples wait in
    a buffer of ``batch`` rows and join P_i in one matrix product per ``batch`` samples (one
    (n, m, m) pass per sample cost more than the rest of the post-run quantities together);
    ``value`` counts them from the buffer meanwhile.
    """

    def __init__(self, n: int, m: int, batch: int = 32) -> None:
        self.P = np.zeros((n, m, m))
        self.count = np.zeros(n)
        self._buf = np.zeros((n, batch, m))  # k of the robots whose sample counts, else 0
        self._fill = 0

    def reset(self) -> None:
        """At a switching time: w(tau) = 0 for every point visited before it."""
        self.P[:] = 0.0
        self.count[:] = 0.0
        self._fill = 0

    def add(self, K: FloatArray, phi: FloatArray, visited: npt.ArrayLike | None = None) -> None:
        """One sample per robot: K (n, m) at the robots, phi (n,) the true density there;
        ``visited`` (n,) bool: which robots' samples count (default all)."""
        k = K / phi[:, None]
        if visited is None:
            self._buf[:, self._fill] = k
            self.count += 1.0
        else:
            w = np.asarray(visited, dtype=bool)
            self._buf[:, self._fill] = np.where(w[:, None], k, 0.0)
            self.count += w
        self._fill += 1
        if self._fill == self._buf.shape[1]:
            self.P += self._buf.transpose(0, 2, 1) @ self._buf
            self._fill = 0

    def value(self, a_hats: npt.ArrayLike, a: npt.ArrayLike) -> FloatArray:
        """Per robot relative RMS prediction error over the visited points (NaN before any)."""
        err = np.asarray(a_hats, dtype=np.float64) - np.asarray(a, dtype=np.float64)
        # (P_i e_i) . e_i as a batched product: 4x faster than einsum's three-operand loop at
        # n = 500, the same sum in another order (agrees to ~1e-15 relative)
        quad = np.einsum("ni,ni->n", (self.P @ err[:, :, None])[:, :, 0], err)
        if self._fill:
            pending = (self._buf[:, : self._fill] @ err[:, :, None])[:, :, 0]  # (n, fill)
            quad += np.einsum("nb,nb->n", pending, pending)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, np.sqrt(np.maximum(quad, 0.0) / self.count), np.nan)
