"""Region validation and Voronoi cells/neighbours against shapely's Voronoi diagram."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Polygon

from adacov.runtime.config import ConfigError
from adacov.runtime.coverage.geometry import Region, polygon_area, voronoi_cell, voronoi_partition
from adacov.runtime.coverage_config import parse_region

SQUARE = parse_region([[0, 0], [1, 0], [1, 1], [0, 1]])
HEXAGON = parse_region(
    [[math.cos(t) * 2 + 1, math.sin(t) * 1.5 - 3] for t in np.arange(6) * math.pi / 3]
)
LAB = parse_region([[0, 0], [4.7, 0], [4.7, 6.6], [0, 6.6]])


def test_region_basic_properties() -> None:
    assert SQUARE.area == pytest.approx(1.0)
    assert SQUARE.bounds == (0.0, 0.0, 1.0, 1.0)
    assert SQUARE.contains(0.5, 0.5)
    assert SQUARE.contains(1.0, 1.0)
    assert not SQUARE.contains(1.001, 0.5)
    assert SQUARE.contains(1.001, 0.5, tol=0.01)
    assert LAB.area == pytest.approx(4.7 * 6.6)
    assert Polygon(HEXAGON.vertices).area == pytest.approx(HEXAGON.area)


@pytest.mark.parametrize(
    ("pts", "words"),
    [
        ([[0, 0], [0, 1], [1, 1], [1, 0]], "clockwise"),
        ([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]], "convex"),  # dart
        ([[0, 0], [1, 0], [0.5, 0.8], [0, 0.3], [1, 0.3], [0.5, 0.8]], "coincide"),
        ([[0, 0], [1, 0], [2, 0], [1, 1]], "collinear"),
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "coincide"),
        ([[0, 0], [1, 1], [2, 2]], "collinear"),
        ([[0, 0], [1, 0]], "at least 3"),
        ([[1, 1], [1, 1], [1, 1]], "coincide"),
    ],
)
def test_region_rejects_bad_polygons(pts: list, words: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_region(pts, path="robot.coverage.region")
    assert str(exc.value).startswith("robot.coverage.region")
    assert words in str(exc.value)


def test_region_rejects_pentagram_and_bad_numbers() -> None:
    star = [[math.cos(t), math.sin(t)] for t in np.arange(5) * 4 * math.pi / 5]
    with pytest.raises(ConfigError, match="convex"):
        parse_region(star)
    with pytest.raises(ConfigError, match=r"^coverage\.region\[1\]"):
        parse_region([[0, 0], [1, "a"], [0, 1]])
    with pytest.raises(ConfigError, match=r"^coverage\.region\[2\]"):
        parse_region([[0, 0], [1, 0], [0, float("nan")]])


def test_closest_point() -> None:
    assert np.allclose(SQUARE.closest_point((0.3, 0.4)), (0.3, 0.4))
    assert np.allclose(SQUARE.closest_point((2.0, 0.5)), (1.0, 0.5))
    assert np.allclose(SQUARE.closest_point((-1.0, -3.0)), (0.0, 0.0))


def _shapely_cells(region: Region, pts: np.ndarray) -> list[Polygon]:
    poly = Polygon(region.vertices)
    diagram = shapely.voronoi_polygons(MultiPoint(pts), extend_to=poly, ordered=True)
    return [g.intersection(poly) for g in diagram.geoms]


def _shared_length(a: Polygon, b: Polygon, eps: float) -> float:
    """Length of b's boundary within ``eps`` of a: two cells computed separately may put their
    common edge 1e-16 apart, and then an exact boundary intersection is only points."""
    return float(b.boundary.intersection(a.buffer(eps)).length)


def _positions(region: Region, n_max: int = 14):
    """Points of the bounding box; those outside the region moved to its nearest boundary point
    (robots on the edge are cases too; filtering them out starved hypothesis on the hexagon)."""
    xmin, ymin, xmax, ymax = region.bounds

    def inside(p: tuple[float, float]) -> tuple[float, float]:
        return p if region.contains(*p) else tuple(region.closest_point(p).tolist())

    coords = st.tuples(st.floats(xmin, xmax), st.floats(ymin, ymax)).map(inside)
    return st.lists(coords, min_size=2, max_size=n_max).map(np.array)


def _check_against_shapely(region: Region, pts: np.ndarray) -> None:
    scale = math.sqrt(region.area)
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assume(d.min() > 1e-3 * scale)
    assume(all(region.contains(x, y, tol=1e-12 * scale) for x, y in pts))
    ref = _shapely_cells(region, pts)
    names = [f"r{i}" for i in range(len(pts))]
    cells, neigh = [], []
    for i in range(len(pts)):
        peers = {names[j]: pts[j] for j in range(len(pts)) if j != i}
        cell, nb = voronoi_cell(region, pts[i], peers)
        assert polygon_area(cell) > 0  # counter-clockwise
        ours = Polygon(cell)
        assert ours.is_valid
        # the same polygon, by Hausdorff distance and area (no overlay op: GEOS's overlay of two
        # copies of one polygon with vertices 1e-16 apart can fail). A vertex within the clip's
        # "on the line" tolerance (1e-9 |Q|^0.5) of a bisector is kept: at a grazing angle the
        # corner then sits up to a few 1e-9 from shapely's
        assert ours.hausdorff_distance(ref[i]) < 1e-6 * scale
        assert abs(ours.area - ref[i].area) < 1e-9 * region.area
        cells.append(ours)
        neigh.append(set(nb))
    assert sum(c.area for c in cells) == pytest.approx(region.area, rel=1e-9)
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            # shrunk by 1e-9 first: two cells sharing an edge whose ends differ by 1e-16 can
            # make GEOS's overlay of the touching pair return one of them whole
            shrunk = cells[i].buffer(-1e-9 * scale)
            assert shrunk.intersection(cells[j]).area < 1e-9 * region.area
            shared = _shared_length(ref[i], ref[j], 1e-9 * scale)
            if 1e-12 * scale < shared < 1e-6 * scale:
                continue  # cells meeting at a (near-degenerate) vertex: either answer is right
            expected = shared >= 1e-6 * scale
            assert (names[j] in neigh[i]) == expected, (i, j, shared)
            assert (names[i] in neigh[j]) == expected, (i, j, shared)


@settings(max_examples=80, deadline=None)
@given(_positions(SQUARE))
def test_cells_match_shapely_in_square(pts: np.ndarray) -> None:
    _check_against_shapely(SQUARE, pts)


@settings(max_examples=40, deadline=None)
@given(_positions(HEXAGON))
def test_cells_match_shapely_in_hexagon(pts: np.ndarray) -> None:
    _check_against_shapely(HEXAGON, pts)


@settings(max_examples=30, deadline=None)
@given(_positions(LAB, n_max=8))
def test_cells_match_shapely_in_lab(pts: np.ndarray) -> None:
    _check_against_shapely(LAB, pts)


def test_no_peers_gives_the_region() -> None:
    cell, nb = voronoi_cell(HEXAGON, (1.0, -3.0), {})
    assert nb == []
    assert Polygon(cell).symmetric_difference(Polygon(HEXAGON.vertices)).area < 1e-12


def test_grid_degenerate_vertices_are_not_neighbours() -> None:
    # 2x2 grid: the four cells meet at one point, so diagonal robots share no edge.
    pts = {"a": (0.25, 0.25), "b": (0.75, 0.25), "c": (0.25, 0.75), "d": (0.75, 0.75)}
    cell, nb = voronoi_cell(SQUARE, pts["a"], {k: v for k, v in pts.items() if k != "a"})
    assert sorted(nb) == ["b", "c"]
    assert Polygon(cell).area == pytest.approx(0.25)


def test_coincident_peer_gives_no_nan() -> None:
    p = (0.4, 0.6)
    cell, nb = voronoi_cell(SQUARE, p, {"twin": p})
    assert np.all(np.isfinite(cell)) and nb == []
    assert polygon_area(cell) == pytest.approx(1.0)
    cell, nb = voronoi_cell(SQUARE, p, {"twin": np.array(p), "other": (0.8, 0.6)})
    assert nb == ["other"]
    assert polygon_area(cell) == pytest.approx(0.6)


def test_robot_outside_region() -> None:
    # Outside but alone: the cell is still all of Q (p is not in it).
    cell, _ = voronoi_cell(SQUARE, (1.5, 0.5), {})
    assert polygon_area(cell) == pytest.approx(1.0)
    # Far outside with a peer inside: every point of Q is nearer the peer.
    cell, nb = voronoi_cell(SQUARE, (5.0, 0.5), {"in": (0.5, 0.5)})
    assert cell.shape == (0, 2) and nb == []
    # Just outside: a thin slab next to the edge, clipped by the bisector x = 0.95.
    cell, nb = voronoi_cell(SQUARE, (1.1, 0.5), {"in": (0.8, 0.5)})
    assert nb == ["in"]
    assert polygon_area(cell) == pytest.approx(0.05)


def test_partition_tiles_the_region() -> None:
    rng = np.random.default_rng(4)
    pts = rng.uniform(0.2, 4.5, (20, 2))
    cells = voronoi_partition(LAB, pts)
    assert sum(polygon_area(c) for c in cells) == pytest.approx(LAB.area, rel=1e-12)
    for c, p in zip(cells, pts, strict=True):
        assert Polygon(c).contains(shapely.Point(p))


def test_non_finite_peer_is_ignored() -> None:
    cell, nb = voronoi_cell(SQUARE, (0.3, 0.3), {"bad": (math.nan, 0.5), "ok": (0.7, 0.3)})
    assert nb == ["ok"]
    assert polygon_area(cell) == pytest.approx(0.5)


def test_closed_ring_gets_a_hint() -> None:
    with pytest.raises(ConfigError, match="do not repeat the first point"):
        parse_region([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]])


def test_contains_all_agrees_with_shapely() -> None:
    region = parse_region([[0, 0], [2, 0], [2.5, 1.5], [0.5, 2]])
    poly = Polygon(region.vertices)
    rng = np.random.default_rng(2)
    for _ in range(200):
        pts = rng.uniform(-0.2, 2.7, (int(rng.integers(1, 4)), 2))
        expected = all(poly.covers(shapely.Point(*p)) for p in pts)
        assert region.contains_all(pts) == expected
