"""``adacov sim SCENARIO``: N Robot objects over one LocalHub, lock-step on one simulated clock.

Each step ticks every robot (the real per-robot code: loopback drivers, LocalBus, messages,
coverage tick), records the fleet, then advances time by dt. Writes DIR/summary.json, a
RunTrace (trace.npz) and PNG plots. SCENARIO is a name under configs/scenarios/ or a YAML path.
The coverage cost H (a full Voronoi partition) is recorded every ``record.H_every_ticks`` ticks
(default 10, i.e. 1 Hz) and on the last tick; the other trace series are recorded every tick.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.config import (
    CONFIG_DIR,
    ConfigError,
    check_keys,
    driver_spec,
    integer,
    join,
    load_yaml,
    number,
    parse_or_exit,
    points,
    section,
    string,
)

SCENARIO_DIR = CONFIG_DIR / "scenarios"
TOP_KEYS = ("scenario", "fleet", "coverage", "truth", "robots", "duration_s", "sensor", "base")
TOP_KEYS_OPTIONAL = ("bus", "record")
#: default: the coverage cost H (a full Voronoi partition) is computed every this many ticks
H_EVERY_TICKS = 10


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
        help="processes to split the fleet over (default: 2 for 8+ robots on 2+ cores)",
    )


@dataclass
class Scenario:
    """A validated scenario file."""

    name: str
    fleet: str
    params: Any  # CoverageParams
    truth: Any  # TrueDensity
    robots: dict[str, Any]  # {"count": n, "box": ((x0, y0), (x1, y1))} or {"poses": [...]}
    duration_s: float
    noise_std: float
    base: dict[str, Any]
    latency_s: float
    loss: float
    H_every: int
    path: Path

    def start_poses(self, seed: int) -> list[tuple[float, float, float]]:
        if "poses" in self.robots:
            return [tuple(p) for p in self.robots["poses"]]  # type: ignore[misc]
        (x0, y0), (x1, y1) = self.robots["box"]
        import numpy as np

        rng = np.random.default_rng(seed)
        n = self.robots["count"]
        xy = rng.uniform((x0, y0), (x1, y1), size=(n, 2))
        psi = rng.uniform(-math.pi, math.pi, size=n)
        return [(float(x), float(y), float(p)) for (x, y), p in zip(xy, psi, strict=True)]


def scenario_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return SCENARIO_DIR / f"{name}.yaml"


def _robots(spec: dict[str, Any], override: int | None, path: str) -> dict[str, Any]:
    if "poses" in spec:
        check_keys(spec, ("poses",), path)
        raw = spec["poses"]
        if not isinstance(raw, list) or not raw:
            raise ConfigError(join(path, "poses"), "must be a list of [x, y, heading]")
        poses = []
        for i, item in enumerate(raw):
            if not isinstance(item, list) or len(item) != 3:
                raise ConfigError(join(join(path, "poses"), i), "must be [x_m, y_m, heading_rad]")
            xy = points([item[:2]], join(join(path, "poses"), i))[0]
            head = number({"h": item[2]}, "h", join(join(path, "poses"), i))
            poses.append((xy[0], xy[1], head))
        if override is not None:
            if not 1 <= override <= len(poses):
                raise ConfigError(join(path, "poses"), f"--robots {override}: {len(poses)} listed")
            poses = poses[:override]
        return {"poses": poses}
    check_keys(spec, ("count", "seed_box"), path)
    count = integer(spec, "count", path, lo=1) if override is None else override
    if count < 1:
        raise ConfigError(join(path, "count"), f"must be >= 1, got {count}")
    box = points(spec.get("seed_box"), join(path, "seed_box"), min_count=2)
    if len(box) != 2 or not (box[0][0] < box[1][0] and box[0][1] < box[1][1]):
        raise ConfigError(join(path, "seed_box"), "must be [[xmin, ymin], [xmax, ymax]]")
    return {"count": count, "box": (box[0], box[1])}


def load_scenario(
    name: str, *, robots: int | None = None, duration_s: float | None = None
) -> Scenario:
    """Parse and validate a scenario file; ConfigError names the key."""
    from runtime.coverage.params import CoverageParams
    from runtime.truth import TrueDensity

    path = scenario_path(name)
    data = load_yaml(path)
    check_keys(data, TOP_KEYS + TOP_KEYS_OPTIONAL, "")
    for key in TOP_KEYS:
        if key not in data:
            raise ConfigError(key, "missing")
    params = CoverageParams.from_config(section(data, "coverage", "", required=True), "coverage")
    truth = TrueDensity.from_config(section(data, "truth", "", required=True), params.basis)
    robot_spec = _robots(section(data, "robots", "", required=True), robots, "robots")
    sensor = section(data, "sensor", "")
    check_keys(sensor, ("noise_std",), "sensor")
    base = section(data, "base", "")
    for fixed in ("start_pose", "seed"):
        if fixed in base:
            raise ConfigError(join("base", fixed), "set by the simulator per robot")
    _, base_kwargs = driver_spec("base", {"driver": "loopback", **base}, "base")
    bus = section(data, "bus", "")
    check_keys(bus, ("latency_s", "loss"), "bus")
    record = section(data, "record", "")
    check_keys(record, ("H_every_ticks",), "record")
    return Scenario(
        name=string(data, "scenario", ""),
        fleet=string(data, "fleet", ""),
        params=params,
        truth=truth,
        robots=robot_spec,
        duration_s=duration_s
        if duration_s is not None
        else number(data, "duration_s", "", lo=0.0, strict_lo=True),
        noise_std=number(sensor, "noise_std", "sensor", 0.0, lo=0.0),
        base=base_kwargs,
        latency_s=number(bus, "latency_s", "bus", 0.0, lo=0.0),
        loss=number(bus, "loss", "bus", 0.0, lo=0.0, hi=0.99),
        H_every=integer(record, "H_every_ticks", "record", H_EVERY_TICKS, lo=1),
        path=path,
    )


class SimClock:
    """The one simulated clock every driver, bus and robot reads."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@dataclass
