"""``adacov sweep``: the grid, one table row per run, resume without rerunning, bad values exit 2,
and the same runs submitted to a Dask LocalCluster (skipped without the cluster extra)."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import pytest

from adacov.tools.cli import main
from adacov.tools.sweep.grid import edited, grid, parse_seeds, parse_set
from adacov.tools.sweep.runner import dask_cluster

TINY = ["--robots", "3", "--duration", "1.0", "--no-plots"]


def test_grid_is_every_combination_times_every_seed() -> None:
    sets = [parse_set("coverage.estimator.delta=1,0.1"), parse_set("coverage.dt=0.1,0.05")]
    specs = grid(sets, parse_seeds("3-5"))
    assert len(specs) == 2 * 2 * 3
    assert len({s.name for s in specs}) == 12  # distinct folders
    assert parse_seeds("0,4") == [0, 4] and sets[0][1] == [1, 0.1]
    doc = edited({"coverage": {"estimator": {"delta": 1.0}}}, (("coverage.estimator.delta", 0.1),))
    assert doc["coverage"]["estimator"]["delta"] == 0.1


def test_table_rows_and_resume(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    args = ["sweep", "paper", "--set", "coverage.estimator.delta=1,0.01", "--seeds", "0-1"]
    assert main([*args, *TINY, "--workers", "2", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 4
    assert {(r["coverage.estimator.delta"], r["seed"]) for r in rows} == {
        ("1", "0"), ("1", "1"), ("0.01", "0"), ("0.01", "1")
    }  # fmt: skip
    assert all(float(r["H_best_ratio"]) > 0.99 for r in rows)
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/summary.json")}
    assert len(stamps) == 4
    # one more seed: only its two runs are new, the finished four are not rerun
    assert main([*args[:-1], "0-2", *TINY, "--workers", "1", "--out", str(out)]) == 0
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert len(list(out.glob("*/summary.json"))) == 6
    assert len(list(csv.DictReader((out / "results.csv").open()))) == 6


def test_a_bad_value_is_a_config_error_before_any_run(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    args = ["sweep", "paper", "--set", "coverage.estimator.delta=1,-3", *TINY]
    assert main([*args, "--out", str(tmp_path / "sw")]) == 2
    assert "coverage.estimator.delta" in capsys.readouterr().err
    assert not list((tmp_path / "sw").glob("*/summary.json"))


@pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None,
    reason="dask distributed not installed (pip install 'adacov[cluster]')",
)
def test_runs_on_a_dask_local_cluster(tmp_path: Path) -> None:
    from dask.distributed import LocalCluster

    from adacov.tools.sweep.grid import write_scenario

    specs = grid([parse_set("coverage.estimator.delta=1,0.1")], [0])
    jobs = [(str(write_scenario("paper", s, tmp_path)), s.seed, 3, 1.0) for s in specs]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False) as cluster:
        results = list(dask_cluster(jobs, cluster.scheduler_address))
    assert len(results) == 2
    assert all(isinstance(summary, dict) and summary["ticks"] == 10 for _, summary in results)
    assert all((Path(job[0]).parent / "summary.json").is_file() for job, _ in results)
