"""Noise in the simulator: the light's relative and absolute noise, the ``lab-noisy`` scenario and
what noise does to the estimator (a floor on c_a and on the prediction error)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from adacov.drivers.loopback import LoopbackBase, LoopbackLight
from adacov.runtime.config import ConfigError
from adacov.tools.sim.command import simulate
from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario


class Clock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize(("rel", "absolute"), [(0.05, 0.0), (0.0, 0.3), (0.1, 0.2)])
def test_light_noise_has_the_configured_spread(rel: float, absolute: float) -> None:
    clock = Clock()
    base = LoopbackBase(clock=clock, start_pose=(0.5, 0.5, 0.0))
    light = LoopbackLight(
        clock=clock,
        base=base,
        field=lambda x, y, t: 4.0,
        noise_std=absolute,
        noise_std_rel=rel,
        seed=7,
    )
    with base, light:
        lux = []
        for k in range(4000):
            clock.t = 0.1 * k
            lux.append(light.read().lux)
    expected = float(np.hypot(rel * 4.0, absolute))  # independent Gaussians add in variance
    assert np.mean(lux) == pytest.approx(4.0, abs=4 * expected / np.sqrt(4000))
    assert np.std(lux) == pytest.approx(expected, rel=0.05)


def test_lab_noisy_sets_sensor_and_odometry_noise() -> None:
    scen = load_scenario("lab-noisy")
    assert scen.noise_std > 0 and scen.noise_std_rel > 0
    assert scen.base["noise_v_m_s"] > 0 and scen.base["noise_omega_rad_s"] > 0
    assert scen.base["drift_rad_m"] > 0


def test_a_negative_relative_noise_names_its_key(tmp_path: Path) -> None:
    doc = yaml.safe_load((SCENARIO_DIR / "lab-noisy.yaml").read_text())
    doc["sensor"]["noise_std_rel"] = -0.1
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match="sensor.noise_std_rel"):
        load_scenario(str(path))


def test_noise_leaves_a_floor_the_clean_lab_does_not_have() -> None:
    _, clean = simulate(load_scenario("lab", duration_s=40.0), seed=0)
    _, noisy = simulate(load_scenario("lab-noisy", duration_s=40.0), seed=0)
    assert noisy["nan_count"] == 0
    # a settled estimate under noise keeps being pushed around: c_a and the prediction errors
    # stay orders of magnitude above the noise-free run's
    assert noisy["c_a_floor"] > 100 * clean["c_a_floor"]
    assert noisy["prediction_error_visited_floor"] > 10 * clean["prediction_error_visited_floor"]
    assert noisy["prediction_error_floor"] > 10 * clean["prediction_error_floor"]