class Fleet:
    clock: SimClock
    hub: Any  # LocalHub
    robots: list[Any]  # Robot
    bases: list[Any]  # LoopbackBase


def robot_ids(n: int) -> list[str]:
    """r00, r01, ... (zero-padded to at least two digits)."""
    width = max(2, len(str(n - 1)))
    return [f"r{i:0{width}d}" for i in range(n)]


def make_robot(scen: Scenario, seed: int, i: int, robot_id: str, clock: SimClock, bus: Any) -> Any:
    """Robot i of the scenario with its loopback base and light on ``bus``; (robot, base)."""
    from drivers.loopback import LoopbackBase, LoopbackLight
    from runtime.robot import Robot

    pose = scen.start_poses(seed)[i]
    s = seed * 10_000 + i
    base = LoopbackBase(clock=clock, start_pose=pose, seed=s, **scen.base)
    light = LoopbackLight(
        clock=clock, base=base, field=scen.truth.phi, noise_std=scen.noise_std, seed=s + 5000
    )
    robot = Robot(
        robot_id=robot_id,
        fleet=scen.fleet,
        params=scen.params,
        base=base,
        light=light,
        bus=bus,
        clock=clock,
        wall_clock=clock,  # stamps in simulated seconds keep traces reproducible
    )
    return robot, base


def build_fleet(scen: Scenario, seed: int) -> Fleet:
    """One LoopbackBase + LoopbackLight + LocalBus per robot, all on one clock and hub."""
    from runtime.bus import LocalBus, LocalHub

    clock = SimClock()
    hub = LocalHub(clock=clock, latency_s=scen.latency_s, loss=scen.loss, seed=seed)
    robots, bases = [], []
    ids = robot_ids(len(scen.start_poses(seed)))
    for i, rid in enumerate(ids):
        robot, base = make_robot(scen, seed, i, rid, clock, LocalBus(hub))
        robots.append(robot)
        bases.append(base)
    for robot in robots:
        robot.open()
    return Fleet(clock, hub, robots, bases)


