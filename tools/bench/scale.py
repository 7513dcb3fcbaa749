"""``adacov bench scale``: the simulator's cost per robot and tick against the fleet size n.

A robot's work depends on its neighbours only (the synchronous engine finds them in one Delaunay
triangulation of the fleet and clips or builds each cell from them alone, ``sim.synchronous``),
so the CPU time per robot-tick should stay flat in n. Each size runs ``paper`` for a few
simulated seconds, robots moving from their random starts (the expensive phase), without the
multi-start Lloyd: once in one process (the CPU per robot-tick) and once split over two (what
``adacov sim`` does by default on two cores, the real-time factor its targets are judged by).

Both are reported over the whole run and over the run after its first ``WARMUP_S`` (the first
steps, while every robot still moves fast from its random start, cost the most).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

SIZES = (20, 50, 100, 200, 500)
QUICK_SIZES = (20, 100)
#: the start-up window left out of the "after start-up" figures (s of simulated time)
WARMUP_S = 1.0


class _Marks:
    """Process CPU and wall clock at the end of the warm-up and at the last tick, taken from
    the simulator's progress callback (called every 10 ticks on the recording process)."""

    def __init__(self, warm_ticks: int) -> None:
        self.warm_ticks = warm_ticks
        self.at: dict[str, tuple[float, float]] = {}

    def __call__(self, k: int, total: int) -> None:
        now = (time.process_time(), time.perf_counter())
        if k == self.warm_ticks:
            self.at["warm"] = now
        if k == total:
            self.at["end"] = now

    def spent(self) -> tuple[float, float] | None:
        """(CPU s, wall s) between the warm-up and the end; None when either was not seen."""
        if "warm" not in self.at or "end" not in self.at:
            return None
        (c0, w0), (c1, w1) = self.at["warm"], self.at["end"]
        return c1 - c0, w1 - w0


def bench_size(n: int, duration_s: float, workers: int = 1) -> dict[str, Any]:
    from adacov.tools.sim.command import simulate
    from adacov.tools.sim.scenario import SCENARIO_DIR, load_scenario

    doc = yaml.safe_load((SCENARIO_DIR / "paper.yaml").read_text())
    doc["record"] = {"lloyd_starts": 0, "H_every_ticks": 10}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper.yaml"
        path.write_text(yaml.safe_dump(doc))
        scen = load_scenario(str(path), robots=n, duration_s=duration_s)
    dt = scen.params.dt
    marks = _Marks(int(round(WARMUP_S / dt)))
    _, summary = simulate(scen, seed=0, workers=workers, progress=marks)
    robot_ticks = summary["ticks"] * n
    out: dict[str, Any] = {
        "robots": n,
        "workers": workers,
        "engine": summary["engine"],
        "cpu_us_per_robot_tick": 1e6 * summary["cpu_s"] / robot_ticks,
        "realtime_factor": summary["realtime_factor"],
        "realtime_factor_cpu": summary["duration_s"] / summary["cpu_s"],
        "culling": bool(summary.get("culling")),
        "cull_misses": int(summary.get("cull_misses", 0)),
        "rejected": summary.get("rejected", {}),
    }
    spent = marks.spent()
    if spent is not None:
        steady_ticks = summary["ticks"] - marks.warm_ticks
        cpu_s, wall_s = spent
        # with two processes the callback sees the recording one only: its CPU is half the story
        out["cpu_us_per_robot_tick_after_start"] = (
            1e6 * cpu_s / (steady_ticks * n) if workers == 1 else None
        )
        out["realtime_factor_after_start"] = steady_ticks * dt / wall_s if wall_s > 0 else None
    return out


def _rows(n: int, one: dict[str, Any], two: dict[str, Any]) -> list[tuple[Any, ...]]:
    goal = ">= 20" if n == 20 else ">= 5" if n == 100 else ">= 1" if n == 500 else ""
    return [
        (f"sim CPU per robot-tick, {n} robots", one["cpu_us_per_robot_tick"], "us", "flat in n"),
        (
            f"sim CPU per robot-tick, {n} robots, after start-up",
            one.get("cpu_us_per_robot_tick_after_start"),
            "us",
            "flat in n",
        ),
        (f"sim {n} robots, 1 process", one["realtime_factor"], "x real time", ""),
        (f"sim {n} robots, 2 processes", two["realtime_factor"], "x real time", goal),
        (
            f"sim {n} robots, 2 processes, after start-up",
            two.get("realtime_factor_after_start"),
            "x real time",
            goal,
        ),
        (f"sim {n} robots, 2 processes, per CPU s", two["realtime_factor_cpu"], "x", ""),
    ]


def run(quick: bool) -> dict[str, Any]:
    sizes = QUICK_SIZES if quick else SIZES
    duration_s = 2.0 if quick else 5.0
    results = []
    rows = []
    for n in sizes:
        one, two = bench_size(n, duration_s, workers=1), bench_size(n, duration_s, workers=2)
        results += [one, two]
        rows += _rows(n, one, two)
    return {"rows": rows, "json": {"scale": results, "warmup_s": WARMUP_S}}
