"""V of (17) in parts and Theorem 2's error over visited points, against direct computation and
the theory: H/2 + sum 1/2 a_tilde^T Gamma^-1 a_tilde does not rise within a switching interval."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from adacov.runtime.coverage import lyapunov
from adacov.runtime.coverage.basis import GaussianBasis
from adacov.tools.sim.command import simulate
from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario


def test_parts_match_the_formulas_of_17() -> None:
    a = np.array([1.0, 2.0, 3.0])
    a_hats = np.array([[1.0, 2.0, 3.0], [2.0, 2.0, 1.0]])
    Gamma = np.array([1.0, 0.5, 4.0])
    # robot 1: a_tilde = (1, 0, -2): 1/2 (1/1 + 0 + 4/4) = 1
    assert lyapunov.estimation_part(a_hats, a, Gamma) == pytest.approx([0.0, 1.0])
    assert lyapunov.parameter_error(a_hats, a) == pytest.approx([0.0, np.sqrt(5.0)])
    assert lyapunov.steering_part([0.3, -1.0], [2.0, 0.5], 2.0) == pytest.approx(
        [0.5 * (0.09 + 8.0), 0.5 * (1.0 + 0.5)]
    )


@pytest.mark.parametrize("batch", [32, 3])
def test_visited_error_is_the_rms_over_the_points_since_the_reset(batch: int) -> None:
    rng = np.random.default_rng(3)
    basis = GaussianBasis(rng.uniform(0, 1, (5, 2)), 0.1)
    a = rng.uniform(0.5, 2.0, 5)
    a_hat = a + rng.normal(0, 0.3, (2, 5))
    path = rng.uniform(0, 1, (11, 2, 2))  # 11 samples of 2 robots
    v = lyapunov.VisitedError(2, 5, batch=batch)
    for k in range(4):  # before a switch (and, with batch 3, one flush of the buffer)
        v.add(basis.K_many(path[k]), basis.K_many(path[k]) @ a)
    v.reset()  # a switch: the samples so far no longer count
    for k in range(4, 11):
        v.add(basis.K_many(path[k]), basis.K_many(path[k]) @ a, [True, k % 2 == 0])
        for i, ks in ((0, range(4, k + 1)), (1, range(4, k + 1, 2))):
            rel = [basis.K(path[j, i]) @ (a_hat[i] - a) / basis.phi(path[j, i], a) for j in ks]
            want = np.sqrt(np.mean(np.square(rel)))
            assert v.value(a_hat, a)[i] == pytest.approx(want, rel=1e-9)


def _run(tmp_path: Path, delta: float, duration_s: float):  # type: ignore[no-untyped-def]
    doc = copy.deepcopy(yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text()))
    doc["coverage"]["limits"] = {"v_m_s": None, "omega_rad_s": None}  # the unsaturated law
    # trim_f = 0: the proof's consensus sum, zeta a_tilde^T L a_tilde with L a symmetric
    # Laplacian; the W-MSR trimming keeps j at i but may drop i at j, and V need not decrease
    doc["coverage"]["estimator"].update(delta=delta, f_term=True, trim_f=0)
    doc["record"] = {"H_every_ticks": 1, "lloyd_starts": 0}
    path = tmp_path / f"paper-delta{delta}.yaml"
    path.write_text(yaml.safe_dump(doc))
    trace, _ = simulate(load_scenario(str(path), robots=6, duration_s=duration_s), seed=0)
    HE = trace.V_H + np.nansum(trace.V_est, axis=1)
    return trace.t, HE


def test_H_and_estimation_part_do_not_rise_within_a_switching_interval(tmp_path: Path) -> None:
    # delta = 10 forgets the old density within ~0.3 s: the proof's lambda = Lambda a holds
    t, HE = _run(tmp_path, delta=10.0, duration_s=45.0)
    rise = np.diff(HE) / HE[:-1]
    at_switch = np.isin(np.round(t[1:], 6), [20.0, 40.0])  # a(t) itself jumps there
    assert np.all(rise[~at_switch] <= 1e-9)
    assert np.any(rise[at_switch] > 0)  # the switch moves the target: V jumps up
    assert HE[t < 20.0][-1] < 0.05 * HE[0]  # and it did fall


def test_with_memory_it_rises_only_just_after_a_switch(tmp_path: Path) -> None:
    # delta = 1: Lambda, lambda still hold the previous density for a few 1/delta after t_s,
    # lambda != Lambda a, and the xi term can push a_hat away from the new truth for a while
    t, HE = _run(tmp_path, delta=1.0, duration_s=45.0)
    rising = t[1:][np.diff(HE) > 1e-9 * HE[:-1]]
    since = np.min(np.abs(rising[:, None] - np.array([20.0, 40.0])[None, :]), axis=1)
    assert rising.size > 0 and np.all(rising >= 20.0) and np.all(since < 4.0)
