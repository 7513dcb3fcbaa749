"""``adacov sim``: a short ``paper`` run converges; outputs; bad scenarios exit 2 naming the key."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from adacov.runtime.coverage import metrics
from adacov.runtime.messages import StateMsg
from adacov.tools.cli import main
from adacov.tools.sim.command import simulate
from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario
from adacov.tools.sim.trace import RunTrace

SUMMARY_FIELDS = {
    "scenario", "seed", "robots", "duration_s", "wall_s", "ticks", "final_positions",
    "final_headings", "rho_bar_final", "c_a_final", "c_a_peak", "prediction_error_final",
    "H_final", "H_lloyd", "rho_bar_peak_after_switch", "settle_times_s", "nan_count", "H_best",
    "V_final", "V_H_final", "V_est_final", "V_steer_final", "a_err_final", "theta_abs_max_final",
    "prediction_error_visited_final", "park_switches_per_robot",
}  # fmt: skip


@pytest.fixture(scope="module")
def short_run() -> tuple[RunTrace, dict]:
    scen = load_scenario("paper", robots=6, duration_s=20.0)
    return simulate(scen, seed=0)


@pytest.mark.parametrize("engine", ["synchronous", "sequential"])
def test_short_paper_run_converges(engine: str, tmp_path: Path) -> None:
    # one switching interval of 35 s: the synchronous engine (every consensus term on the last
    # step's estimates) parks the fleet at 26 s, the sequential one at 19 s (docs/algorithm.md)
    def one_interval(d: dict) -> None:
        d["truth"]["switch_times"] = [0]

    scen = load_scenario(str(_edited(tmp_path, one_interval)), robots=6, duration_s=35.0)
    trace, summary = simulate(scen, seed=0, engine=engine)
    assert summary["engine"] == engine
    assert summary["nan_count"] == 0 and summary["ticks"] == 350 and summary["robots"] == 6
    # rho_bar (26) falls from its start to the parking band of Remark 2 (below 2 rho_min)
    assert trace.rho_bar[0] > 0.02
    assert summary["rho_bar_final"] < 2 * summary["rho_min_final_mean"]
    assert summary["settle_times_s"][0] is not None
    # the coverage cost H (1) is Lyapunov-like: it falls overall and never rises by more than 1 %
    H = trace.H[np.isfinite(trace.H)]
    assert len(H) >= 20 and H[-1] < 0.6 * H[0]
    assert np.all(np.diff(H) <= 0.01 * H[:-1])
    # close to a centroidal Voronoi configuration of the true density
    assert summary["H_final"] / summary["H_lloyd"] < 1.01
    assert summary["prediction_error_final"] < 1e-3
    assert summary["c_a_final"] < 1e-3 * summary["c_a_peak"]
    # the paper's quantities: V of (17) fell, Theorem 2's error over the visited points is small
    assert summary["V_HE_max_rise_rel"] <= 0.0  # H/2 + sum 1/2 |a_tilde|^2, first interval
    # V keeps 1/2 |a_tilde|^2 along the directions no robot excited (Theorem 2 drives only
    # K(p)^T a_tilde to 0): 0.2 % of V(0) left in the sequential run, 1.0 % in the synchronous
    # one, whose robots start from complete cells and travel less
    assert summary["V_final"] < 0.02 * (trace.V[0] if trace.V is not None else 0.0)
    assert summary["prediction_error_visited_final"] < 1e-2
    assert summary["H_best"] <= summary["H_lloyd"] and summary["H_best_ratio"] < 1.01
    assert max(summary["park_switches_per_robot"]) <= 10  # no chattering


def test_lab_respects_the_p3at_limits() -> None:
    trace, summary = simulate(load_scenario("lab", duration_s=12.0), seed=0)
    assert summary["nan_count"] == 0 and summary["robots"] == 4
    speed = np.hypot(*np.diff(trace.positions, axis=0).transpose(2, 0, 1)) / 0.1
    assert speed.max() <= 0.4 + 1e-9  # base.v_max_m_s of lab.yaml
    assert speed.max() > 0.3  # and the robots did use it: the source is metres away
    assert trace.rho_bar[-1] < 0.5 * trace.rho_bar[0]


def test_latency_and_loss_still_converge(tmp_path: Path) -> None:
    def lossy(d: dict) -> None:
        d["bus"] = {"latency_s": 0.15, "loss": 0.3}
        # the parking radius this 20 s check was written for: at the default 2e-4 sqrt(|V_i|)
        # the fleet, on stale states, is still creeping at 20 s (rho_bar 0.8 mm > 2 rho_min)
        d["coverage"]["steering"]["rho_min_cell"] = 2.0e-3

    scen = load_scenario(str(_edited(tmp_path, lossy)), robots=6, duration_s=20.0)
    trace, summary = simulate(scen, seed=0)
    assert summary["nan_count"] == 0 and summary["rejected"] == {}
    assert summary["rho_bar_final"] < 2 * summary["rho_min_final_mean"]
    assert summary["H_final"] / summary["H_lloyd"] < 1.02


def test_summary_matches_the_trace(short_run) -> None:  # type: ignore[no-untyped-def]
    trace, summary = short_run
    assert set(summary) >= SUMMARY_FIELDS
    np.testing.assert_allclose(summary["final_positions"], trace.positions[-1])
    scen = load_scenario("paper", robots=6, duration_s=20.0)
    a = scen.truth.a(float(trace.t[-1]))  # the last tick is at 19.9 s
    p = scen.params
    H = metrics.coverage_cost(p.region, trace.positions[-1], p.basis, a)
    assert summary["H_final"] == pytest.approx(H)
    assert summary["H_lloyd"] <= summary["H_final"] * (1 + 1e-9)
    assert summary["c_a_peak"] == pytest.approx(float(trace.c_a.max()))


def test_trace_round_trip_and_from_states(short_run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    trace, _ = short_run
    trace.save(tmp_path)
    back = RunTrace.load(tmp_path)
    np.testing.assert_array_equal(back.positions, trace.positions)
    np.testing.assert_array_equal(back.a_hat, trace.a_hat.astype(np.float32))
    assert back.robot_ids == trace.robot_ids and back.switch_times == trace.switch_times
    assert back.meta["scenario"] == "paper" and back.true_a is not None
    # rebuild from "received" states: the held values must equal the recorded ones
    states = []
    for k in range(0, len(trace.t), 5):
        for j, rid in enumerate(trace.robot_ids):
            x, y = trace.positions[k, j]
            msg = StateMsg(
                robot=rid, seq=k + 1, stamp_s=0.0, pose=(x, y, trace.headings[k, j]),
                velocity=(0.0, 0.0), a_hat=tuple(trace.a_hat[k, j].astype(float)),
                centroid=tuple(trace.centroids[k, j]), rho=trace.rho[k, j],
                alpha=trace.alpha[k, j], theta=trace.theta[k, j], mode="running",
            )  # fmt: skip
            states.append((100.0 + trace.t[k], msg))
    rebuilt = RunTrace.from_states(
        states, region=trace.region, means=trace.means, sigma2=trace.sigma2,
        switch_times=trace.switch_times, true_a=trace.true_a, period_s=0.5,
    )  # fmt: skip
    assert rebuilt.robot_ids == trace.robot_ids
    np.testing.assert_allclose(rebuilt.positions[-1], trace.positions[195])  # t = 19.5 s
    np.testing.assert_allclose(rebuilt.rho_bar[2], trace.rho_bar[10])
    assert rebuilt.c_a[2] == pytest.approx(trace.c_a[10], rel=1e-5)
    np.testing.assert_allclose(rebuilt.pred_error[2], trace.pred_error[10], rtol=1e-3, atol=1e-9)


def test_cli_writes_summary_trace_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = main(["sim", "paper", "--seed", "3", "--out", str(out), "--robots", "4",
                 "--duration", "3"])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= SUMMARY_FIELDS
    assert summary["seed"] == 3 and summary["robots"] == 4 and summary["duration_s"] == 3.0
    assert len(summary["final_positions"]) == 4
    for name in ("trace.npz", "trace_meta.json", "fig3.png", "cost.png", "map.png"):
        assert (out / name).stat().st_size > 0
    assert RunTrace.load(out).positions.shape == (30, 4, 2)


def test_scenario_given_as_a_path(tmp_path: Path) -> None:
    path = str(SCENARIO_DIR / "bimodal.yaml")
    args = ["sim", path, "--out", str(tmp_path), "--robots", "3", "--duration", "1", "--no-plots"]
    assert main(args) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scenario"] == "bimodal" and summary["ticks"] == 10
    assert not (tmp_path / "map.png").exists()


def test_seed_sets_the_start(tmp_path: Path) -> None:
    scen = load_scenario("paper")
    a, b, c = scen.start_poses(0), scen.start_poses(0), scen.start_poses(1)
    assert a == b and a != c and len(a) == 20
    xy = np.array(a)[:, :2]
    assert xy.min() >= 0.05 and xy.max() <= 0.95
    lab = load_scenario("lab")
    assert lab.start_poses(5) == [
        (0.6, 0.6, 0.0),
        (1.6, 0.6, 0.0),
        (0.6, 1.6, 0.0),
        (1.6, 1.6, 0.0),
    ]
    assert len(load_scenario("bimodal", robots=7).start_poses(0)) == 7


def _edited(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    data = yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text())
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d["coverage"]["steering"].update(gama=3.0), "coverage.steering.gama"),
        (lambda d: d.update(duratoin_s=3), "duratoin_s"),
        (lambda d: d.pop("truth"), "truth"),
        (lambda d: d["truth"].update(kind="spiral"), "truth.kind"),
        (lambda d: d["robots"].update(count=0), "robots.count"),
        (lambda d: d["base"].update(v_max=1.0), "base.v_max"),
        (lambda d: d["base"].update(seed=1), "base.seed"),
        (lambda d: d["bus"].update(loss=2.0), "bus.loss"),
        (lambda d: d.update(duration_s=-1), "duration_s"),
        (
            lambda d: d.update(robots={"poses": [[1, 1, 0], [1.7, 1, 0]], "radius_m": 0.41}),
            "robots.poses[1]: starts 0.70 m from robots.poses[0]",
        ),
        (lambda d: d.update(robots={"poses": [[1, 1, 0]], "radius_m": -1}), "robots.radius_m"),
    ],
)
def test_bad_scenario_exits_2_naming_the_key(tmp_path: Path, capsys, edit, key: str) -> None:  # type: ignore[no-untyped-def]
    path = _edited(tmp_path, edit)
    with pytest.raises(SystemExit) as err:
        main(["sim", str(path), "--out", str(tmp_path / "o")])
    assert err.value.code == 2
    assert f"config error: {key}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_unknown_scenario_name_exits_2(capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit) as err:
        main(["sim", "no-such-scenario", "--no-plots"])
    assert err.value.code == 2
    assert "no-such-scenario.yaml" in capsys.readouterr().err


def test_sequential_split_over_two_processes_is_deterministic_and_converges() -> None:
    from adacov.tools.sim.split import shares

    for n in (2, 3, 8, 20, 101):
        lead, rest = shares(n)
        assert sorted(lead + rest) == list(range(n)) and lead and rest
        assert len(lead) <= len(rest)  # the recording process ticks fewer robots
    scen = load_scenario("paper", robots=8, duration_s=8.0)
    trace, split = simulate(scen, seed=3, workers=2, engine="sequential")
    _, again = simulate(scen, seed=3, workers=2, engine="sequential")
    _, single = simulate(scen, seed=3, workers=1, engine="sequential")
    assert split["workers"] == 2 and single["workers"] == 1
    assert split["engine"] == single["engine"] == "sequential"
    assert split["final_positions"] == again["final_positions"]  # lock-step: reproducible
    assert split["c_a_final"] == again["c_a_final"]
    # every robot's state reached every other one intact across the process boundary
    assert split["rejected"] == {} and split["nan_count"] == 0
    assert trace.robot_ids == [f"r{i:02d}" for i in range(8)]
    for summary in (split, single):  # the same fleet converges either way
        assert summary["rho_bar_final"] < 0.1 * trace.rho_bar[0]
        assert summary["H_final"] / summary["H_lloyd"] < 1.05


@pytest.mark.parametrize("engine", ["synchronous", "sequential"])
def test_a_failing_split_run_raises_and_leaves_no_worker(engine: str) -> None:
    import multiprocessing

    def fail(k: int, total: int) -> None:
        if k >= 20:
            raise KeyboardInterrupt  # as a Ctrl-C in the middle of the run

    scen = load_scenario("paper", robots=8, duration_s=5.0)
    with pytest.raises(KeyboardInterrupt):
        simulate(scen, seed=0, workers=2, progress=fail, engine=engine)
    assert multiprocessing.active_children() == []


def test_an_honest_fleet_never_rejects_its_own_estimates(tmp_path: Path) -> None:
    """Receivers hold a peer's a_hat to [beta, a_max] exactly; the projection's round-off
    tolerance once left free entries a hair below beta, and each lab run dropped 39 honest
    states as "estimate". Every published estimate is inside the box, none is rejected."""
    doc = yaml.safe_load((SCENARIO_DIR / "lab.yaml").read_text())
    doc["record"] = {"lloyd_starts": 0}
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(doc))
    scen = load_scenario(str(path))
    params = scen.params
    for engine in ("sequential", "synchronous"):  # the bus's receivers; the estimates in both
        trace, summary = simulate(scen, 1, workers=1, culling=False, engine=engine)
        assert summary["rejected"] == {}
        assert trace.a_hat.min() >= params.beta and trace.a_hat.max() <= params.a_max
