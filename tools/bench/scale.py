"""``adacov bench scale``: the simulator's cost per robot and tick against the fleet size n.

A robot's work depends on its neighbours only (the simulator culls deliveries spatially from
``sim.command.CULL_MIN_ROBOTS`` robots on, ``sim.culling``, in one process or two), so the CPU
time per robot-tick should stay flat in n. Each size runs ``paper`` for a few simulated seconds,
robots moving from their random starts (the expensive phase), without the multi-start Lloyd:
once in one process (the CPU per robot-tick) and once split over two (what ``adacov sim``
does by default on two cores, the real-time factor its targets are judged by).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import yaml

SIZES = (20, 50, 100, 200, 500)
QUICK_SIZES = (20, 100)


def bench_size(n: int, duration_s: float, workers: int = 1) -> dict[str, float]:
    from adacov.tools.sim.command import simulate
    from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario

    doc = yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text())
    doc["record"] = {"lloyd_starts": 0, "H_every_ticks": 10}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper.yaml"
        path.write_text(yaml.safe_dump(doc))
        scen = load_scenario(str(path), robots=n, duration_s=duration_s)
    _, summary = simulate(scen, seed=0, workers=workers)
    robot_ticks = summary["ticks"] * n
    return {
        "robots": n,
        "workers": workers,
        "cpu_us_per_robot_tick": 1e6 * summary["cpu_s"] / robot_ticks,
        "realtime_factor": summary["realtime_factor"],
        "realtime_factor_cpu": summary["duration_s"] / summary["cpu_s"],
        "culling": bool(summary.get("culling")),
        "cull_misses": int(summary.get("cull_misses", 0)),
    }


def run(quick: bool) -> dict[str, Any]:
    sizes = QUICK_SIZES if quick else SIZES
    duration_s = 2.0 if quick else 5.0
    results = []
    rows = []
    for n in sizes:
        one, two = bench_size(n, duration_s, workers=1), bench_size(n, duration_s, workers=2)
        results += [one, two]
        cpu = one["cpu_us_per_robot_tick"]
        rows.append((f"sim CPU per robot-tick, {n} robots", cpu, "us", "flat in n"))
        rows.append((f"sim {n} robots, 1 process", one["realtime_factor"], "x real time", ""))
        goal = ">= 20" if n == 20 else ">= 5" if n == 100 else ">= 1" if n == 500 else ""
        rows.append((f"sim {n} robots, 2 processes", two["realtime_factor"], "x real time", goal))
        rows.append(
            (f"sim {n} robots, 2 processes, per CPU s", two["realtime_factor_cpu"], "x", "")
        )
    return {"rows": rows, "json": {"scale": results}}
