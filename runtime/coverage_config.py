"""The ``coverage:`` config section -> ``CoverageParams``, every error naming its key path.

The config layer of the pure core (``adacov.runtime.coverage`` imports no config code). Defaults
are the paper's simulation gains (section IV): gamma = 3, k = h = 1, Gamma = I, xi = 1000,
zeta = 1, delta = 1, beta = 0.1, dt = 0.1 s; the parking radius defaults to RHO_MIN_CELL
sqrt(|V_i|), the robot's own cell.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from adacov.runtime.config import (
    ConfigError,
    boolean,
    check_keys,
    join,
    number,
    points,
    real,
    section,
    string,
)
from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage.estimator import PROJECTIONS, consensus_gain_warning
from adacov.runtime.coverage.geometry import Region
from adacov.runtime.coverage.params import CoverageParams, FloatArray

#: Voronoi degree assumed by the load-time consensus check when the fleet size is not given;
#: a spread-out planar fleet rarely has a cell with more than 8 neighbours.
DEFAULT_MAX_DEGREE = 8
#: default parking radius: rho_min_i = RHO_MIN_CELL * sqrt(|V_i|) (docs/algorithm.md, Remark 2)
RHO_MIN_CELL = 2e-4
#: the floor of a cell-relative radius, and the goal tolerance: RHO_MIN_FLOOR_REL * sqrt(|Q|)
RHO_MIN_FLOOR_REL = 1e-5
#: physical ranges of the section's numbers (a value outside is a config error with its key).
#: Basis size: Lambda is m x m per robot and a_hat crosses the radio 10 times a second.
MAX_GRID_AXIS, MAX_BASIS = 64, 1024
#: sigma2 (m^2) relative to the region's area: narrower resolves nothing, wider is flat
SIGMA2_REL = (1e-6, 1e2)
#: a dead zone wider than this fraction of sqrt(|Q|) would park robots far from their centroid
RHO_MIN_MAX_REL = 0.1
#: the estimator's lower and upper bound and the W-MSR trimming (docs/algorithm.md)
ESTIMATOR_KEYS = (
    "Gamma", "xi", "zeta", "delta", "beta", "a_max", "trim_f", "f_term", "projection",
    "window_s",
)  # fmt: skip
WINDOW_MAX_S = 3600.0  # window_s: an hour of readings (36000 terms at 10 Hz) is plenty
A_MAX_LIMIT = 1e9  # a_max (density units): any light sensor's full scale is far below
GAIN_MAX = 1e3  # gamma, k, h, zeta, delta, beta (paper: 3, 1, 1, 1, 1, 0.1)
ADAPT_GAIN_MAX = 1e6  # xi and the entries of Gamma (paper: 1000, 1)
DT_S = (1e-3, 1.0)  # the control period
V_MAX_M_S, OMEGA_MAX_RAD_S = 10.0, 50.0  # far above any wheeled lab robot (P3-AT: 0.7, 5.2)


def parse_region(pts: Any, path: str = "coverage.region") -> Region:
    """Config points -> a checked convex, counter-clockwise Region; ConfigError names ``path``."""
    if isinstance(pts, np.ndarray):
        pts = pts.tolist()
    try:
        return Region.convex(points(pts, path, min_count=3))
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(path, str(exc)) from None


def parse_coverage(
    mapping: Mapping[str, Any], path: str = "coverage", *, n_robots: int | None = None
) -> CoverageParams:
    """Parse and validate; ConfigError names the key. Warns on a risky consensus gain.

    ``n_robots`` (when known) sharpens the consensus check: max Voronoi degree <= n - 1.
    """
    if not isinstance(mapping, Mapping):
        raise ConfigError(path, "must be a mapping")
    check_keys(mapping, ["region", "basis", "steering", "estimator", "dt", "limits"], path)
    if "region" not in mapping:
        raise ConfigError(join(path, "region"), "missing")
    region = parse_region(mapping["region"], join(path, "region"))
    basis = _basis(section(mapping, "basis", path, required=True), region, join(path, "basis"))
    st_path = join(path, "steering")
    st = section(mapping, "steering", path)
    check_keys(st, ["gamma", "k", "h", "rho_min", "rho_min_cell"], st_path)
    rho_min, rho_min_cell = _parking(st, region, st_path)
    es_path = join(path, "estimator")
    es = section(mapping, "estimator", path)
    check_keys(es, ESTIMATOR_KEYS, es_path)
    beta = _gain(es, "beta", es_path, 0.1)
    dt = number(mapping, "dt", path, 0.1, lo=DT_S[0], hi=DT_S[1])
    lim_path = join(path, "limits")
    lim = section(mapping, "limits", path)
    check_keys(lim, ["v_m_s", "omega_rad_s"], lim_path)
    params = CoverageParams(
        region=region,
        basis=basis,
        gamma=_gain(st, "gamma", st_path, 3.0),
        k=_gain(st, "k", st_path, 1.0),
        h=_gain(st, "h", st_path, 1.0),
        rho_min=rho_min,
        rho_min_cell=rho_min_cell,
        Gamma=_gamma(es.get("Gamma", 1.0), basis.m, join(es_path, "Gamma")),
        xi=number(es, "xi", es_path, 1000.0, lo=0.0, hi=ADAPT_GAIN_MAX),
        zeta=number(es, "zeta", es_path, 1.0, lo=0.0, hi=GAIN_MAX),
        delta=number(es, "delta", es_path, 1.0, lo=0.0, hi=GAIN_MAX),
        beta=beta,
        dt=dt,
        f_term=boolean(es, "f_term", es_path, True),
        projection=string(es, "projection", es_path, "active_set", choices=PROJECTIONS),
        v_max_m_s=_limit(lim, "v_m_s", lim_path, 0.4, V_MAX_M_S),
        omega_max_rad_s=_limit(lim, "omega_rad_s", lim_path, 1.5, OMEGA_MAX_RAD_S),
        a_max=_a_max(es, es_path, beta),
        trim_f=_count(es.get("trim_f", 1), join(es_path, "trim_f")),
        window_s=_window(es, es_path, dt),
    )
    degree = DEFAULT_MAX_DEGREE if n_robots is None else max(int(n_robots) - 1, 0)
    msg = consensus_gain_warning(params.zeta * float(params.Gamma.max()), params.dt, degree)
    if msg is not None:
        warnings.warn(f"{es_path}.zeta: {msg}", RuntimeWarning, stacklevel=2)
    return params


def _window(es: Mapping[str, Any], path: str, dt: float) -> float:
    """The square-wave window ``window_s`` in [dt, 3600] s; null (the default): none."""
    if es.get("window_s") is None:
        return math.inf
    return number(es, "window_s", path, lo=dt, hi=WINDOW_MAX_S)


def _a_max(es: Mapping[str, Any], path: str, beta: float) -> float:
    """``a_max`` above ``beta``; null (the default) leaves the estimate unbounded above."""
    if es.get("a_max") is None:
        return math.inf
    return number(es, "a_max", path, lo=beta, hi=A_MAX_LIMIT, strict_lo=True)


def _count(value: Any, where: str) -> int:
    """W-MSR's F: how many extreme neighbour values per side are trimmed, in [0, 8]."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 8:
        raise ConfigError(where, f"must be an integer in [0, 8], got {value!r}")
    return value