def default_workers(scen: Scenario, seed: int) -> int:
    """2 (one process per core) for fleets of 8 or more on a machine with 2 or more cores."""
    import os

    n = len(scen.start_poses(seed))
    return 2 if n >= 8 and (os.cpu_count() or 1) >= 2 else 1


def simulate(
    scen: Scenario,
    seed: int,
    *,
    progress: Callable[[int, int], None] | None = None,
    workers: int | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Run the scenario; returns (RunTrace, summary dict).

    Within a step robots tick in order; with zero bus latency robot i sees the states robots
    0..i-1 published this step and the others' from the step before, as in an unsynchronised
    fleet. With ``workers`` = 2 (default: ``default_workers``) the fleet is split over two
    processes (tools.sim_split): a robot then sees the states of the robots before it in its own
    process this step and every other one from the step before. ``wall_s`` and ``cpu_s`` (of
    every process) cover the stepping loop only (not Lloyd, not the plots).
    """
    from tools.trace import Recorder

    workers = default_workers(scen, seed) if workers is None else workers
    if workers not in (1, 2):
        raise ValueError(f"workers must be 1 or 2, got {workers}")
    if len(scen.start_poses(seed)) < 2:
        workers = 1  # one robot cannot be split
    if workers == 2:
        from tools.sim_split import simulate_split

        def recorder_for(fleet: Any, ticks: int) -> Recorder:
            return Recorder(scen, fleet, ticks)

        rec, wall_s, cpu_s = simulate_split(scen, seed, recorder_for, progress)
        trace, summary = rec.finish(seed, wall_s, cpu_s)
        summary["workers"] = 2
        return trace, summary
    fleet = build_fleet(scen, seed)
    dt = scen.params.dt
    ticks = int(round(scen.duration_s / dt))
    rec = Recorder(scen, fleet, ticks)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        for k in range(ticks):
            fleet.clock.t = k * dt
            fleet.hub.pump()
            reports = [robot.tick() for robot in fleet.robots]
            rec.record(k, reports)
            if progress is not None and (k % 10 == 9 or k == ticks - 1):
                progress(k + 1, ticks)
    finally:
        for robot in fleet.robots:
            robot.close()
    wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
    trace, summary = rec.finish(seed, wall_s, cpu_s)
    summary["workers"] = 1
    return trace, summary


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    scen = parse_or_exit(
        lambda: load_scenario(args.scenario, robots=args.robots, duration_s=args.duration)
    )
    out = Path(args.out or f"runs/{scen.name}-{args.seed}")
    console = Console(stderr=True)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[t]}"))
    with Progress(*columns, TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task(f"sim {scen.name}", total=1, t="")

        def show(k: int, total: int) -> None:
            t = k * scen.params.dt
            bar.update(task, completed=k, total=total, t=f"t = {t:6.1f} / {scen.duration_s:g} s")

        trace, summary = simulate(scen, args.seed, progress=show, workers=args.workers)
    out.mkdir(parents=True, exist_ok=True)
    trace.save(out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if not args.no_plots:
        from tools.plots import plot_cost, plot_fig3, plot_map

        plot_fig3(trace, out / "fig3.png")
        plot_cost(trace, out / "cost.png")
        plot_map(trace, out / "map.png")
    ratio = summary["H_final"] / summary["H_lloyd"] if summary["H_lloyd"] else math.nan
    console.print(
        f"{scen.name} seed {args.seed}: {summary['robots']} robots, {summary['duration_s']:g} s "
        f"in {summary['wall_s']:.2f} s wall ({summary['realtime_factor']:.1f}x real time, "
        f"CPU {summary['cpu_s']:.2f} s); "
        f"rho_bar {summary['rho_bar_final']:.2e} m, H/H_lloyd {ratio:.4f}, "
        f"prediction error {summary['prediction_error_final']:.1e}, NaN {summary['nan_count']}"
    )
    console.print(f"wrote {out}/summary.json, trace.npz" + ("" if args.no_plots else ", *.png"))
    return 0
