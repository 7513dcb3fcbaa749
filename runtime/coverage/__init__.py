"""The paper's mathematics (Luna, Fierro, Abdallah, Wood, CDC 2010): pure, no I/O, clock or threads.

Where each equation lives:

====================  =====================================================================
paper                 code
====================  =====================================================================
Definition 1          ``geometry.voronoi_cell`` (half-plane clipping), ``voronoi_partition``
(1) cost H            ``metrics.coverage_cost`` (f = |q - p|^2), ``metrics.lloyd`` (its CVT)
(2) M, L, J, C        ``quadrature.integrate_cell`` (M, L, C), ``quadrature.polar_moment`` (J)
(4), (24) K(q)        ``basis.GaussianBasis`` (``K``, ``K_many``, ``phi``)
(8)-(9), (13)         ``estimator.estimator_step`` (semi-implicit), ``project_active_set``
(10) F_i              ``quadrature.CellIntegrals.g`` times the velocity, in ``estimator``
(11)-(12), II-D       ``estimator._excitation`` (Lambda, lambda with forgetting factor delta)
(14)-(15), (22)       ``steering.polar_state`` (rho, alpha, theta in the goal frame)
(16), Remark 2        ``steering.steering_law``, ``steering.steer`` (hysteresis, saturation)
(26), (27)            ``metrics.rho_bar``, ``metrics.consensus_error``
(28)-(31)             ``estimator.estimator_step``; as printed: ``estimator.explicit_euler_step``
Theorem 2             ``metrics.prediction_error`` (K(p_i)^T (a_hat_i - a) at the robots)
one robot's step      ``tick.coverage_tick`` (docs/algorithm.md)
the fleet's step      ``fleet.fleet_tick``: coverage_tick for every robot at once (the
                      synchronous simulator; ``fleet_cells``, ``fleet_voronoi``,
                      ``fleet_moments``, ``fleet_estimator``)
====================  =====================================================================
"""

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.estimator import (
    EstimatorState,
    consensus_gain_warning,
    estimator_step,
    explicit_euler_step,
)
from adacov.runtime.coverage.geometry import Region, voronoi_cell, voronoi_partition
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage.quadrature import CellIntegrals, integrate_cell, polygon_integral
from adacov.runtime.coverage.steering import Steering, steer
from adacov.runtime.coverage.tick import Peer, TickInput, TickResult, coverage_tick

__all__ = [
    "CellIntegrals",
    "CoverageParams",
    "EstimatorState",
    "GaussianBasis",
    "Peer",
    "Region",
    "Steering",
    "TickInput",
    "TickResult",
    "consensus_gain_warning",
    "coverage_tick",
    "estimator_step",
    "explicit_euler_step",
    "integrate_cell",
    "polygon_integral",
    "steer",
    "voronoi_cell",
    "voronoi_partition",
]
