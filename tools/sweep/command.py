"""``adacov sweep SCENARIO --set KEY=V1,V2 ... --seeds 0-9``: the grid in parallel, resumable.

Writes DIR/<run>/scenario.yaml and summary.json per run, DIR/results.csv (one row per run:
parameter values, seed, metrics) and DIR/sweep_<key>.png (each metric against the parameter,
median and spread over seeds). A run whose summary.json exists is not run again.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path
from typing import Any

from adacov.tools.sweep.grid import RunSpec, grid, parse_seeds, parse_set, write_scenario
from adacov.tools.sweep.runner import METRICS, engine, row


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="name under configs/scenarios/ or a YAML path")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY.PATH=V1,V2",
        help="a swept scenario key and its values (repeat for a grid), "
        "e.g. coverage.estimator.delta=1,0.1,0.01",
    )
    parser.add_argument("--seeds", default="0", help="FIRST-LAST or a comma list (default 0)")
    parser.add_argument("--robots", type=int, default=None, help="override the number of robots")
    parser.add_argument("--duration", type=float, default=None, help="override duration [s]")
    parser.add_argument("--out", default=None, help="output folder (default runs/sweep-<scenario>)")
    parser.add_argument(
        "--workers", type=int, default=None, help="local processes (default: the CPU count)"
    )
    parser.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="submit to a Dask scheduler (tcp://host:8786) instead of the local pool; "
        "needs adacov[cluster] and an output folder the workers share",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the summary plots")


def _done(out: Path, spec: RunSpec) -> dict[str, Any] | None:
    path = out / spec.name / "summary.json"
    if not path.is_file():
        return None
    try:
        data: dict[str, Any] = json.loads(path.read_text())
        return data
    except (OSError, ValueError):
        return None  # a torn file: run it again


def write_table(path: Path, rows: list[dict[str, Any]]) -> Path:
    keys = list(rows[0]) if rows else ["seed", *METRICS]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    return path


def execute(args: argparse.Namespace, specs: list[RunSpec], out: Path) -> list[str]:
    """Run what is not done yet with a progress bar; returns the failures' messages."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    paths = {spec: str(write_scenario(args.scenario, spec, out)) for spec in specs}
    pending = [s for s in specs if _done(out, s) is None]
    jobs = [(paths[s], s.seed, args.robots, args.duration) for s in pending]
    failures: list[str] = []
    console = Console(stderr=True)
    console.print(f"sweep: {len(specs)} runs, {len(specs) - len(pending)} already done")
    columns = (BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("sweep", total=len(jobs))
        workers = args.workers or os.cpu_count() or 1
        for job, result in engine(args.cluster, workers)(jobs):
            if isinstance(result, BaseException):
                failures.append(f"{Path(job[0]).parent.name}: {result}")
            bar.advance(task)
    return failures


def run(args: argparse.Namespace) -> int:
    from adacov.runtime.config import ConfigError

    try:
        sets = [parse_set(s) for s in args.set]
        specs = grid(sets, parse_seeds(args.seeds))
        out = Path(args.out or f"runs/sweep-{Path(args.scenario).stem}")
        failures = execute(args, specs, out)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"adacov sweep: {exc}", file=sys.stderr)
        return 2
    rows = [row(s.values, s.seed, d) for s in specs if (d := _done(out, s)) is not None]
    table = write_table(out / "results.csv", rows)
    print(table)
    if not args.no_plots and rows:
        from adacov.tools.sweep.plots import plot_sweep

        for key, _ in sets:
            print(
                plot_sweep(rows, key, [k for k, _ in sets], out / f"sweep_{key.split('.')[-1]}.png")
            )
    for msg in failures:
        print(f"failed: {msg}", file=sys.stderr)
    return 1 if failures else 0
