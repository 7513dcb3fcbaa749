"""The cells of a whole fleet at once: candidates from one Delaunay triangulation of every robot,
each cell clipped by its candidates only (``geometry.voronoi_cell_xy``), and its basis moments.

A robot's Voronoi neighbours are among its Delaunay neighbours, so its cell is the one
``voronoi_cell`` gives against the whole fleet, at a cost that does not grow with the fleet.
A robot whose own and candidates' positions did not change keeps its cell and moments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.fleet_moments import many_moments
from adacov.runtime.coverage.fleet_voronoi import InteriorCells, bounded_cells, interior_cells
from adacov.runtime.coverage.geometry import Region, candidates, polygon_area, triangulate

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class FleetCells:
    """One step's cells V_i, neighbours N_i (robot indices), ∫K (n, m), g (n, m, 2), |V_i| (n,)."""

    cells: list[FloatArray]
    neighbours: list[IntArray]
    int_K: FloatArray
    g: FloatArray
    area: FloatArray


class FleetCellCache:
    """The fleet's cells step after step, each robot's kept while its inputs are bit for bit
    the same (a parked robot among parked neighbours); the arrays are shared, read-only."""

    def __init__(self, region: Region, basis: GaussianBasis, n: int) -> None:
        """A cache for ``n`` robots (the ``own`` ones of ``compute``, in that order)."""
        self.region, self.basis = region, basis
        self.hits = self.misses = 0
        self._keys: list[bytes] = [b""] * n
        # a key is never empty, so the placeholders are never read
        none = (np.zeros((0, 2)), np.zeros(0, np.intp), np.zeros(0), np.zeros((0, 2)), 0.0)
        self._held: list[tuple[FloatArray, IntArray, FloatArray, FloatArray, float]] = [none] * n

    def compute(self, P: FloatArray, own: IntArray | None = None) -> FleetCells:
        """The cells of the robots ``own`` (default: all, in fleet order) among the robots at
        P (n, 2); neighbours are indices into P."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        rows = np.arange(len(P)) if own is None else np.asarray(own, dtype=np.intp)
        if len(rows) != len(self._keys):
            raise ValueError(f"the cache was built for {len(self._keys)} robots, got {len(rows)}")
        tri = triangulate(P, min_points=3)
        near = candidates(P, tri)
        keys = [P[i].tobytes() + near[i].tobytes() + P[near[i]].tobytes() for i in rows.tolist()]
        missed = [j for j, key in enumerate(keys) if key != self._keys[j]]
        self.misses += len(missed)
        self.hits += len(rows) - len(missed)
        if missed:
            robots = rows[missed]
            interior = None if tri is None else interior_cells(self.region, P, tri)
            self._update(P, missed, robots, near, keys, interior)
        c, m = len(rows), self.basis.m
        int_K, g, area = np.empty((c, m)), np.empty((c, m, 2)), np.empty(c)
        cells, neighbours = [], []
        for j, (cell, nbrs, K_j, g_j, area_j) in enumerate(self._held):
            cells.append(cell)
            neighbours.append(nbrs)
            int_K[j], g[j], area[j] = K_j, g_j, area_j
        return FleetCells(cells, neighbours, int_K, g, area)

    def _update(
        self,
        P: FloatArray,
        slots: list[int],
        robots: IntArray,
        near: list[IntArray],
        keys: list[bytes],
        interior: InteriorCells | None,
    ) -> None:
        """The cells of ``robots`` (held in ``slots``; ``near``: every robot's candidates) by
        ``fleet_voronoi.bounded_cells``, then their moments in one pass."""
        found = bounded_cells(self.region, P, robots.tolist(), near, interior)
        int_K, g = many_moments([cell for cell, _ in found], P[robots], self.basis)
        for j, (slot, (cell, nbrs)) in enumerate(zip(slots, found, strict=True)):
            held = (cell, nbrs, int_K[j], g[j])
            for arr in held:
                arr.setflags(write=False)
            self._keys[slot], self._held[slot] = keys[slot], (*held, polygon_area(cell))
