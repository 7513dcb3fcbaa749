"""One robot's coverage step, pure: cell, centroid, law (16), estimator (docs/algorithm.md).

No I/O, no clock: the caller hands in the pose, the light reading and the fresh peers' states, and
gets back the command and the next estimator state.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.estimator import EstimatorState, estimator_step
from adacov.runtime.coverage.geometry import Region, polygon_area, voronoi_cell_xy
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage.quadrature import CellIntegrals, basis_moments, integrals_from_moments
from adacov.runtime.coverage.steering import Steering, steer

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Peer:
    """A fresh peer's last state: position (2,) and estimate a_hat (m,)."""

    position: FloatArray
    a_hat: FloatArray
    #: (x, y) as 16 bytes of float64, the geometry cache's key: built with the Peer (once per
    #: received message), so the position must not be changed in place afterwards
    position_bytes: bytes = field(init=False, repr=False)

    def __post_init__(self) -> None:
        xy = np.asarray(self.position, dtype=np.float64)[:2].tobytes()
        object.__setattr__(self, "position_bytes", xy)


@dataclass(frozen=True)
class TickInput:
    """Robot i's own measurements this tick (pose in metres/radians, phi in density units)."""

    x: float
    y: float
    heading: float
    phi_meas: float | None
    peers: Mapping[str, Peer]
    parked: bool
    #: last tick's theta while moving (None at rest): keeps theta continuous across +-pi
    theta_prev: float | None = None


@dataclass(frozen=True, eq=False)
class TickResult:
    """The cell V_i, neighbours N_i, integrals (2), command (16) and next estimator state."""

    cell: FloatArray
    neighbours: list[str]
    integrals: CellIntegrals
    steering: Steering
    state: EstimatorState


#: cells remembered by _cell_geometry: a robot and its peers that stand still (parked) give the
#: same inputs bit for bit, tick after tick; one entry per robot of an in-process fleet suffices
GEOMETRY_CACHE_SIZE = 512


@functools.lru_cache(maxsize=GEOMETRY_CACHE_SIZE)
def _cell_geometry(
    region: Region, basis: GaussianBasis, x: float, y: float, names: tuple[str, ...], blob: bytes
) -> tuple[FloatArray, tuple[str, ...], FloatArray, FloatArray, FloatArray, float]:
    """V_i, N_i, the basis moments (∫K, g) of step 1-2, K(p_i) and |V_i|: functions of the
    positions.

    ``blob`` holds the peers' float64 (x, y) in the order of ``names``: a bytes key compares
    bit for bit, so a hit returns exactly what the computation would. The arrays are shared
    between hits and therefore read-only.
    """
    pos = np.frombuffer(blob, dtype=np.float64).reshape(-1, 2)
    cell, neighbours = voronoi_cell_xy(region, x, y, names, pos)
    cell.setflags(write=False)
    int_K, g = _cell_moments(basis, x, y, cell.tobytes())
    K_p = basis.K((x, y))  # K(p_i) for (28)-(29): a function of the position too
    K_p.setflags(write=False)
    return cell, tuple(neighbours), int_K, g, K_p, polygon_area(cell)


@functools.lru_cache(maxsize=GEOMETRY_CACHE_SIZE)
def _cell_moments(
    basis: GaussianBasis, x: float, y: float, cell: bytes
) -> tuple[FloatArray, FloatArray]:
    """basis_moments of a cell given as float64 (x, y) bytes: a peer that moved without
    touching V_i (not a Voronoi neighbour) leaves the cell bit for bit the same."""
    vertices = np.frombuffer(cell, dtype=np.float64).reshape(-1, 2)
    int_K, g = basis_moments(vertices, np.array([x, y], dtype=np.float64), basis)
    int_K.setflags(write=False)
    g.setflags(write=False)
    return int_K, g


def _positions_key(peers: Mapping[str, Peer]) -> tuple[tuple[str, ...], bytes]:
    return tuple(peers), b"".join([peer.position_bytes for peer in peers.values()])


def coverage_tick(params: CoverageParams, state: EstimatorState, inp: TickInput) -> TickResult:
    """Steps 1-4: V_i and N_i, C_i of phi_hat_i, law (16) towards C_i, estimator (28)-(31).

    An empty cell (the robot far outside Q, every point closer to a peer) steers to the nearest
    point of Q and adapts without the f_i term, whose integral is then zero anyway. A centroid
    outside Q (possible only for a signed phi_hat, projection "off") is replaced by its nearest
    point of Q.
    """
    p = np.array([inp.x, inp.y], dtype=np.float64)
    x, y = float(inp.x), float(inp.y)
    cell, nbrs, int_K, g, K_p, area = _cell_geometry(
        params.region, params.basis, x, y, *_positions_key(inp.peers)
    )
    neighbours = list(nbrs)
    integrals = integrals_from_moments(int_K, g, p, state.a_hat)
    rho_min = params.parking_radius(area)
    goal = integrals.centroid
    if not (integrals.mass > 0 and params.region.contains(goal[0], goal[1], rho_min)):
        # only with projection "off" can phi_hat go negative and C leave Q; never chase it
        goal = params.region.closest_point(goal if integrals.mass > 0 else p)
    steering = steer(
        (inp.x, inp.y, inp.heading),
        goal,
        params,
        inp.parked,
        rho_min=rho_min,
        theta_prev=inp.theta_prev,
    )
    velocity = (steering.u * math.cos(inp.heading), steering.u * math.sin(inp.heading))
    new_state = estimator_step(
        params,
        state,
        K_p,
        inp.phi_meas,
        integrals.g,
        velocity,
        [inp.peers[name].a_hat for name in neighbours],
    )
    return TickResult(cell, neighbours, integrals, steering, new_state)
