"""The true density phi(q, t) = K(q)^T a(t) of a scenario, piecewise constant in time (§III-C).

Used by the simulator (metrics against the truth) and by the loopback light sensor (what it reads).
Kinds: ``expanding_circle`` (the paper's section IV), ``peaks`` (``bimodal``) and
``light_sources`` (the lab experiment of section V).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from adacov.runtime.config import (
    MAX_COORD_M,
    ConfigError,
    check_keys,
    integer,
    join,
    number,
    points,
    real,
    string,
)
from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage_config import MAX_BASIS

Array = npt.NDArray[np.float64]
KINDS = ("expanding_circle", "peaks", "light_sources")
#: physical ranges: densities in sensor units per basis weight, times in seconds of a run
MAX_DENSITY = 1e6
MAX_SIGMA2 = 1e6  # m^2
MAX_RATE = 100.0  # c4 (1/s) and c5 (m/s) of r' = -c4 r + c5
MAX_RING_POINTS = 1000
MAX_SWITCHES = 1000
MAX_TIME_S = 1e6


class TrueDensity:
    """``a(t)`` held from the last switching time ``t_s <= t`` (the first value before it)."""

    def __init__(
        self, basis: GaussianBasis, switch_times: Sequence[float], values: Sequence[Array]
    ) -> None:
        if not switch_times or len(switch_times) != len(values):
            raise ValueError("need one parameter vector per switching time")
        if list(switch_times) != sorted(switch_times):
            raise ValueError("switching times must be increasing")
        self.basis = basis
        self.switch_times: list[float] = [float(t) for t in switch_times]
        self.values: list[Array] = [np.asarray(v, dtype=np.float64) for v in values]
        for v in self.values:
            if v.shape != (basis.m,):
                raise ValueError(f"parameter vector of length {v.shape} for m = {basis.m}")

    def index(self, t: float) -> int:
        """Which piece holds at time ``t``."""
        return max(bisect.bisect_right(self.switch_times, t) - 1, 0)

    def a(self, t: float) -> Array:
        return self.values[self.index(t)]

    def phi(self, x: float, y: float, t: float) -> float:
        return self.basis.phi((x, y), self.a(t))

    @classmethod
    def from_config(
        cls, mapping: Mapping[str, Any], basis: GaussianBasis, path: str = "truth"
    ) -> TrueDensity:
        kind = string(mapping, "kind", path, choices=KINDS)
        builder = {
            "expanding_circle": _expanding_circle,
            "peaks": _peaks,
            "light_sources": _light_sources,
        }[kind]
        times, values = builder(mapping, basis, path)
        return cls(basis, times, values)


def _gaussian_sum(means: Array, centres: Array, sigma2: float) -> Array:
    """sum_k exp(-|mu_j - b_k|^2 / (2 sigma2)) for every basis mean mu_j."""
    d2 = ((means[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
    return cast(Array, np.exp(-d2 / (2.0 * sigma2)).sum(axis=1))


def _times(mapping: Mapping[str, Any], path: str) -> list[float]:
    raw = mapping.get("switch_times", [0.0])
    where = join(path, "switch_times")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(where, "must be a non-empty list of seconds")
    if len(raw) > MAX_SWITCHES:
        raise ConfigError(where, f"at most {MAX_SWITCHES} switching times")
    times = [real(t, join(where, i), lo=0.0, hi=MAX_TIME_S) for i, t in enumerate(raw)]
    if times != sorted(set(times)):
        raise ConfigError(where, "must be strictly increasing")
    return times


def circle_radius(t: float, r0: float, c4: float, c5: float) -> float:
    """Solution of r' = -c4 r + c5 (section IV): r(t) = c5/c4 + (r0 - c5/c4) e^(-c4 t)."""
    return c5 / c4 + (r0 - c5 / c4) * math.exp(-c4 * t)


