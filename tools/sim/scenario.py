"""A scenario file and the simulated fleet built from it: start poses, the loopback drivers on one
simulated clock, one LocalHub. Shared by ``adacov sim`` (one process) and its two-process split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adacov.runtime.config import (
    CONFIG_DIR,
    ConfigError,
    check_keys,
    driver_spec,
    integer,
    join,
    load_yaml,
    number,
    points,
    real,
    section,
    string,
)
from adacov.runtime.spacing import check_spacing

SCENARIO_DIR = CONFIG_DIR / "scenarios"
TOP_KEYS = ("scenario", "fleet", "coverage", "truth", "robots", "duration_s", "sensor", "base")
TOP_KEYS_OPTIONAL = ("bus", "record")
#: default: the coverage cost H (a full Voronoi partition) is computed every this many ticks
H_EVERY_TICKS = 10
#: physical ranges of a scenario's own numbers (coverage, truth and base have theirs)
MAX_ROBOTS = 1000
MAX_DURATION_S = 1e6
MAX_LATENCY_S = 10.0
MAX_NOISE_STD = 1e6  # density units
MAX_NOISE_REL = 10.0  # fraction of the reading, as the light drivers' noise_std_rel


@dataclass
class Scenario:
    """A validated scenario file."""

    name: str
    fleet: str
    params: Any  # CoverageParams
    truth: Any  # TrueDensity
    robots: dict[str, Any]  # {"count": n, "box": ((x0, y0), (x1, y1))} or {"poses": [...]}
    duration_s: float
    noise_std: float  # light noise in density units (absolute)
    base: dict[str, Any]
    latency_s: float
    loss: float
    H_every: int
    path: Path
    noise_std_rel: float = 0.0  # light noise as a fraction of the true density
    lloyd_starts: int = 4  # multi-start Lloyd starts behind the summary's H_best; 0 = off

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
        check_keys(spec, ("poses", "radius_m"), path)
        raw = spec["poses"]
        if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_ROBOTS:
            raise ConfigError(join(path, "poses"), f"must be 1 to {MAX_ROBOTS} [x, y, heading]")
        poses = []
        for i, item in enumerate(raw):
            if not isinstance(item, list) or len(item) != 3:
                raise ConfigError(join(join(path, "poses"), i), "must be [x_m, y_m, heading_rad]")
            xy = points([item[:2]], join(join(path, "poses"), i))[0]
            head = real(item[2], join(join(path, "poses"), i), lo=-4 * math.pi, hi=4 * math.pi)
            poses.append((xy[0], xy[1], head))
        radius = number(spec, "radius_m", path, 0.0, lo=0.0)
        where = join(path, "poses")
        starts = [(join(where, i), x, y) for i, (x, y, _) in enumerate(poses)]
        check_spacing(starts, radius, join(path, "radius_m"))
        if override is not None:
            if not 1 <= override <= len(poses):
                raise ConfigError(join(path, "poses"), f"--robots {override}: {len(poses)} listed")
            poses = poses[:override]
        return {"poses": poses}
    check_keys(spec, ("count", "seed_box"), path)
    count = integer(spec, "count", path, lo=1, hi=MAX_ROBOTS) if override is None else override
    if not 1 <= count <= MAX_ROBOTS:
        raise ConfigError(join(path, "count"), f"must be in [1, {MAX_ROBOTS}], got {count}")
    box = points(spec.get("seed_box"), join(path, "seed_box"), min_count=2)
    if len(box) != 2 or not (box[0][0] < box[1][0] and box[0][1] < box[1][1]):
        raise ConfigError(join(path, "seed_box"), "must be [[xmin, ymin], [xmax, ymax]]")
    return {"count": count, "box": (box[0], box[1])}


def load_scenario(
    name: str, *, robots: int | None = None, duration_s: float | None = None
) -> Scenario:
    """Parse and validate a scenario file; ConfigError names the key."""
    from adacov.runtime.coverage_config import parse_coverage
    from adacov.runtime.truth import TrueDensity

    path = scenario_path(name)
    data = load_yaml(path)
    check_keys(data, TOP_KEYS + TOP_KEYS_OPTIONAL, "")
    for key in TOP_KEYS:
        if key not in data:
            raise ConfigError(key, "missing")
    params = parse_coverage(section(data, "coverage", "", required=True), "coverage")
    truth = TrueDensity.from_config(section(data, "truth", "", required=True), params.basis)
    robot_spec = _robots(section(data, "robots", "", required=True), robots, "robots")
    sensor = section(data, "sensor", "")
    check_keys(sensor, ("noise_std", "noise_std_rel"), "sensor")
    base = section(data, "base", "")
    for fixed in ("start_pose", "seed"):
        if fixed in base:
            raise ConfigError(join("base", fixed), "set by the simulator per robot")
    _, base_kwargs = driver_spec("base", {"driver": "loopback", **base}, "base")
    bus = section(data, "bus", "")
    check_keys(bus, ("latency_s", "loss"), "bus")
    record = section(data, "record", "")
    check_keys(record, ("H_every_ticks", "lloyd_starts"), "record")
    return Scenario(
        name=string(data, "scenario", ""),
        fleet=string(data, "fleet", ""),
        params=params,
        truth=truth,
        robots=robot_spec,
        duration_s=duration_s
        if duration_s is not None
        else number(data, "duration_s", "", lo=0.0, hi=MAX_DURATION_S, strict_lo=True),
        noise_std=number(sensor, "noise_std", "sensor", 0.0, lo=0.0, hi=MAX_NOISE_STD),
        noise_std_rel=number(sensor, "noise_std_rel", "sensor", 0.0, lo=0.0, hi=MAX_NOISE_REL),
        base=base_kwargs,
        latency_s=number(bus, "latency_s", "bus", 0.0, lo=0.0, hi=MAX_LATENCY_S),
        loss=number(bus, "loss", "bus", 0.0, lo=0.0, hi=0.99),
        H_every=integer(record, "H_every_ticks", "record", H_EVERY_TICKS, lo=1, hi=10**6),
        path=path,
        lloyd_starts=integer(record, "lloyd_starts", "record", 4, lo=0),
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


def make_drivers(
    scen: Scenario, seed: int, i: int, clock: SimClock, pose: tuple[float, float, float]
) -> tuple[Any, Any]:
    """Robot i's loopback base at ``pose`` and its light, seeded from (seed, i): (base, light)."""
    from adacov.drivers.loopback import LoopbackBase, LoopbackLight

    s = seed * 10_000 + i
    base = LoopbackBase(clock=clock, start_pose=pose, seed=s, **scen.base)
    light = LoopbackLight(
        clock=clock,
        base=base,
        field=scen.truth.phi,
        noise_std=scen.noise_std,
        noise_std_rel=scen.noise_std_rel,
        seed=s + 5000,
    )
    return base, light


def make_robot(scen: Scenario, seed: int, i: int, robot_id: str, clock: SimClock, bus: Any) -> Any:
    """Robot i of the scenario with its loopback base and light on ``bus``; (robot, base)."""
    from adacov.runtime.robot import Robot

    base, light = make_drivers(scen, seed, i, clock, scen.start_poses(seed)[i])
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
    from adacov.runtime.local_bus import LocalBus
    from adacov.tools.sim.culling import CulledHub

    clock = SimClock()
    hub = CulledHub(clock=clock, latency_s=scen.latency_s, loss=scen.loss, seed=seed)
    robots, bases = [], []
    ids = robot_ids(len(scen.start_poses(seed)))
    for i, rid in enumerate(ids):
        bus = LocalBus(hub)
        hub.track(bus)
        robot, base = make_robot(scen, seed, i, rid, clock, bus)
        robots.append(robot)
        bases.append(base)
    for robot in robots:
        robot.open()
    return Fleet(clock, hub, robots, bases)
