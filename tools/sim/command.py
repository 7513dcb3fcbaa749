"""``adacov sim SCENARIO``: a simulated fleet on loopback drivers, lock-step on one simulated clock.

Two engines (docs/algorithm.md, "Simulator"). ``synchronous`` (the default) steps the fleet as
one: every cell from this step's positions, every consensus term from the last step's estimates
(``sim.synchronous``; batched fleet maths). ``sequential`` ticks N Robot objects over one LocalHub
one after the other (the real per-robot code: LocalBus, messages, validation; bus latency and
loss). Writes DIR/summary.json, a RunTrace (trace.npz) and PNG plots. SCENARIO is a name under
configs/scenarios/ or a YAML path.
The coverage cost H (a full Voronoi partition) is recorded every ``record.H_every_ticks`` ticks
(default 10, i.e. 1 Hz) and on the last tick; the other trace series are recorded every tick.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from adacov.runtime.config import (
    parse_or_exit,
)
from adacov.tools.sim.scenario import Scenario, build_fleet, load_scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario", help="name under configs/scenarios/ (paper, bimodal, lab) or path"
    )
    parser.add_argument("--seed", type=int, default=0, help="initial poses and noise (default 0)")
    parser.add_argument(
        "--out", default=None, help="output folder (default runs/<scenario>-<seed>)"
    )
    parser.add_argument("--robots", type=int, default=None, help="override the number of robots")
    parser.add_argument("--duration", type=float, default=None, help="override duration [s]")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument(
        "--workers",
        type=int,
        choices=(1, 2),
        default=None,
        help="processes to split the fleet over (default on 2+ cores: 2 from 50 robots on, "
        "synchronous engine; from 8 on, sequential)",
    )
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="synchronous (default; batched, no bus) or sequential (Robot objects over a "
        "LocalHub, one after the other; the default when the scenario has bus latency or loss)",
    )


#: from this many robots on, a one-process sim culls deliveries spatially (sim.culling)
CULL_MIN_ROBOTS = 50
ENGINES = ("synchronous", "sequential")


def default_engine(scen: Scenario) -> str:
    """synchronous, unless the scenario's bus has latency or loss (only a hub models them)."""
    return "sequential" if scen.latency_s > 0 or scen.loss > 0 else "synchronous"


def check_engine(scen: Scenario, engine: str) -> None:
    """ConfigError when the synchronous engine is asked for a bus it does not have."""
    from adacov.runtime.config import ConfigError

    if engine == "synchronous" and default_engine(scen) != engine:
        key = "bus.latency_s" if scen.latency_s > 0 else "bus.loss"
        raise ConfigError(key, "the synchronous engine has no bus; use --engine sequential")


#: fleets from this size on are split over two processes by default, per engine: the
#: synchronous split waits for the other process every step, which costs more than it saves
#: below ~50 robots (n = 20, 60 s: 14-16x in one process, 11-14x in two; n = 100: 1.1-1.6x faster
#: in two)
SPLIT_MIN_ROBOTS = {"sequential": 8, "synchronous": 50}


def default_workers(scen: Scenario, seed: int, engine: str = "sequential") -> int:
    """2 (one process per core) for fleets of SPLIT_MIN_ROBOTS[engine] or more on a machine
    with 2 or more cores."""
    import os

    n = len(scen.start_poses(seed))
    return 2 if n >= SPLIT_MIN_ROBOTS[engine] and (os.cpu_count() or 1) >= 2 else 1


