"""``adacov bench [section] [--json FILE] [--quick]``: numbers measured, not timed tests (§8).

Sections: ``core`` (one robot's full Robot.tick at 4/20/100 robots, centroid accuracy against an
independent high-order rule, simulator speed on ``paper`` and its H against the local and the
multi-start Lloyd), ``scale`` (sim cost per robot-tick against n, ``bench.scale``), ``arcos``,
``fleet`` and ``robust`` (a faulty robot among four honest ones: ``bench.robust``) in modules of
their own. No section = core + arcos.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import time
from pathlib import Path
from typing import Any

SECTIONS: dict[str, str] = {
    "core": "adacov.tools.bench.command:run_core",
    "arcos": "adacov.tools.bench.arcos:run",
    "fleet": "adacov.tools.bench.fleet:run",
    "fleet-floor": "adacov.tools.bench.fleet_floor:run",
    "flood": "adacov.tools.bench.flood:run",
    "robust": "adacov.tools.bench.robust:run",
    "robust-fleet": "adacov.tools.bench.robust_fleet:run",
    "netlab": "adacov.tools.bench.netlab:run",
    "scale": "adacov.tools.bench.scale:run",
}
DEFAULT_SECTIONS = ("core", "arcos")
FLEET_SIZES = (4, 20, 100)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("section", nargs="?", choices=sorted(SECTIONS), help="one section only")
    parser.add_argument("--json", dest="json_file", default=None, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    parser.add_argument(
        "--security",
        action="store_true",
        help="fleet: latency, CPU and RSS of each size over plain TCP and over mutual TLS; "
        "flood: a secured fleet flooded by a robot's certificate after the plain one",
    )
    parser.add_argument(
        "--sizes",
        default=None,
        metavar="N,N",
        help="fleet: the fleet sizes (default 4,20)",
    )


def _percentile(values: list[float], q: float) -> float:
    """Nearest-rank, the one definition of the project (loop stats, bench fleet, README)."""
    from adacov.runtime.loop import percentile

    return percentile(values, q)


def bench_tick(n: int, samples: int, warmup_s: float = 3.0) -> dict[str, float]:
    """p50/p99 of robot 0's whole Robot.tick (m = 64) with n - 1 fresh peers on the LocalBus.

    The fleet runs ``warmup_s`` first so cells and estimates are realistic; then the peers'
    subscriptions are withdrawn (on zenoh a put does not run the receivers' callbacks in the
    sender's thread) and only robot 0 ticks, on a clock advanced 1 ms per sample so the peers'
    states stay fresh.
    """
    from adacov.tools.sim.scenario import build_fleet, load_scenario

    scen = load_scenario("paper", robots=n)
    fleet = build_fleet(scen, seed=1)
    dt = scen.params.dt
    try:
        for k in range(int(round(warmup_s / dt))):
            fleet.clock.t = k * dt
            for robot in fleet.robots:
                robot.tick()
        for robot in fleet.robots[1:]:
            robot._handles[0].undeclare()  # the state subscription
        me = fleet.robots[0]
        t0 = fleet.clock.t
        times = []
        for i in range(samples):
            fleet.clock.t = t0 + 1e-3 * (i + 1)
            start = time.perf_counter()
            report = me.tick()
            times.append((time.perf_counter() - start) * 1e3)
        if len(report.peers) != n - 1:
            raise RuntimeError(f"robot 0 saw {len(report.peers)} peers, expected {n - 1}")
    finally:
        for robot in fleet.robots:
            robot.close()
    return {"p50": _percentile(times, 50), "p99": _percentile(times, 99), "samples": samples}


def _reference_centroid(cell: Any, means: Any, sigma2: float, a: Any, order: int = 24) -> Any:
    """Centroid by an independent rule: fan from vertex 0, Duffy-collapsed Gauss-Legendre of
    high order per triangle, Gaussians evaluated directly (not separably)."""
    import numpy as np

    x, w = np.polynomial.legendre.leggauss(order)
    t, wt = 0.5 * (x + 1.0), 0.5 * w
    u, v = (g.ravel() for g in np.meshgrid(t, t, indexing="ij"))
    wuv = np.outer(wt, wt).ravel() * u
    mass, moment = 0.0, np.zeros(2)
    A = cell[0]
    for B, C in zip(cell[1:-1], cell[2:], strict=True):
        q = A + np.outer(u * (1 - v), B - A) + np.outer(u * v, C - A)
        area2 = abs((B[0] - A[0]) * (C[1] - A[1]) - (B[1] - A[1]) * (C[0] - A[0]))
        d2 = ((q[:, None, :] - means[None, :, :]) ** 2).sum(axis=2)
        phi = np.exp(-d2 / (2 * sigma2)) @ a
        ww = wuv * area2 * phi
        mass += ww.sum()
        moment += ww @ q
    return moment / mass


def bench_centroids(cells_wanted: int) -> dict[str, float]:
    """|C - C_ref| over random Voronoi cells of 20 robots with the paper's densities."""
    import numpy as np

    from adacov.runtime.coverage.geometry import voronoi_partition
    from adacov.runtime.coverage.quadrature import integrate_cell
    from adacov.tools.sim.scenario import load_scenario

    scen = load_scenario("paper")
    region, basis = scen.params.region, scen.params.basis
    rng = np.random.default_rng(7)
    errors: list[float] = []
    k = 0
    while len(errors) < cells_wanted:
        a = scen.truth.values[k % len(scen.truth.values)]
        positions = rng.uniform(0.0, 1.0, size=(20, 2))
        for cell, p in zip(voronoi_partition(region, positions), positions, strict=True):
            c = integrate_cell(cell, p, basis, a).centroid
            ref = _reference_centroid(np.asarray(cell), basis.means, basis.sigma2, a)
            errors.append(float(np.hypot(*(c - ref))))
        k += 1
    return {"median": float(np.median(errors)), "max": float(max(errors)), "cells": len(errors)}


def bench_sim(duration_s: float | None) -> tuple[float, float, int, dict[str, Any]]:
    """Simulated seconds per wall second and per CPU second (of every process), ``paper``
    scenario (20 robots), the number of processes ``adacov sim`` split the fleet over, and the
    run's summary (its H against the local and the multi-start Lloyd)."""
    from adacov.tools.sim.command import simulate
    from adacov.tools.sim.scenario import load_scenario

    scen = load_scenario("paper", duration_s=duration_s)
    _, summary = simulate(scen, seed=0)
    cpu_factor = summary["duration_s"] / summary["cpu_s"]
    return float(summary["realtime_factor"]), cpu_factor, int(summary["workers"]), summary


def run_core(quick: bool) -> dict[str, Any]:
    samples = 100 if quick else 1000
    tick = {str(n): bench_tick(n, samples, warmup_s=1.0 if quick else 3.0) for n in FLEET_SIZES}
    cen = bench_centroids(200 if quick else 400)
    factor, factor_cpu, workers, summary = bench_sim(15.0 if quick else None)
    rows = []
    for n, r in tick.items():  # the targets are set for the paper's fleet of 20
        rows.append((f"Robot.tick p50, {n} robots", r["p50"], "ms", "<= 0.3" if n == "20" else ""))
        rows.append((f"Robot.tick p99, {n} robots", r["p99"], "ms", "<= 1" if n == "20" else ""))
    rows.append((f"centroid error median ({cen['cells']} cells)", cen["median"], "m", "<= 1e-6"))
    rows.append(("centroid error max", cen["max"], "m", "<= 1e-4"))
    label = "sim paper (15 s)" if quick else "sim paper (150 s)"
    rows.append((f"{label}, {workers} processes", factor, "x real time", ">= 20"))
    rows.append((f"{label}, per CPU second", factor_cpu, "x real time", ""))
    rows.append((f"{label}: H / H_Lloyd (local)", summary["H_ratio"], "", ""))
    rows.append((f"{label}: H / H_best (multi-start)", summary["H_best_ratio"], "", "<= 1.01"))
    data = {
        "tick_ms": tick,
        "centroid_error": cen,
        "sim_realtime_factor": factor,
        "sim_realtime_factor_cpu": factor_cpu,
        "sim_workers": workers,
        "sim_H_ratio": summary["H_ratio"],
        "sim_H_best": summary["H_best"],
        "sim_H_best_ratio": summary["H_best_ratio"],
    }
    return {"rows": rows, "json": data}


def _load(target: str) -> Any:
    module_name, _, func = target.partition(":")
    return getattr(importlib.import_module(module_name), func)


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 and abs(value) >= 1e-2 else f"{value:.2e}"
    return str(value)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    names = [args.section] if args.section else list(DEFAULT_SECTIONS)
    out: dict[str, Any] = {"quick": bool(args.quick), "sections": {}}
    table = Table(title="adacov bench" + (" (quick)" if args.quick else ""))
    for col in ("section", "measure", "value", "unit", "target"):
        table.add_column(col, justify="right" if col == "value" else "left")
    for name in names:
        try:
            func = _load(SECTIONS[name])
        except (ImportError, AttributeError) as exc:
            console.print(f"[yellow]section {name!r} unavailable: {exc}[/]")
            out["sections"][name] = f"unavailable: {exc}"
            continue
        start = time.perf_counter()
        result = func(args.quick, **_options(name, args))
        out["sections"][name] = f"ok in {time.perf_counter() - start:.1f} s"
        if name == "core":
            out.update(result["json"])
        else:
            out[name] = result["json"]
        for measure, value, unit, target in result["rows"]:
            table.add_row(name, measure, _format(value), unit, target)
    console.print(table)
    if args.json_file:
        Path(args.json_file).write_text(json.dumps(out, indent=2, default=_jsonable) + "\n")
        console.print(f"wrote {args.json_file}")
    return 0


def _options(section: str, args: argparse.Namespace) -> dict[str, Any]:
    """The keyword options a section takes (fleet: security, sizes; flood: security)."""
    if section == "flood":
        return {"security": bool(args.security)}
    if section not in ("fleet", "fleet-floor"):
        return {}
    sizes = tuple(int(n) for n in args.sizes.split(",")) if args.sizes else None
    return (
        {"sizes": sizes}
        if section == "fleet-floor"
        else {"security": bool(args.security), "sizes": sizes}
    )


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return float(value)
