"""Voronoi cells of a fleet from one Delaunay triangulation, without clipping (Definition 1).

The vertices of robot i's unbounded Voronoi cell are the circumcentres of its Delaunay triangles,
in angular order around p_i; where all of them lie inside the convex region Q (and i is not on
the hull, whose cells are unbounded), that polygon is V_i itself. Its Voronoi neighbours are
the robots across its edges of positive length. The other robots (near the boundary of Q, or
with a degenerate, e.g. cocircular, neighbourhood) are left to half-plane clipping.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.geometry import REL_TOL, Region, voronoi_cell_xy

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class InteriorCells:
    """For the robots ``ok`` (mask, (n,)): ``cells[i]`` (k, 2) counter-clockwise and
    ``neighbours[i]``; None for the others."""

    ok: npt.NDArray[np.bool_]
    cells: list[FloatArray | None]
    neighbours: list[IntArray | None]


def circumcentres(P: FloatArray, simplices: IntArray) -> FloatArray:
    """The circumcentre of every triangle (T, 3) of points P, (T, 2)."""
    a, b, c = P[simplices[:, 0]], P[simplices[:, 1]], P[simplices[:, 2]]
    ab, ac = b - a, c - a
    d = 2.0 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    nb, nc = np.einsum("ij,ij->i", ab, ab), np.einsum("ij,ij->i", ac, ac)
    ux = (ac[:, 1] * nb - ab[:, 1] * nc) / d
    uy = (ab[:, 0] * nc - ac[:, 0] * nb) / d
    out: FloatArray = a + np.column_stack([ux, uy])
    return out


def interior_cells(region: Region, P: FloatArray, tri: Any) -> InteriorCells:
    """The cells that need no clipping, from ``tri`` (scipy.spatial.Delaunay of P)."""
    n, tol = len(P), REL_TOL * region.scale
    simplices = np.asarray(tri.simplices, dtype=np.intp)
    cc = circumcentres(P, simplices)
    normals, offsets = region._normals, region._offsets
    inside = np.all(cc @ normals.T - offsets > tol, axis=1)  # (T,): strictly inside Q
    owner = simplices.reshape(-1)  # each triangle once per corner
    tri_of = np.repeat(np.arange(len(simplices)), 3)
    rel = cc[tri_of] - P[owner]
    order = np.lexsort((np.arctan2(rel[:, 1], rel[:, 0]), owner))
    owner, tri_of = owner[order], tri_of[order]
    counts = np.bincount(owner, minlength=n)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    nxt = np.arange(len(owner)) + 1  # the next triangle around the same robot, cyclically
    last = start + counts - 1
    nxt[last[counts > 0]] = start[counts > 0]
    a, b = simplices[tri_of], simplices[tri_of[nxt]]
    # the robot across the edge shared by consecutive triangles: in both, and not the owner
    shared = (a[:, :, None] == b[:, None, :]).any(axis=2) & (a != owner[:, None])
    across = a[np.arange(len(a)), np.argmax(shared, axis=1)]
    edge = np.hypot(*(cc[tri_of] - cc[tri_of[nxt]]).T)
    good = inside[tri_of] & (edge > tol) & (shared.sum(axis=1) == 1)
    ok = counts >= 3
    ok[np.asarray(tri.convex_hull, dtype=np.intp).reshape(-1)] = False
    if len(good):  # reduceat needs indices inside the array; empty rows are not ok anyway
        ok &= np.logical_and.reduceat(good, np.minimum(start, len(good) - 1))
    verts = np.split(cc[tri_of], start[1:])
    nbrs = np.split(across, start[1:])
    cells: list[FloatArray | None] = [v if ok[i] else None for i, v in enumerate(verts)]
    neighbours: list[IntArray | None] = [nb if ok[i] else None for i, nb in enumerate(nbrs)]
    return InteriorCells(ok, cells, neighbours)


def bounded_cells(
    region: Region,
    P: FloatArray,
    robots: Iterable[int],
    near: list[IntArray],
    interior: InteriorCells | None,
) -> list[tuple[FloatArray, IntArray]]:
    """V_i and its Voronoi neighbours N_i (indices into P) of each of ``robots``: an interior
    cell as ``interior_cells`` found it, any other clipped by its candidates ``near[i]``."""
    found: list[tuple[FloatArray, IntArray]] = []
    for i in robots:
        if interior is not None and interior.ok[i]:
            cell, nbrs = interior.cells[i], interior.neighbours[i]
            assert cell is not None and nbrs is not None  # ok: both were found
            found.append((cell, nbrs))
            continue
        idx = near[i]
        clipped, names = voronoi_cell_xy(region, P[i, 0], P[i, 1], [str(j) for j in idx], P[idx])
        found.append((clipped, np.array([int(s) for s in names], dtype=np.intp)))
    return found
