"""Gaussian basis K(q) of the matching condition (4) and the paper's (24).

K_j(q) = exp(-|q - mu_j|^2 / (2 sigma^2)), unnormalised; phi(q) = K(q)^T a. Evaluated separably in
float64: exp of the x part times exp of the y part, over the distinct mean coordinates only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from adacov.runtime.coverage.geometry import Region

FloatArray = npt.NDArray[np.float64]


class GaussianBasis:
    """m Gaussians of common variance ``sigma2`` centred at ``means`` (m, 2), eq. (24)."""

    def __init__(self, means: npt.ArrayLike, sigma2: float) -> None:
        mu = np.array(means, dtype=np.float64)
        if mu.ndim != 2 or mu.shape[1] != 2 or mu.shape[0] < 1:
            raise ValueError(f"means must be an (m, 2) array, got shape {mu.shape}")
        if not np.all(np.isfinite(mu)):
            raise ValueError("means must be finite")
        if not (np.isfinite(sigma2) and sigma2 > 0):
            raise ValueError(f"sigma2 must be positive, got {sigma2}")
        mu.setflags(write=False)
        self.means: FloatArray = mu
        self.sigma2 = float(sigma2)
        # Distinct mean coordinates: a grid basis has 8 + 8 of them instead of 64 + 64, so the
        # expensive exp runs on (N, 8) arrays and K is an outer product gathered by index.
        self._ux, self._ix = np.unique(mu[:, 0], return_inverse=True)
        self._uy, self._iy = np.unique(mu[:, 1], return_inverse=True)
        self._inv2s2 = 1.0 / (2.0 * self.sigma2)
        # On a grid every (x, y) pair of distinct coordinates is a mean: contract the two
        # factors with the weights directly instead of forming K (N, m) first.
        self._grid_like = len(self._ux) * len(self._uy) <= 2 * len(mu)
        nx, ny = len(self._ux), len(self._uy)
        # the full nx-by-ny grid listed row-major (GaussianBasis.grid): index = r * nx + c, so the
        # (ny, nx) table of the separable factors is K itself, no gather needed
        self._row_major = len(mu) == nx * ny and bool(
            np.array_equal(self._iy * nx + self._ix, np.arange(len(mu)))
        )
        self._scale = float(np.sqrt(self._inv2s2))
        if nx == ny:  # both factors in one (2, N, n) exp
            self._u2 = np.stack([self._ux, self._uy])  # (2, n)

    @classmethod
    def grid(cls, region: Region, nx: int, ny: int, sigma2: float) -> GaussianBasis:
        """Means at the cell centres of an nx-by-ny grid over the region's bounding box.

        Row-major: index = r * nx + c with x = xmin + (c + 0.5) w / nx, y = ymin + (r + 0.5) h / ny.
        """
        if nx < 1 or ny < 1:
            raise ValueError(f"grid must be at least 1x1, got {nx}x{ny}")
        xmin, ymin, xmax, ymax = region.bounds
        xs = xmin + (np.arange(nx) + 0.5) * (xmax - xmin) / nx
        ys = ymin + (np.arange(ny) + 0.5) * (ymax - ymin) / ny
        gx, gy = np.meshgrid(xs, ys)  # gx[r, c] = xs[c]
        return cls(np.column_stack([gx.ravel(), gy.ravel()]), sigma2)

    @property
    def m(self) -> int:
        return int(self.means.shape[0])

    def _factors(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """exp of the x and y parts at the distinct mean coordinates: (N, nx), (N, ny)."""
        xa = np.asarray(x, dtype=np.float64).reshape(-1)
        ya = np.asarray(y, dtype=np.float64).reshape(-1)
        ex = np.exp(-self._inv2s2 * (xa[:, None] - self._ux[None, :]) ** 2)
        ey = np.exp(-self._inv2s2 * (ya[:, None] - self._uy[None, :]) ** 2)
        return ex, ey

    def K_xy(self, x: npt.ArrayLike, y: npt.ArrayLike) -> FloatArray:
        """K at the points (x[n], y[n]) as an (N, m) array, evaluated separably."""
        ex, ey = self._factors(x, y)
        return ex[:, self._ix] * ey[:, self._iy]

    def weighted_sum(self, x: npt.ArrayLike, y: npt.ArrayLike, W: FloatArray) -> FloatArray:
        """sum_n K(q_n) W[n, :] as an (m, c) array: quadrature of K times c weight columns."""
        ex, ey = self._factors(x, y)
        if not self._grid_like:
            return (ex[:, self._ix] * ey[:, self._iy]).T @ W
        n, c = W.shape
        T = (ex[:, :, None] * W[:, None, :]).reshape(n, -1)  # (N, nx * c)
        G = (ey.T @ T).reshape(len(self._uy), len(self._ux), c)
        return G[self._iy, self._ix]

    def cell_moments(
        self, offsets: FloatArray, w: FloatArray, origin: FloatArray, p: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """sum_n w_n K(q_n) and sum_n w_n K(q_n) (q_n - p)^T: (m,) and (m, 2).

        The nodes are q_n = origin + offsets[:, n] (offsets (2, N)). The quadrature of ∫K and
        g = ∫K (q - p)^T in one pass: one exp over the distinct mean coordinates and one
        (2n, N) x (N, 2n) product, whose blocks are the three moments on the (ny, nx) grid.
        """
        if not self._grid_like or len(self._ux) != len(self._uy):
            x, y = origin[0] + offsets[0], origin[1] + offsets[1]
            W = np.empty((len(w), 3))
            W[:, 0] = w
            W[:, 1] = w * (x - p[0])
            W[:, 2] = w * (y - p[1])
            G = self.weighted_sum(x, y, W)
            return G[:, 0], G[:, 1:]
        n = len(self._ux)
        # E[0, j] = exp(-(x - ux_j)^2 / 2 sigma^2) over the N nodes, E[1] the same in y. The
        # node axis is the last one: numpy's inner loops then run N long, not n = 8 long.
        shift = self._scale * (origin[:, None] - self._u2)  # (2, n)
        E = (self._scale * offsets)[:, None, :] + shift[:, :, None]  # (2, n, N)
        np.square(E, out=E)
        np.negative(E, out=E)
        np.exp(E, out=E)
        d = offsets + (origin - p)[:, None]  # q - p, (2, N)
        left = np.empty((2 * n, len(w)))
        np.multiply(E[1], w, out=left[:n])
        np.multiply(left[:n], d[1], out=left[n:])
        right = np.empty((2 * n, len(w)))
        right[:n] = E[0]
        np.multiply(E[0], d[0], out=right[n:])
        M = left @ right.T  # [[∫ey ex, ∫ey ex dx], [∫ey dy ex, .]]: (r, c) blocks of (ny, nx)
        m = len(self._ix)
        if self._row_major:
            int_K = M[:n, :n].reshape(m)
            g = np.empty((m, 2))
            gv = g.reshape(n, n, 2)
            gv[:, :, 0] = M[:n, n:]
            gv[:, :, 1] = M[n:, :n]
        else:
            iy, ix = self._iy, self._ix
            int_K = M[:n, :n][iy, ix]
            g = np.stack((M[:n, n:][iy, ix], M[n:, :n][iy, ix]), axis=1)
        return int_K, g

    def phi_xy(self, x: npt.ArrayLike, y: npt.ArrayLike, a: npt.ArrayLike) -> FloatArray:
        """phi = K^T a at the points (x[n], y[n]), (N,): on a row-major grid, sum_c (ey A)[n, c]
        ex[n, c] with A = a as (ny, nx), without forming K (N, m)."""
        aa = np.asarray(a, dtype=np.float64)
        if not self._row_major:
            return self.K_xy(x, y) @ aa
        ex, ey = self._factors(x, y)
        return cast(
            FloatArray, np.einsum("nc,nc->n", ey @ aa.reshape(len(self._uy), len(self._ux)), ex)
        )

    def K(self, q: npt.ArrayLike) -> FloatArray:
        """K(q) (m,) at one point q = (x, y), eq. (24)."""
        qx, qy = np.asarray(q, dtype=np.float64)[:2].tolist()
        if self._row_major and len(self._ux) == len(self._uy):
            # both factors in one (2, n) pass, then K[r * nx + c] = ey[r] ex[c]: same products
            e = np.array([[qx], [qy]]) - self._u2
            np.square(e, out=e)
            np.multiply(e, -self._inv2s2, out=e)
            np.exp(e, out=e)
            return cast(FloatArray, (e[1][:, None] * e[0]).reshape(-1))
        ex = np.exp(-self._inv2s2 * (qx - self._ux) ** 2)
        ey = np.exp(-self._inv2s2 * (qy - self._uy) ** 2)
        return cast(FloatArray, ex[self._ix] * ey[self._iy])

    def K_many(self, Q: npt.ArrayLike) -> FloatArray:
        """K at many points: Q (N, 2) -> (N, m)."""
        qa = np.asarray(Q, dtype=np.float64).reshape(-1, 2)
        return self.K_xy(qa[:, 0], qa[:, 1])

    def phi(self, q: npt.ArrayLike, a: npt.ArrayLike) -> float:
        """Density phi(q) = K(q)^T a of the matching condition (4)."""
        aa = np.asarray(a, dtype=np.float64)
        if not (self._row_major and len(self._ux) == len(self._uy)):
            return float(self.K(q) @ aa)
        # a square row-major grid: phi = ey^T A ex with A = a as (ny, nx), K never formed
        pt = cast("Sequence[float]", q)  # (x, y) or a pose (x, y, heading): index, no array
        e = np.array([[float(pt[0])], [float(pt[1])]]) - self._u2
        np.square(e, out=e)
        np.multiply(e, -self._inv2s2, out=e)
        np.exp(e, out=e)
        return float(e[1] @ aa.reshape(len(self._uy), len(self._ux)) @ e[0])

    def to_json(self) -> dict[str, object]:
        """Plain data for fingerprints and traces."""
        return {"means": self.means.tolist(), "sigma2": self.sigma2}

    def __repr__(self) -> str:
        return f"GaussianBasis(m={self.m}, sigma2={self.sigma2})"
