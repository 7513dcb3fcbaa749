"""True densities of the scenarios against docs/algorithm.md (Scenarios), computed independently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adacov.runtime.config import ConfigError
from adacov.runtime.coverage.basis import GaussianBasis
from adacov.runtime.coverage_config import parse_region
from adacov.runtime.truth import TrueDensity, circle_radius


@pytest.fixture
def unit_basis() -> GaussianBasis:
    return GaussianBasis.grid(parse_region([[0, 0], [1, 0], [1, 1], [0, 1]]), 8, 8, 0.05)


def test_radius_solves_the_ode() -> None:
    for t in (0.0, 20.0, 150.0):
        assert circle_radius(t, 0.1, 0.05, 0.02) == pytest.approx(0.4 - 0.3 * math.exp(-0.05 * t))
    h = 1e-5  # r' = -c4 r + c5
    d = (circle_radius(10 + h, 0.1, 0.05, 0.02) - circle_radius(10 - h, 0.1, 0.05, 0.02)) / (2 * h)
    assert d == pytest.approx(-0.05 * circle_radius(10, 0.1, 0.05, 0.02) + 0.02, rel=1e-6)


def test_expanding_circle_is_piecewise_constant(unit_basis: GaussianBasis) -> None:
    cfg = {"kind": "expanding_circle", "switch_times": [0, 20, 40, 100]}
    truth = TrueDensity.from_config(cfg, unit_basis)
    assert truth.switch_times == [0.0, 20.0, 40.0, 100.0]
    assert np.array_equal(truth.a(19.99), truth.a(0.0))
    assert not np.array_equal(truth.a(20.0), truth.a(19.99))
    assert np.array_equal(truth.a(150.0), truth.a(100.0))
    # a_j of one basis function by hand, at t_s = 100 s
    r = 0.4 - 0.3 * math.exp(-5.0)
    mu = unit_basis.means[0]
    s = sum(
        math.exp(
            -(
                (mu[0] - 0.5 - r * math.cos(2 * math.pi * k / 16)) ** 2
                + (mu[1] - 0.5 - r * math.sin(2 * math.pi * k / 16)) ** 2
            )
            / 0.1
        )
        for k in range(16)
    )
    assert truth.a(120.0)[0] == pytest.approx(0.1 + 10 / 16 * s)
    assert truth.a(150).min() > 1.2 and truth.a(150).max() < 2.7  # docs/algorithm.md: about 1.2-2.6
    q = (0.3, 0.7)
    assert truth.phi(*q, 150.0) == pytest.approx(float(unit_basis.K(np.array(q)) @ truth.a(150)))


def test_peaks(unit_basis: GaussianBasis) -> None:
    cfg = {
        "kind": "peaks",
        "beta": 0.1,
        "peaks": [{"at": [0.1875, 0.1875], "value": 100}, {"at": [0.8125, 0.8125], "value": 100}],
    }
    a = TrueDensity.from_config(cfg, unit_basis).a(60.0)
    assert sorted(np.flatnonzero(a == 100.0).tolist()) == [1 * 8 + 1, 6 * 8 + 6]
    assert np.count_nonzero(a == 0.1) == 62


def test_light_sources_switch() -> None:
    region = parse_region([[0, 0], [4.7, 0], [4.7, 6.6], [0, 6.6]])
    basis = GaussianBasis.grid(region, 8, 8, 0.7)
    cfg = {
        "kind": "light_sources",
        "beta": 0.1,
        "height": 10.0,
        "sigma2": 0.7,
        "sources": [{"at": 0, "source": [1.2, 1.6]}, {"at": 108, "source": [3.5, 5.0]}],
    }
    truth = TrueDensity.from_config(cfg, basis)
    assert truth.switch_times == [0.0, 108.0]
    j = int(np.argmin(np.linalg.norm(basis.means - [1.2, 1.6], axis=1)))
    d2 = float(np.sum((basis.means[j] - [1.2, 1.6]) ** 2))
    assert truth.a(50)[j] == pytest.approx(0.1 + 10 * math.exp(-d2 / 1.4))
    assert truth.phi(1.2, 1.6, 50) > truth.phi(1.2, 1.6, 150)
    assert truth.phi(3.5, 5.0, 150) > truth.phi(3.5, 5.0, 50)


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        ({"kind": "circle"}, "truth.kind"),
        ({"kind": "expanding_circle", "radius": 1}, "truth.radius"),
        ({"kind": "expanding_circle", "switch_times": [0, 40, 20]}, "truth.switch_times"),
        ({"kind": "peaks", "peaks": [{"at": [0.5, 0.5], "value": 1}]}, "truth.peaks[0].at"),
        ({"kind": "peaks", "peaks": []}, "truth.peaks"),
        ({"kind": "light_sources", "sources": [{"at": 0, "source": [1]}]}, "truth.sources[0]"),
    ],
)
def test_bad_config_names_the_key(unit_basis: GaussianBasis, cfg: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        TrueDensity.from_config(cfg, unit_basis)
    assert str(err.value).startswith(key)
