"""parse_coverage: defaults, key-path errors, consensus warning, fingerprint."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
import yaml

from adacov.runtime.config import ConfigError
from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage_config import parse_coverage

BRIEF_YAML = """
coverage:
  region: [[0, 0], [1, 0], [1, 1], [0, 1]]
  basis: {grid: [8, 8], sigma2: 0.05}
  steering: {gamma: 3.0, k: 1.0, h: 1.0, rho_min: null}
  estimator: {Gamma: 1.0, xi: 1000.0, zeta: 1.0, delta: 1.0, beta: 0.1, f_term: true,
              projection: active_set}
  dt: 0.1
  limits: {v_m_s: 0.4, omega_rad_s: 1.5}
"""


def load(cfg: dict, **kw: object) -> CoverageParams:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning unless a test asks for one
        return parse_coverage(cfg, **kw)  # type: ignore[arg-type]


def brief() -> dict:
    return yaml.safe_load(BRIEF_YAML)["coverage"]


def test_brief_config_gives_the_paper_gains() -> None:
    p = load(brief())
    assert (p.gamma, p.k, p.h, p.xi, p.zeta, p.delta, p.beta, p.dt) == (
        3.0,
        1.0,
        1.0,
        1000.0,
        1.0,
        1.0,
        0.1,
        0.1,
    )
    assert p.basis.m == 64 and p.basis.sigma2 == 0.05
    assert np.all(p.Gamma == 1.0) and p.Gamma.shape == (64,)
    # rho_min: null -> cell-relative radius 2e-4 sqrt(|V_i|) with a floor of 1e-5 sqrt(|Q|)
    assert p.rho_min == pytest.approx(1e-5) and p.rho_min_cell == pytest.approx(2e-4)
    assert p.parking_radius(0.25) == pytest.approx(1e-4)  # a quarter of the square: 2e-4 * 0.5
    assert p.parking_radius(1e-8) == pytest.approx(1e-5)  # a sliver cell: the floor
    assert p.f_term is True and p.projection == "active_set"
    assert (p.v_max_m_s, p.omega_max_rad_s) == (0.4, 1.5)


def test_minimal_config_uses_defaults_and_lab_rho_min() -> None:
    p = load(
        {
            "region": [[0, 0], [4.7, 0], [4.7, 6.6], [0, 6.6]],
            "basis": {"grid": [8, 8], "sigma2": 0.7},
        }
    )
    assert p.rho_min == pytest.approx(1e-5 * math.sqrt(4.7 * 6.6))  # the floor, 56 um in the lab
    assert p.parking_radius(4.7 * 6.6 / 4) == pytest.approx(2e-4 * math.sqrt(4.7 * 6.6 / 4))
    assert p.xi == 1000.0 and p.projection == "active_set"
    assert np.allclose(p.basis.means[0], (4.7 / 16, 6.6 / 16))


def test_explicit_means_gamma_list_and_unlimited_speeds() -> None:
    cfg = brief()
    cfg["basis"] = {"means": [[0.2, 0.2], [0.8, 0.5], [0.3, 0.9]], "sigma2": 0.1}
    cfg["estimator"]["Gamma"] = [1.0, 0.25, 0.5]
    cfg["limits"] = {"v_m_s": None, "omega_rad_s": None}
    cfg["steering"]["rho_min"] = 0.01
    p = load(cfg)
    assert p.basis.m == 3 and list(p.Gamma) == [1.0, 0.25, 0.5]
    assert p.v_max_m_s == math.inf and p.omega_max_rad_s == math.inf
    assert p.rho_min == 0.01 and p.rho_min_cell == 0.0  # a set radius is fixed
    assert p.parking_radius(0.5) == 0.01
    cfg["steering"]["rho_min_cell"] = 0.05  # both set: the cell fraction with rho_min as floor
    p = load(cfg)
    assert p.parking_radius(0.25) == pytest.approx(0.025) and p.parking_radius(1e-4) == 0.01


@pytest.mark.parametrize(
    ("edit", "path", "words"),
    [
        (lambda c: c["estimator"].update(xii=3), "coverage.estimator.xii", "did you mean 'xi'"),
        (lambda c: c.update(regoin=1), "coverage.regoin", "did you mean 'region'"),
        (lambda c: c.pop("region"), "coverage.region", "missing"),
        (
            lambda c: c.update(region=[[0, 0], [0, 1], [1, 1], [1, 0]]),
            "coverage.region",
            "clockwise",
        ),
        (
            lambda c: c.update(region=[[0, 0], [1, 0], [0.2, 0.2], [0, 1]]),
            "coverage.region",
            "convex",
        ),
        (
            lambda c: c["estimator"].update(projection="clamp"),
            "coverage.estimator.projection",
            "one of",
        ),
        (lambda c: c["estimator"].update(Gamma=[1, 2]), "coverage.estimator.Gamma", "64 entries"),
        (lambda c: c["estimator"].update(Gamma=0), "coverage.estimator.Gamma", "> 0"),
        (lambda c: c["estimator"].update(beta=0), "coverage.estimator.beta", "> 0"),
        (
            lambda c: c["estimator"].update(f_term="yes"),
            "coverage.estimator.f_term",
            "true or false",
        ),
        (lambda c: c["basis"].update(sigma2=-1), "coverage.basis.sigma2", ">= 1e-06"),
        (lambda c: c["basis"].update(means=[[0, 0]]), "coverage.basis", "exactly one"),
        (lambda c: c["basis"].update(grid=[8]), "coverage.basis.grid", "[nx, ny]"),
        (lambda c: c["basis"].update(grid=[8, 0]), "coverage.basis.grid[1]", "[1, 64]"),
        (lambda c: c["steering"].update(gamma="3"), "coverage.steering.gamma", "number"),
        (lambda c: c["steering"].update(rho_min=-1), "coverage.steering.rho_min", "> 0"),
        (lambda c: c.update(dt=0), "coverage.dt", ">= 0.001"),
        # the mutated configs that passed: every number has a physical range
        (lambda c: c["basis"].update(sigma2=1e-300), "coverage.basis.sigma2", ">= 1e-06"),
        (lambda c: c["basis"].update(sigma2=1e300), "coverage.basis.sigma2", "<= 100"),
        (lambda c: c["basis"].update(grid=[100000, 100000]), "coverage.basis.grid[0]", "[1, 64]"),
        (lambda c: c["basis"].update(grid=[64, 64]), "coverage.basis.grid", "at most 1024"),
        (lambda c: c["estimator"].update(beta=1e308), "coverage.estimator.beta", "<= 1000"),
        (lambda c: c["estimator"].update(Gamma=[1e9] * 64), "coverage.estimator.Gamma[0]", "<="),
        (lambda c: c["limits"].update(v_m_s=1e9), "coverage.limits.v_m_s", "<= 10"),
        (lambda c: c["limits"].update(omega_rad_s=1e9), "coverage.limits.omega_rad_s", "<= 50"),
        (lambda c: c["steering"].update(rho_min=1e9), "coverage.steering.rho_min", "<= 0.1"),
        (lambda c: c["steering"].update(gamma=10**400), "coverage.steering.gamma", "finite"),
        (lambda c: c.update(dt=60), "coverage.dt", "<= 1"),
        (lambda c: c.update(region=[[0, 0], [1e9, 0], [0, 1]]), "coverage.region[1]", "+-10000 m"),
        (
            lambda c: c["steering"].update(rho_min_cell=0.9),
            "coverage.steering.rho_min_cell",
            "<= 0.5",
        ),
        (
            lambda c: c["steering"].update(rho_min_cell=-0.1),
            "coverage.steering.rho_min_cell",
            ">= 0",
        ),
        (lambda c: c["limits"].update(v_ms=1), "coverage.limits.v_ms", "did you mean 'v_m_s'"),
        (lambda c: c.update(basis=None), "coverage.basis", "missing"),
    ],
)
def test_bad_config_names_the_key(edit, path: str, words: str) -> None:
    cfg = brief()
    edit(cfg)
    with pytest.raises(ConfigError) as exc:
        load(cfg)
    assert str(exc.value).startswith(path + ":"), str(exc.value)
    assert words in str(exc.value)


def test_consensus_gain_warning_at_load() -> None:
    with pytest.warns(RuntimeWarning, match=r"coverage\.estimator\.zeta"):
        parse_coverage(brief(), n_robots=20)  # lambda_max bound 2*19: 3.8 >= 2
    load(brief(), n_robots=6)  # 2 * 5 * 0.1 = 1.0: quiet
    cfg = brief()
    cfg["estimator"]["zeta"] = 2.0
    with pytest.warns(RuntimeWarning, match="consensus"):
        parse_coverage(cfg)  # default degree 8: 2 * 2 * 0.1 * 8 = 3.2


def test_fingerprint() -> None:
    p = load(brief())
    fp = p.fingerprint()
    assert len(fp) == 16 and int(fp, 16) >= 0
    assert load(brief()).fingerprint() == fp  # deterministic across loads
    assert dataclasses.replace(p, v_max_m_s=0.7).fingerprint() == fp  # limits are per robot
    for change in ({"xi": 999.0}, {"dt": 0.05}, {"projection": "clip"}, {"rho_min": 0.002}):
        assert dataclasses.replace(p, **change).fingerprint() != fp  # type: ignore[arg-type]
    cfg = brief()
    cfg["basis"]["sigma2"] = 0.06
    assert load(cfg).fingerprint() != fp
    cfg = brief()
    cfg["region"] = [[0, 0], [2, 0], [2, 1], [0, 1]]
    assert load(cfg).fingerprint() != fp
