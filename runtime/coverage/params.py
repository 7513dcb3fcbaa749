"""Coverage parameters: everything one robot's tick needs, as plain values, and their fingerprint.

Parsing the ``coverage:`` config section into them is the config layer's job
(``adacov.runtime.coverage_config``); the core takes the values and imports no config code.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.geometry import Region

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CoverageParams:
    """Everything one robot's coverage tick needs; identical across a fleet (see fingerprint)."""

    region: Region
    basis: GaussianBasis
    gamma: float
    k: float
    h: float
    rho_min: float  # metres: the fixed parking radius, or the floor of the cell-relative one
    rho_min_cell: float  # rho_min_i = max(rho_min, rho_min_cell sqrt(|V_i|)); 0 = fixed radius
    Gamma: FloatArray  # (m,) diagonal of the adaptation gain matrix of (8)
    xi: float
    zeta: float
    delta: float
    beta: float
    dt: float  # seconds
    f_term: bool
    projection: str
    v_max_m_s: float
    omega_max_rad_s: float
    #: upper bound of every a_j: the density at the light sensor's full scale
    #: (full_scale_lux / lux_per_unit); the basis peaks at 1, so phi(mu_j) >= a_j
    a_max: float = math.inf
    #: W-MSR: per entry, up to trim_f neighbour values above and below a_i are left out of (9)
    trim_f: int = 1
    #: the paper's square-wave weighting (II-D): Lambda and lambda keep only the last window_s
    #: seconds of readings (times e^{-delta (t - tau)}); inf: every reading, exponential forgetting
    window_s: float = math.inf

    def fingerprint(self) -> str:
        """16 hex chars of sha256 over canonical JSON of region, basis, gains and dt.

        Speed limits are left out: robots with different bases may still share a fleet.
        """
        doc = {
            "region": self.region.to_json(),
            "basis": self.basis.to_json(),
            "steering": [self.gamma, self.k, self.h, self.rho_min, self.rho_min_cell],
            "estimator": {
                "Gamma": self.Gamma.tolist(),
                "xi": self.xi,
                "zeta": self.zeta,
                "delta": self.delta,
                "beta": self.beta,
                "a_max": self.a_max if math.isfinite(self.a_max) else None,
                "trim_f": self.trim_f,
                "f_term": self.f_term,
                "projection": self.projection,
            },
            "dt": self.dt,
        }
        if math.isfinite(self.window_s):  # absent when off: older fingerprints stay valid
            doc["estimator"]["window_s"] = self.window_s  # type: ignore[index]
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    def parking_radius(self, cell_area: float) -> float:
        """rho_min of Remark 2 for a cell of ``cell_area`` m^2 (see ``rho_min_cell``)."""
        if self.rho_min_cell <= 0.0 or not cell_area > 0.0:
            return self.rho_min
        return max(self.rho_min, self.rho_min_cell * math.sqrt(cell_area))
