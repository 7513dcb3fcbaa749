"""One robot's coverage step as a pure function: cell, centroid, law (16), estimator (DESIGN §2).

No I/O, no clock: the caller hands in the pose, the light reading and the fresh peers' states, and
gets back the command and the next estimator state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from runtime.coverage.estimator import EstimatorState, estimator_step
from runtime.coverage.geometry import voronoi_cell
from runtime.coverage.params import CoverageParams
from runtime.coverage.quadrature import CellIntegrals, integrate_cell
from runtime.coverage.steering import Steering, steer

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Peer:
    """A fresh peer's last state: position (2,) and estimate a_hat (m,)."""

    position: FloatArray
    a_hat: FloatArray


@dataclass(frozen=True)
class TickInput:
    """Robot i's own measurements this tick (pose in metres/radians, phi in density units)."""

    x: float
    y: float
    heading: float
    phi_meas: float | None
    peers: Mapping[str, Peer]
    parked: bool


@dataclass(frozen=True, eq=False)
class TickResult:
    """The cell V_i, neighbours N_i, integrals (2), command (16) and next estimator state."""

    cell: FloatArray
    neighbours: list[str]
    integrals: CellIntegrals
    steering: Steering
    state: EstimatorState


def coverage_tick(params: CoverageParams, state: EstimatorState, inp: TickInput) -> TickResult:
    """Steps 1-4: V_i and N_i, C_i of phi_hat_i, law (16) towards C_i, estimator (28)-(31).

    An empty cell (the robot far outside Q, every point closer to a peer) steers to the nearest
    point of Q and adapts without the f_i term, whose integral is then zero anyway. A centroid
    outside Q (possible only for a signed phi_hat, projection "off") is replaced by its nearest
    point of Q.
    """
    p = np.array([inp.x, inp.y], dtype=np.float64)
    positions = {name: peer.position for name, peer in inp.peers.items()}
    cell, neighbours = voronoi_cell(params.region, p, positions)
    integrals = integrate_cell(cell, p, params.basis, state.a_hat)
    goal = integrals.centroid
    if not (integrals.mass > 0 and params.region.contains(goal[0], goal[1], params.rho_min)):
        # only with projection "off" can phi_hat go negative and C leave Q; never chase it
        goal = params.region.closest_point(goal if integrals.mass > 0 else p)
    steering = steer((inp.x, inp.y, inp.heading), goal, params, inp.parked)
    velocity = (steering.u * math.cos(inp.heading), steering.u * math.sin(inp.heading))
    new_state = estimator_step(
        params,
        state,
        params.basis.K(p),
        inp.phi_meas,
        integrals.g,
        velocity,
        [inp.peers[name].a_hat for name in neighbours],
    )
    return TickResult(cell, neighbours, integrals, steering, new_state)