def simulate(
    scen: Scenario,
    seed: int,
    *,
    progress: Callable[[int, int], None] | None = None,
    workers: int | None = None,
    culling: bool | None = None,
    engine: str | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Run the scenario; returns (RunTrace, summary dict).

    ``engine`` (default: ``default_engine``) is "synchronous" (``sim.synchronous``, in one
    process or two, ``sim.sync_split``: the same run either way) or "sequential", below.
    Sequential: within a step robots tick in order; with zero bus latency robot i sees the
    states robots 0..i-1 published this step and the others' from the step before, as in an
    unsynchronised fleet. With ``workers`` = 2 (default: ``default_workers``) the fleet is split
    over two processes (``sim.split``): a robot then sees the states of the robots before it in
    its own process this step and every other one from the step before. ``wall_s`` and ``cpu_s``
    (of every process) cover the stepping loop only (not Lloyd, not the plots). ``culling``
    (default: from CULL_MIN_ROBOTS robots on) sends a robot's state only to the robots whose
    cell it can cut (``sim.culling``), in one process or two.
    """
    from adacov.tools.sim.recorder import Recorder

    engine = default_engine(scen) if engine is None else engine
    check_engine(scen, engine)
    workers = default_workers(scen, seed, engine) if workers is None else workers
    if workers not in (1, 2):
        raise ValueError(f"workers must be 1 or 2, got {workers}")
    n = len(scen.start_poses(seed))
    if n < 2:
        workers = 1  # one robot cannot be split
    if engine == "synchronous":
        return simulate_synchronously(scen, seed, progress, workers)
    cull = culling if culling is not None else n >= CULL_MIN_ROBOTS
    if workers == 2:
        from adacov.tools.sim.split import simulate_split

        def recorder_for(fleet: Any, ticks: int) -> Recorder:
            return Recorder(scen, fleet, ticks)

        rec, wall_s, cpu_s, misses = simulate_split(scen, seed, recorder_for, progress, cull)
        trace, summary = rec.finish(seed, wall_s, cpu_s)
        summary.update(engine="sequential", workers=2, culling=cull, cull_misses=misses)
        return trace, summary
    fleet = build_fleet(scen, seed)
    dt = scen.params.dt
    if cull:  # the first step's discs, from the start poses (sim.culling.CulledHub.begin)
        starts = [pose[:2] for pose in scen.start_poses(seed)]
        fleet.hub.begin(starts, range(n), scen.params.region)
    ticks = int(round(scen.duration_s / dt))
    rec = Recorder(scen, fleet, ticks)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        for k in range(ticks):
            fleet.clock.t = k * dt
            fleet.hub.pump()
            reports = [robot.tick() for robot in fleet.robots]
            rec.record(k, reports)
            if cull:
                serve_discs(fleet.hub, reports, dt)
            if progress is not None and (k % 10 == 9 or k == ticks - 1):
                progress(k + 1, ticks)
    finally:
        for robot in fleet.robots:
            robot.close()
    wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
    trace, summary = rec.finish(seed, wall_s, cpu_s)
    summary["engine"] = "sequential"
    summary["workers"] = 1
    summary["culling"] = cull
    summary["cull_misses"] = fleet.hub.misses
    return trace, summary


def simulate_synchronously(
    scen: Scenario, seed: int, progress: Callable[[int, int], None] | None, workers: int
) -> tuple[Any, dict[str, Any]]:
    """The synchronous engine in ``workers`` processes; (RunTrace, summary dict)."""
    from adacov.tools.sim.recorder import Recorder
    from adacov.tools.sim.sync_split import simulate_sync_split
    from adacov.tools.sim.synchronous import simulate_synchronous

    def recorder_for(fleet: Any, ticks: int) -> Recorder:
        return Recorder(scen, fleet, ticks)

    run = simulate_sync_split if workers == 2 else simulate_synchronous
    rec, wall_s, cpu_s = run(scen, seed, recorder_for, progress)
    trace, summary = rec.finish(seed, wall_s, cpu_s)
    summary.update(engine="synchronous", workers=workers, culling=False, cull_misses=0)
    return trace, summary


def serve_discs(hub: Any, reports: list[Any], dt: float) -> None:
    """The culling hub's discs for the next step, from this step's cells (sim.culling)."""
    from adacov.tools.sim.culling import report_discs

    P, R, u_max = report_discs(reports)
    hub.update(P, R, u_max, dt)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    def parsed() -> Scenario:
        scen = load_scenario(args.scenario, robots=args.robots, duration_s=args.duration)
        if args.engine is not None:
            check_engine(scen, args.engine)
        return scen

    scen = parse_or_exit(parsed)
    out = Path(args.out or f"runs/{scen.name}-{args.seed}")
    console = Console(stderr=True)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[t]}"))
    with Progress(*columns, TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task(f"sim {scen.name}", total=1, t="")

        def show(k: int, total: int) -> None:
            t = k * scen.params.dt
            bar.update(task, completed=k, total=total, t=f"t = {t:6.1f} / {scen.duration_s:g} s")

        trace, summary = simulate(
            scen, args.seed, progress=show, workers=args.workers, engine=args.engine
        )
    out.mkdir(parents=True, exist_ok=True)
    trace.save(out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if not args.no_plots:
        from adacov.tools.plots.figures import plot_cost, plot_fig3, plot_map
        from adacov.tools.plots.paper import plot_lyapunov
        from adacov.tools.plots.recorded import plot_fig4

        plot_fig3(trace, out / "fig3.png")
        plot_fig4(trace, out / "fig4.png")
        plot_cost(trace, out / "cost.png")
        plot_map(trace, out / "map.png")
        plot_lyapunov(trace, out / "lyapunov.png")
    ratio = summary["H_final"] / summary["H_lloyd"] if summary["H_lloyd"] else math.nan
    console.print(
        f"{scen.name} seed {args.seed}: {summary['robots']} robots, {summary['duration_s']:g} s "
        f"({summary['engine']}, {summary['workers']} process(es)) "
        f"in {summary['wall_s']:.2f} s wall ({summary['realtime_factor']:.1f}x real time, "
        f"CPU {summary['cpu_s']:.2f} s); "
        f"rho_bar {summary['rho_bar_final']:.2e} m, H/H_lloyd {ratio:.4f}, "
        f"H/H_best {summary['H_best_ratio']:.4f}, "
        f"prediction error {summary['prediction_error_final']:.1e}, NaN {summary['nan_count']}"
    )
    console.print(f"wrote {out}/summary.json, trace.npz" + ("" if args.no_plots else ", *.png"))
    return 0
