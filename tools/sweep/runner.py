"""Running a sweep's runs: one ``adacov sim`` each (one process, no plots), on a local process
pool or on a Dask distributed cluster (the optional ``adacov[cluster]`` extra)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

#: summary fields copied into the table (scalars only)
METRICS = (
    "H_ratio",
    "H_best_ratio",
    "rho_bar_final",
    "c_a_final",
    "prediction_error_final",
    "prediction_error_visited_final",
    "a_err_final",
    "V_final",
    "theta_abs_max_final",
    "park_switches_mean",
    "park_switches_max",
    "realtime_factor",
    "cpu_s",
    "nan_count",
)


def run_one(scenario_yaml: str, seed: int, robots: int | None, duration_s: float | None) -> dict:
    """Simulate one run and write its summary.json next to its scenario.yaml; the summary."""
    from adacov.tools.sim.command import simulate
    from adacov.tools.sim.scenario import load_scenario

    path = Path(scenario_yaml)
    scen = load_scenario(str(path), robots=robots, duration_s=duration_s)
    _, summary = simulate(scen, seed, workers=1)  # the pool is the parallelism
    summary.pop("final_positions", None)
    summary.pop("final_headings", None)
    tmp = path.parent / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(path.parent / "summary.json")  # atomic: a killed run leaves no summary
    return summary


Job = tuple[str, int, int | None, float | None]


def local_pool(jobs: Sequence[Job], workers: int) -> Iterator[tuple[Job, dict | BaseException]]:
    """Runs on ``workers`` local processes, yielded as they finish."""
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_one, *job): job for job in jobs}
        for fut in as_completed(futures):
            exc = fut.exception()
            yield futures[fut], (exc if exc is not None else fut.result())


def dask_cluster(jobs: Sequence[Job], address: str) -> Iterator[tuple[Job, dict | BaseException]]:
    """Runs submitted to an existing Dask scheduler at ``address`` (``tcp://host:8786``); the
    workers must share the output folder (the runs write their summaries there)."""
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError as exc:
        raise RuntimeError(
            "--cluster needs the optional extra: pip install 'adacov[cluster]'"
        ) from exc
    with Client(address) as client:
        futures = {client.submit(run_one, *job, pure=False): job for job in jobs}
        for fut in dask_completed(list(futures)):
            exc = fut.exception()
            yield futures[fut], (exc if exc is not None else fut.result())


def row(values: Sequence[tuple[str, Any]], seed: int, summary: dict[str, Any]) -> dict[str, Any]:
    """One table row: the run's parameter values, its seed and the scalar metrics."""
    out: dict[str, Any] = {key: v for key, v in values}
    out["seed"] = seed
    for name in METRICS:
        value = summary.get(name)
        out[name] = value if isinstance(value, int | float) else math.nan
    return out


def engine(address: str | None, workers: int) -> Callable[[Sequence[Job]], Iterator[Any]]:
    if address:
        return lambda jobs: dask_cluster(jobs, address)
    return lambda jobs: local_pool(jobs, workers)