def _expanding_circle(
    mapping: Mapping[str, Any], basis: GaussianBasis, path: str
) -> tuple[list[float], list[Array]]:
    allowed = ("kind", "centre", "r0", "c4", "c5", "points", "sigma2", "height", "beta")
    check_keys(mapping, (*allowed, "switch_times"), path)
    centre = np.array(points([mapping.get("centre", [0.5, 0.5])], join(path, "centre"))[0])
    r0 = number(mapping, "r0", path, 0.1, lo=0.0, hi=MAX_COORD_M, strict_lo=True)
    c4 = number(mapping, "c4", path, 0.05, lo=0.0, hi=MAX_RATE, strict_lo=True)
    c5 = number(mapping, "c5", path, 0.02, lo=0.0, hi=MAX_RATE)
    n = integer(mapping, "points", path, 16, lo=1, hi=MAX_RING_POINTS)
    sigma2 = number(mapping, "sigma2", path, 0.05, lo=0.0, hi=MAX_SIGMA2, strict_lo=True)
    height = number(mapping, "height", path, 10.0, lo=0.0, hi=MAX_DENSITY)
    beta = number(mapping, "beta", path, 0.1, lo=0.0, hi=MAX_DENSITY)
    times = _times(mapping, path)
    angles = 2.0 * math.pi * np.arange(n) / n
    values = []
    for t in times:
        r = circle_radius(t, r0, c4, c5)
        ring = centre + r * np.column_stack((np.cos(angles), np.sin(angles)))
        values.append(beta + height / n * _gaussian_sum(basis.means, ring, sigma2))
    return times, values


def _peaks(
    mapping: Mapping[str, Any], basis: GaussianBasis, path: str
) -> tuple[list[float], list[Array]]:
    """a_j = value for the basis functions whose means are listed, beta elsewhere (static)."""
    check_keys(mapping, ("kind", "beta", "peaks", "tol_m"), path)
    beta = number(mapping, "beta", path, 0.1, lo=0.0, hi=MAX_DENSITY)
    tol = number(mapping, "tol_m", path, 1e-6, lo=0.0, hi=MAX_COORD_M, strict_lo=True)
    raw = mapping.get("peaks")
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_BASIS:
        raise ConfigError(join(path, "peaks"), "must be a non-empty list of {at: [x, y], value}")
    a = np.full(basis.m, beta)
    for i, item in enumerate(raw):
        where = join(join(path, "peaks"), i)
        if not isinstance(item, Mapping):
            raise ConfigError(where, "must be a mapping {at: [x, y], value: number}")
        check_keys(item, ("at", "value"), where)
        at = np.array(points([item.get("at")], join(where, "at"))[0])
        dist = np.linalg.norm(basis.means - at, axis=1)
        j = int(np.argmin(dist))
        if dist[j] > tol:
            raise ConfigError(join(where, "at"), f"no basis mean within {tol} m of {at.tolist()}")
        a[j] = number(item, "value", where, lo=0.0, hi=MAX_DENSITY)
    return [0.0], [a]


def _light_sources(
    mapping: Mapping[str, Any], basis: GaussianBasis, path: str
) -> tuple[list[float], list[Array]]:
    """a_j = beta + height exp(-|mu_j - s|^2 / (2 sigma2)); the source s moves at given times."""
    check_keys(mapping, ("kind", "beta", "height", "sigma2", "sources"), path)
    beta = number(mapping, "beta", path, 0.1, lo=0.0, hi=MAX_DENSITY)
    height = number(mapping, "height", path, 10.0, lo=0.0, hi=MAX_DENSITY)
    sigma2 = number(mapping, "sigma2", path, 0.7, lo=0.0, hi=MAX_SIGMA2, strict_lo=True)
    raw = mapping.get("sources")
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_SWITCHES:
        raise ConfigError(
            join(path, "sources"), f"must be a list of 1 to {MAX_SWITCHES} {{at: t, source}}"
        )
    times: list[float] = []
    values: list[Array] = []
    for i, item in enumerate(raw):
        where = join(join(path, "sources"), i)
        if not isinstance(item, Mapping):
            raise ConfigError(where, "must be a mapping {at: seconds, source: [x, y]}")
        check_keys(item, ("at", "source"), where)
        t = number(item, "at", where, lo=0.0, hi=MAX_TIME_S)
        if times and t <= times[-1]:
            raise ConfigError(join(where, "at"), "switching times must be strictly increasing")
        src = np.array([points([item.get("source")], join(where, "source"))[0]])
        times.append(t)
        values.append(beta + height * _gaussian_sum(basis.means, src, sigma2))
    return times, values
