"""One synchronous coverage step of a whole fleet, pure: ``tick.coverage_tick`` for every robot at
once (the simulator's step, docs/algorithm.md "Simulator").

Every robot's cell comes from the positions of this step (one Delaunay, ``fleet_cells``) and its
consensus term from the estimates of the previous step; all estimates are then replaced together.
Robot i's result is what ``coverage_tick`` gives for its pose and reading with the other robots
as peers at those positions and estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.fleet_cells import FleetCellCache, FleetCells
from adacov.runtime.coverage.fleet_estimator import FleetEstimate, fleet_estimator_step
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage.quadrature import centroids_from
from adacov.runtime.coverage.steering import Steering, steer

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class FleetTick:
    """One step of every robot: cells, mass and centroid of (2) under its a_hat, command (16),
    and the fleet's next estimator state."""

    cells: FleetCells
    mass: FloatArray  # (n,)
    centroid: FloatArray  # (n, 2); the position where the cell has no mass
    steering: list[Steering]
    estimate: FleetEstimate


def fleet_tick(
    params: CoverageParams,
    est: FleetEstimate,
    poses: FloatArray,
    phi_meas: FloatArray,
    parked: BoolArray,
    theta_prev: FloatArray,
    cache: FleetCellCache,
    own: IntArray | None = None,
    a_all: FloatArray | None = None,
) -> FleetTick:
    """Steps 1-4 of the tick for the robots ``own`` (default: all) of a fleet at ``poses``
    (n, 3), whose previous estimates are ``a_all`` (n, m; default ``est.a_hat``). Per own robot:
    ``est``'s rows, phi_meas NaN where missing, parked, theta_prev NaN where it was at rest."""
    P = np.ascontiguousarray(poses[:, :2], dtype=np.float64)
    rows = np.arange(len(P)) if own is None else np.asarray(own, dtype=np.intp)
    mine = poses[rows]
    cells = cache.compute(P, rows)
    A = est.a_hat
    mass = np.einsum("nm,nm->n", A, cells.int_K)
    rel = np.einsum("nm,nmc->nc", A, cells.g)  # ∫ (q - p) phi, relative to p
    has_mass = mass > 0
    centroid = centroids_from(mass, rel, P[rows])
    steering = [
        _steer(params, mine[j], centroid[j], bool(has_mass[j]), cells.area[j], parked[j], t)
        for j, t in enumerate(theta_prev.tolist())
    ]
    u = np.array([st.u for st in steering])
    velocity = u[:, None] * np.column_stack([np.cos(mine[:, 2]), np.sin(mine[:, 2])])
    K_p = params.basis.K_many(P[rows])
    new = fleet_estimator_step(
        params, est, K_p, phi_meas, cells.g, velocity, cells.neighbours, a_all
    )
    return FleetTick(cells, mass, centroid, steering, new)


def _steer(
    params: CoverageParams,
    pose: FloatArray,
    centroid: FloatArray,
    has_mass: bool,
    area: float,
    parked: bool,
    theta_prev: float,
) -> Steering:
    """coverage_tick's goal (C_i, or the nearest point of Q) and law (16) for one robot."""
    rho_min = params.parking_radius(float(area))
    goal = centroid
    if not (has_mass and params.region.contains(goal[0], goal[1], rho_min)):
        goal = params.region.closest_point(centroid)  # the position itself when no mass
    return steer(
        pose,
        goal,
        params,
        bool(parked),
        rho_min=rho_min,
        theta_prev=theta_prev if math.isfinite(theta_prev) else None,
    )
