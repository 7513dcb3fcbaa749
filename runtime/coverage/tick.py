"""One robot's coverage step, pure: cell, centroid, law (16), estimator (docs/algorithm.md).

No I/O, no clock: the caller hands in the pose, the light reading and the fresh peers' states, and
gets back the command and the next estimator state.
"""

from __future__ import annotations

import math
import struct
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

    @classmethod
    def from_xy(cls, x: float, y: float, a_hat: FloatArray) -> Peer:
        """The same Peer from plain floats, without the array round trip (n - 1 per tick)."""
        xy = struct.pack("2d", x, y)
        peer = object.__new__(cls)
        object.__setattr__(peer, "position", np.frombuffer(xy, dtype=np.float64))
        object.__setattr__(peer, "a_hat", a_hat)
        object.__setattr__(peer, "position_bytes", xy)
        return peer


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


class CellCache:
    """One robot's last cell: V_i, N_i, the basis moments (∫K, g), K(p_i) and |V_i|, with the
    positions they were computed from.

    Owned by the caller (a ``Robot`` holds one), bound to one region and basis. A robot and its
    peers that stand still (parked) give the same inputs bit for bit, tick after tick; a peer
    that moved without touching V_i (not a Voronoi neighbour) leaves the cell, and so the
    moments, bit for bit the same. Keys are bytes and compare exactly, so a hit returns what
    the computation would; the arrays are shared between hits and therefore read-only.
    """

    def __init__(self, region: Region, basis: GaussianBasis) -> None:
        self.region, self.basis = region, basis
        self.hits = self.misses = 0
        self._key: tuple[float, float, tuple[str, ...], bytes] | None = None
        self._geometry: tuple[FloatArray, tuple[str, ...], FloatArray, float] | None = None
        self._moments_key: tuple[float, float, bytes] | None = None
        self._moments: tuple[FloatArray, FloatArray] | None = None

    def cell(
        self, x: float, y: float, peers: Mapping[str, Peer]
    ) -> tuple[FloatArray, tuple[str, ...], FloatArray, FloatArray, FloatArray, float]:
        """V_i, N_i, ∫K, g (steps 1-2 of the tick), K(p_i) and |V_i|: functions of positions."""
        key = (x, y, tuple(peers), b"".join([peer.position_bytes for peer in peers.values()]))
        if key == self._key and self._geometry is not None:
            self.hits += 1
        else:
            self.misses += 1
            self._key, self._geometry = key, self._compute(x, y, key[2], key[3])
        cell, neighbours, K_p, area = self._geometry
        return (cell, neighbours, *self._cell_moments(x, y, cell), K_p, area)

    def _compute(
        self, x: float, y: float, names: tuple[str, ...], blob: bytes
    ) -> tuple[FloatArray, tuple[str, ...], FloatArray, float]:
        pos = np.frombuffer(blob, dtype=np.float64).reshape(-1, 2)
        cell, neighbours = voronoi_cell_xy(self.region, x, y, names, pos)
        cell.setflags(write=False)
        K_p = self.basis.K((x, y))  # K(p_i) for (28)-(29): a function of the position too
        K_p.setflags(write=False)
        return cell, tuple(neighbours), K_p, polygon_area(cell)

    def _cell_moments(self, x: float, y: float, cell: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = (x, y, cell.tobytes())
        if key != self._moments_key or self._moments is None:
            int_K, g = basis_moments(cell, np.array([x, y], dtype=np.float64), self.basis)
            int_K.setflags(write=False)
            g.setflags(write=False)
            self._moments_key, self._moments = key, (int_K, g)
        return self._moments


def coverage_tick(
    params: CoverageParams,
    state: EstimatorState,
    inp: TickInput,
    cache: CellCache | None = None,
) -> TickResult:
    """Steps 1-4: V_i and N_i, C_i of phi_hat_i, law (16) towards C_i, estimator (28)-(31).

    ``cache`` (one per robot, built for ``params``' region and basis) skips the cell and its
    moments when the positions did not change; without it they are computed.

    An empty cell (the robot far outside Q, every point closer to a peer) steers to the nearest
    point of Q and adapts without the f_i term, whose integral is then zero anyway. A centroid
    outside Q (possible only for a signed phi_hat, projection "off") is replaced by its nearest
    point of Q.
    """
    p = np.array([inp.x, inp.y], dtype=np.float64)
    x, y = float(inp.x), float(inp.y)
    if cache is None:
        cache = CellCache(params.region, params.basis)
    elif cache.region is not params.region or cache.basis is not params.basis:
        raise ValueError("the cell cache was built for another region or basis")
    cell, nbrs, int_K, g, K_p, area = cache.cell(x, y, inp.peers)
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
