"""The synchronous simulator engine: reproducible, the same run in one process and two, the
per-robot core's step for every robot, and a clear error where it cannot model the scenario."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from adacov.runtime.coverage.tick import Peer, TickInput, coverage_tick
from adacov.tools.cli import main
from adacov.tools.sim.command import simulate
from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario
from adacov.tools.sim.sync_split import lead_share
from adacov.tools.sim.synchronous import SyncFleet


def test_shares_cover_the_fleet_once() -> None:
    for n in (2, 3, 8, 20, 101, 500):
        lead, rest = lead_share(n)
        assert sorted(lead + rest) == list(range(n)) and lead and rest
        assert len(lead) <= len(rest)  # the recording process steps fewer robots


def test_same_seed_same_run_in_one_process_and_in_two() -> None:
    scen = load_scenario("paper", robots=9, duration_s=3.0)
    one, s_one = simulate(scen, seed=4, workers=1, engine="synchronous")
    again, _ = simulate(scen, seed=4, workers=1, engine="synchronous")
    two, s_two = simulate(scen, seed=4, workers=2, engine="synchronous")
    assert s_one["workers"] == 1 and s_two["workers"] == 2 and s_two["engine"] == "synchronous"
    for name in ("positions", "headings", "a_hat", "rho", "theta", "centroids", "H"):
        ref = getattr(one, name)
        assert np.array_equal(ref, getattr(again, name), equal_nan=True), name
        assert np.array_equal(ref, getattr(two, name), equal_nan=True), name
    assert s_one["final_positions"] == s_two["final_positions"]
    other, _ = simulate(scen, seed=5, workers=1, engine="synchronous")
    assert not np.array_equal(other.positions, one.positions)


def test_every_robot_steps_as_coverage_tick_on_the_states_of_the_last_step() -> None:
    """Step k of the engine, robot by robot: coverage_tick with each other robot as a peer at
    its position of step k and its estimate of step k - 1 (docs/algorithm.md, Simulator)."""
    scen = load_scenario("paper", robots=12, duration_s=1.0)
    fleet = SyncFleet(scen, seed=2)
    for k in range(7):
        fleet.step(k)
    before = fleet.estimate
    parked, theta = fleet.parked.copy(), fleet.theta_prev.copy()
    poses, phi = fleet.sense(7)
    tick = fleet.act(poses, phi)
    for i in range(12):
        peers = {str(j): Peer(poses[j, :2].copy(), before.a_hat[j]) for j in range(12) if j != i}
        inp = TickInput(*poses[i], float(phi[i]), peers, bool(parked[i]),
                        None if math.isnan(theta[i]) else float(theta[i]))  # fmt: skip
        ref = coverage_tick(scen.params, before.robot(i), inp)
        np.testing.assert_allclose(tick.estimate.a_hat[i], ref.state.a_hat, rtol=1e-9, atol=1e-9)
        assert tick.steering[i].u == pytest.approx(ref.steering.u, abs=1e-10)
        assert tick.steering[i].omega == pytest.approx(ref.steering.omega, abs=1e-9)
    fleet.close()


def test_the_synchronous_engine_refuses_a_bus_with_latency(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    data = yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text())
    data["bus"] = {"latency_s": 0.1, "loss": 0.0}
    path = tmp_path / "late.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SystemExit) as err:
        main(["sim", str(path), "--engine", "synchronous", "--out", str(tmp_path / "o")])
    assert err.value.code == 2
    assert "config error: bus.latency_s" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    # without --engine such a scenario runs on the sequential engine, which models the bus
    _, summary = simulate(load_scenario(str(path), robots=3, duration_s=0.5), seed=0)
    assert summary["engine"] == "sequential"