def _parking(st: Mapping[str, Any], region: Region, path: str) -> tuple[float, float]:
    """(rho_min, rho_min_cell): a set ``rho_min`` is a fixed radius unless ``rho_min_cell`` is
    set too (then it is the floor); by default the radius is RHO_MIN_CELL sqrt(|V_i|)."""
    cell = st.get("rho_min_cell")
    cell_frac = (
        number(st, "rho_min_cell", path, lo=0.0, hi=0.5)
        if cell is not None
        else (RHO_MIN_CELL if st.get("rho_min") is None else 0.0)
    )
    if st.get("rho_min") is None:
        return RHO_MIN_FLOOR_REL * math.sqrt(region.area), cell_frac
    hi = RHO_MIN_MAX_REL * math.sqrt(region.area)
    return number(st, "rho_min", path, lo=0.0, hi=hi, strict_lo=True), cell_frac


def _basis(spec: dict[str, Any], region: Region, path: str) -> GaussianBasis:
    """{grid: [nx, ny], sigma2} or {means: [[x, y], ...], sigma2}; at most MAX_BASIS of them."""
    check_keys(spec, ["grid", "means", "sigma2"], path)
    lo, hi = (rel * region.area for rel in SIGMA2_REL)
    sigma2 = number(spec, "sigma2", path, lo=lo, hi=hi)
    if ("grid" in spec) == ("means" in spec):
        raise ConfigError(path, "give exactly one of 'grid: [nx, ny]' or 'means: [[x, y], ...]'")
    if "means" in spec:
        means = points(spec["means"], join(path, "means"), max_count=MAX_BASIS)
        return GaussianBasis(means, sigma2)
    grid = spec["grid"]
    gpath = join(path, "grid")
    if not isinstance(grid, list | tuple) or len(grid) != 2:
        raise ConfigError(gpath, f"must be [nx, ny], got {grid!r}")
    nx, ny = (_grid_count(grid[i], f"{gpath}[{i}]") for i in (0, 1))
    if nx * ny > MAX_BASIS:
        raise ConfigError(gpath, f"{nx} x {ny} = {nx * ny} basis functions: at most {MAX_BASIS}")
    return GaussianBasis.grid(region, nx, ny, sigma2)


def _gain(mapping: Mapping[str, Any], key: str, path: str, default: float) -> float:
    """A positive gain of at most GAIN_MAX."""
    return number(mapping, key, path, default, lo=0.0, hi=GAIN_MAX, strict_lo=True)


def _gamma(value: Any, m: int, path: str) -> FloatArray:
    """Gamma as a scalar (times I) or the m diagonal entries, all positive."""
    if isinstance(value, list | tuple):
        if len(value) != m:
            raise ConfigError(path, f"must have {m} entries (one per basis function)")
        out = np.array([_real(v, f"{path}[{i}]") for i, v in enumerate(value)])
    else:
        out = np.full(m, _real(value, path))
    if np.any(out <= 0):
        raise ConfigError(path, "must be positive")
    out.setflags(write=False)
    return out


def _real(value: Any, where: str) -> float:
    """An entry of Gamma: a number in (0, ADAPT_GAIN_MAX]."""
    return real(value, where, lo=0.0, hi=ADAPT_GAIN_MAX, strict_lo=True)


def _grid_count(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_GRID_AXIS:
        raise ConfigError(where, f"must be an integer in [1, {MAX_GRID_AXIS}], got {value!r}")
    return value


def _limit(mapping: Mapping[str, Any], key: str, path: str, default: float, hi: float) -> float:
    """A positive speed limit; ``null`` means unlimited (ideal unicycle of the paper's sim)."""
    if key in mapping and mapping[key] is None:
        return math.inf
    return number(mapping, key, path, default, lo=0.0, hi=hi, strict_lo=True)
