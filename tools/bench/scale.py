"""``adacov bench scale``: the simulator's cost per robot and tick against the fleet size n.

A robot's work depends on its neighbours only (the simulator culls deliveries spatially from
``sim.command.CULL_MIN_ROBOTS`` robots on, ``sim.culling``), so the CPU time per robot-tick should
stay flat in n. Each size runs ``paper`` for a few simulated seconds in one process, robots
moving from their random starts (the expensive phase), without the multi-start Lloyd.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import yaml

SIZES = (20, 50, 100, 200, 500)
QUICK_SIZES = (20, 100)


def bench_size(n: int, duration_s: float) -> dict[str, float]:
    from adacov.tools.sim.command import simulate
    from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario

    doc = yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text())
    doc["record"] = {"lloyd_starts": 0, "H_every_ticks": 10}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper.yaml"
        path.write_text(yaml.safe_dump(doc))
        scen = load_scenario(str(path), robots=n, duration_s=duration_s)
    _, summary = simulate(scen, seed=0, workers=1)
    robot_ticks = summary["ticks"] * n
    return {
        "robots": n,
        "cpu_us_per_robot_tick": 1e6 * summary["cpu_s"] / robot_ticks,
        "realtime_factor": summary["realtime_factor"],
        "realtime_factor_cpu": summary["duration_s"] / summary["cpu_s"],
        "culling": bool(summary.get("culling")),
        "cull_misses": int(summary.get("cull_misses", 0)),
    }


def run(quick: bool) -> dict[str, Any]:
    sizes = QUICK_SIZES if quick else SIZES
    results = [bench_size(n, 2.0 if quick else 5.0) for n in sizes]
    rows = []
    for r in results:
        n = r["robots"]
        target = "flat in n"
        rows.append(
            (f"sim CPU per robot-tick, {n} robots", r["cpu_us_per_robot_tick"], "us", target)
        )
        goal = ">= 5" if n == 100 else ">= 1" if n == 500 else ""
        rows.append((f"sim {n} robots, 1 process", r["realtime_factor"], "x real time", goal))
        rows.append(
            (f"sim {n} robots, per CPU second", r["realtime_factor_cpu"], "x real time", "")
        )
    return {"rows": rows, "json": {"scale": results}}
