"""Convex region Q and bounded Voronoi cells (Definition 1) by half-plane clipping.

A robot's cell V_i = Q ∩ {q : |q - p_i| <= |q - p_j|} is Q clipped by the bisector of every fresh
peer (Sutherland–Hodgman on a convex polygon); its Voronoi neighbours N_i (used by (9) and (30))
are the peers whose bisector contributes an edge of positive length to V_i.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: relative tolerance (times the region's size) for "on the line" and "edge of positive length"
REL_TOL = 1e-9
#: from this many points on, voronoi_partition clips each cell by its Delaunay neighbours only
DELAUNAY_MIN_POINTS = 40


class Region:
    """A convex polygon with counter-clockwise vertices (k, 2), in metres."""

    def __init__(self, vertices: FloatArray) -> None:
        v = np.array(vertices, dtype=np.float64)
        v.setflags(write=False)
        self.vertices: FloatArray = v
        x, y = v[:, 0], v[:, 1]
        self.area = polygon_area(v)
        self.bounds = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))
        self.scale = math.sqrt(self.area)
        # Inward unit normals n_e and offsets c_e: q is inside iff n_e . q >= c_e for every edge.
        edges = np.roll(v, -1, axis=0) - v
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        self._normals = np.column_stack([-edges[:, 1], edges[:, 0]]) / lengths[:, None]
        self._offsets = np.einsum("ij,ij->i", self._normals, v)
        # plain floats: voronoi_cell starts from these lists (never mutated) every tick
        self._vertex_list = [(float(x), float(y)) for x, y in v]
        self._edge_labels: list[object] = list(range(len(v)))  # region edges: their index
        # plain floats: contains() runs every tick on a handful of edges
        self._halfplanes = [
            (float(n[0]), float(n[1]), float(c))
            for n, c in zip(self._normals, self._offsets, strict=True)
        ]

    @classmethod
    def convex(cls, vertices: Any) -> Region:
        """A Region after checking the vertices (k >= 3, distinct, no collinear triple, strictly
        convex, counter-clockwise); ValueError says what is wrong."""
        v = np.array(vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.isfinite(v).all():
            raise ValueError("must be at least 3 [x, y] points of finite numbers")
        k = len(v)
        span = float(np.max(np.ptp(v, axis=0)))
        if span <= 0.0:
            raise ValueError("degenerate region: all points coincide")
        for i in range(k):
            for j in range(i + 1, k):
                if np.hypot(*(v[i] - v[j])) <= REL_TOL * span:
                    hint = " (do not repeat the first point at the end)" if j == k - 1 else ""
                    raise ValueError(f"degenerate region: points {i} and {j} coincide{hint}")
        e_in = v - np.roll(v, 1, axis=0)  # edge arriving at vertex i
        e_out = np.roll(v, -1, axis=0) - v  # edge leaving vertex i
        cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
        norms = np.hypot(*e_in.T) * np.hypot(*e_out.T)
        turn = cross / norms  # sine of the turning angle at each vertex
        if np.any(np.abs(turn) <= 1e-9):
            i = int(np.argmin(np.abs(turn)))
            raise ValueError(f"degenerate region: collinear points around point {i}")
        if np.all(turn < 0) and polygon_area(v) < 0:
            raise ValueError("points are clockwise; list them counter-clockwise")
        angles = np.arctan2(cross, np.einsum("ij,ij->i", e_in, e_out))
        # All left turns that add up to one full turn: convex and simple (a pentagram turns twice).
        if not (np.all(turn > 0) and abs(float(np.sum(angles)) - 2 * math.pi) < 1e-6):
            raise ValueError("region must be a convex polygon (counter-clockwise)")
        return cls(v)

    def contains(self, x: float, y: float, tol: float = 0.0) -> bool:
        """True when (x, y) is inside Q or within ``tol`` metres of it."""
        xf, yf = float(x), float(y)
        return all(nx * xf + ny * yf - c >= -tol for nx, ny, c in self._halfplanes)

    def contains_all(self, points: npt.ArrayLike) -> bool:
        """True when every point (N, 2) is inside Q (its boundary included)."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        inside = P @ self._normals.T - self._offsets[None, :]
        return bool(np.all(inside >= 0.0))

    def closest_point(self, p: npt.ArrayLike) -> FloatArray:
        """The point of Q nearest to p (p itself when inside)."""
        q = np.asarray(p, dtype=np.float64)
        if self.contains(float(q[0]), float(q[1])):
            return q.copy()
        v = self.vertices
        d = np.roll(v, -1, axis=0) - v
        t = np.clip(np.einsum("ij,ij->i", q - v, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
        cand = v + t[:, None] * d
        return cast(FloatArray, cand[int(np.argmin(np.hypot(*(cand - q).T)))])

    def to_json(self) -> list[list[float]]:
        return cast(list[list[float]], self.vertices.tolist())

    def __repr__(self) -> str:
        return f"Region({self.vertices.tolist()})"


def _clip(
    poly: list[tuple[float, float]],
    labels: list[object],
    nx: float,
    ny: float,
    c: float,
    label: object,
    tol: float,
) -> tuple[list[tuple[float, float]], list[object]]:
    """Keep the part of a convex polygon with nx*x + ny*y <= c (Sutherland–Hodgman).

    labels[i] names the constraint that made the edge poly[i] -> poly[i+1]; the edge cut along the
    new line gets ``label``. Pure floats: cells have ~6 vertices, where numpy calls cost more.
    """
    s = [nx * x + ny * y - c for x, y in poly]
    if max(s) <= tol:
        return poly, labels
    out: list[tuple[float, float]] = []
    out_labels: list[object] = []
    k = len(poly)
    for i in range(k):
        j = i + 1 if i + 1 < k else 0
        sp, sq = s[i], s[j]
        if sp <= tol:
            out.append(poly[i])
            if sq > tol:
                if sp >= -tol:  # P lies on the line: its outgoing edge runs along it
                    out_labels.append(label)
                else:
                    out_labels.append(labels[i])
                    t = sp / (sp - sq)
                    (px, py), (qx, qy) = poly[i], poly[j]
                    out.append((px + t * (qx - px), py + t * (qy - py)))
                    out_labels.append(label)
            else:
                out_labels.append(labels[i])
        elif sq < -tol:  # entering: the intersection starts the rest of edge i
            t = sp / (sp - sq)
            (px, py), (qx, qy) = poly[i], poly[j]
            out.append((px + t * (qx - px), py + t * (qy - py)))
            out_labels.append(labels[i])
    return out, out_labels


def voronoi_cell(
    region: Region, p: npt.ArrayLike, peers: Mapping[str, npt.ArrayLike]
) -> tuple[FloatArray, list[str]]:
    """Bounded Voronoi cell V_i of p (Definition 1) and its Voronoi neighbours N_i.

    Returns the cell as a (k, 2) counter-clockwise array ((0, 2) when empty, e.g. p far outside Q)
    and the names of the peers whose bisector contributes an edge longer than REL_TOL * sqrt|Q|.
    A peer at p's own position has no bisector and is ignored (no NaN, the cell is not split);
    so is a peer with a non-finite position.
    """
    px, py = np.asarray(p, dtype=np.float64)[:2].tolist()
    names = list(peers)
    xy = np.zeros((0, 2))
    if names:
        xy = np.array([peers[n] for n in names], dtype=np.float64).reshape(len(names), -1)[:, :2]
    return voronoi_cell_xy(region, px, py, names, xy)


def voronoi_cell_xy(
    region: Region, px: float, py: float, names: Sequence[str], xy: FloatArray
) -> tuple[FloatArray, list[str]]:
    """voronoi_cell with the peers as names and an (n, 2) float64 array of their positions."""
    tol = REL_TOL * region.scale
    poly: list[tuple[float, float]] = region._vertex_list  # _clip returns new lists
    labels: list[object] = region._edge_labels
    if len(names):
        d = xy - (px, py)
        dist = np.hypot(d[:, 0], d[:, 1])
        order = np.argsort(dist).tolist()
        dist_l, dx_l, dy_l = dist.tolist(), d[:, 0].tolist(), d[:, 1].tolist()
        r2 = max([(x - px) ** 2 + (y - py) ** 2 for x, y in poly])
        for idx in order:
            dj = dist_l[idx]
            if not dj > tol:  # coincident (no bisector) or not finite: cannot split the cell
                continue
            # A bisector at distance dj/2 cannot cut a cell whose farthest vertex is nearer.
            if 0.25 * dj * dj > r2 + tol * tol:
                break
            nx, ny = dx_l[idx] / dj, dy_l[idx] / dj
            c = nx * px + ny * py + 0.5 * dj
            new_poly, labels = _clip(poly, labels, nx, ny, c, names[idx], tol)
            if new_poly is not poly:
                if len(new_poly) < 3:
                    return np.zeros((0, 2)), []
                poly = new_poly
                r2 = max([(x - px) ** 2 + (y - py) ** 2 for x, y in poly])
    if polygon_area(poly) <= tol * region.scale:
        return np.zeros((0, 2)), []
    neighbours: list[str] = []
    k = len(poly)
    for i, lab in enumerate(labels):
        if isinstance(lab, str) and lab not in neighbours:
            (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % k]
            if math.hypot(x1 - x0, y1 - y0) > tol:
                neighbours.append(lab)
    return np.array(poly, dtype=np.float64), neighbours


def voronoi_partition(region: Region, positions: npt.ArrayLike) -> list[FloatArray]:
    """The bounded Voronoi diagram {V_i} of Definition 1: one cell per position, in order.

    From DELAUNAY_MIN_POINTS points on, a cell whose Delaunay circumcentres all lie inside Q is
    taken from them as it is (``fleet_voronoi.interior_cells``) and every other cell is clipped
    by its Delaunay neighbours only (the Voronoi neighbours are among them; a bisector of any
    other point is redundant), so the partition costs O(n log n); degenerate inputs (repeated or
    collinear points, small n) clip by every other point.
    """
    from adacov.runtime.coverage.fleet_voronoi import bounded_cells, interior_cells

    P = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    tri = triangulate(P)
    interior = None if tri is None else interior_cells(region, P, tri)
    found = bounded_cells(region, P, range(len(P)), candidates(P, tri), interior)
    return [cell for cell, _ in found]


def candidates(P: FloatArray, tri: Any | None) -> list[npt.NDArray[np.intp]]:
    """The points each point's cell is clipped by: its Delaunay neighbours in ``tri`` (a
    triangulation of P, ``triangulate``), or every other point when there is none."""
    near = None if tri is None else delaunay_neighbours(P, tri=tri)
    if near is not None:
        return near
    everyone = np.arange(len(P), dtype=np.intp)
    return [np.delete(everyone, i) for i in range(len(P))]


def triangulate(P: FloatArray, min_points: int = DELAUNAY_MIN_POINTS) -> Any | None:
    """scipy's Delaunay triangulation of P, or None below ``min_points`` points or when it
    would drop a point (repeated, collinear or non-finite points)."""
    if len(P) < max(min_points, 3) or not np.isfinite(P).all():
        return None
    from scipy.spatial import Delaunay, QhullError

    try:
        tri = Delaunay(P)
    except (QhullError, ValueError):
        return None  # collinear or otherwise degenerate
    if len(tri.coplanar):  # a repeated point is left out of the triangulation
        return None
    return tri


def delaunay_neighbours(
    P: FloatArray, min_points: int = DELAUNAY_MIN_POINTS, tri: Any | None = None
) -> list[npt.NDArray[np.intp]] | None:
    """Each point's Delaunay neighbours (a superset of its Voronoi neighbours), or None when
    there is no triangulation (``triangulate``); ``tri``: one already made of P."""
    tri = triangulate(P, min_points) if tri is None else tri
    if tri is None:
        return None
    indptr, indices = tri.vertex_neighbor_vertices
    return [np.asarray(indices[indptr[i] : indptr[i + 1]], dtype=np.intp) for i in range(len(P))]


def polygon_area(vertices: Sequence[Sequence[float]] | FloatArray) -> float:
    """Signed area (shoelace), positive for counter-clockwise vertices; 0 below 3 vertices.

    The one polygon area of the code (the region, the cells each tick, the tests' oracles use
    shapely)."""
    pts = vertices.tolist() if isinstance(vertices, np.ndarray) else list(vertices)
    if len(pts) < 3:
        return 0.0
    pairs = zip(pts, [*pts[1:], pts[0]], strict=True)
    return 0.5 * float(sum([x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in pairs]))
